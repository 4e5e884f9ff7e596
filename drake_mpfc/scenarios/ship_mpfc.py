"""Output MPFC of the ship (4.6), one rudder for two position outputs (Section 5.2.3).

The ship follows the path (4.48), p(θ) = (θ, c1 sin(c2 θ)), with the timing law θ'' = v,
the cost ||(e, e')||²_Q of Remark 5.2 and no weight on u, v, θ: on the zero-path-error
manifold the forward motion fixes the inputs, the exact path-following inputs u_P, v_P
of (4.47) (Section 4.3.2), so there is nothing to choose and nothing to penalise. There
is no terminal constraint and no end penalty. θ' >= 1.5 enforces forward motion.

The OCP's inputs are piecewise constant on δt = T_p / N = 20 s and the controller
samples every δ = 60 s, so the optimal open-loop input is applied over [t_k, t_k + δ)
piece by piece (the controller's hold, `SampledDataController.set_input_interval`), as
in the sampled-data scheme (5.19); holding only its first piece for 60 s would apply an
input the prediction never saw.

Expected (Figs. 5.9-5.11): e -> 0 from every initial condition, also from headings with
δ(x3, θ) < 0 (4.40), where the transverse normal form (4.45) is not defined; u, v ->
u_P, v_P along the loop's own (θ, x3), and (θ, x3) -> the forward limit cycle of the
zero dynamics (4.45a). The internal dynamics are unstable; only the manifold is.

What piecewise-constant inputs allow: u_P and v_P vary continuously (u_P by 0.6 rad within
about 100 s in the path's tight turns), inputs constant on 20 s pieces cannot keep e ≡ 0.
With the thesis's δt = 20 s the error at the sampling instants falls to a few cm, between
them it stays below ≈ 0.75 m (the turns); with ``intervals=100`` (δt = 5 s) it stays
below 1 cm. The stage cost is summed at the 20 s nodes, so between nodes the error is
not seen by the OCP (the along-path error zig-zags through zero at the nodes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from drake_mpfc.bounds import Box
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.options import check_time_limit
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.plants.disturbance import InputDisturbanceModel
from drake_mpfc.plants.ship import Ship, ShipModel, ShipParameters
from drake_mpfc.problems import MPFCProblem
from drake_mpfc.thesis.ship import (
    SHIP_C1,
    SHIP_C2,
    SHIP_PATH_PERIOD,
    ShipPathFollowing,
    ship_path,
)
from drake_mpfc.timing import IntegratorChainTimingLaw

from .base import Result, config_errors, progress_note, simulate_to_failure, with_progress
from .path_following import (
    FAULT_METRICS,
    OPTIONAL_FAULT_METRICS,
    PATH_FOLLOWING_METRICS,
    AddPathFollowingLoop,
    Faults,
    PathFollowingLoopHandles,
    check_faults,
    check_sampling,
    collect_logs,
    fault_metrics,
    offset_free_estimator,
    path_following_metrics,
    plant_parameters,
)

THESIS_SECTION = "5.2.3"

METRICS: dict[str, str] = {
    **PATH_FOLLOWING_METRICS,
    "theta0": "θ(0) the run started from [m]",
    "theta_dot0": "θ'(0) the run started from [m/s]",
    "max_applied_abs_u": "largest applied |u| [rad]",
    "max_applied_abs_v": "largest applied |v| [m/s²]",
    **FAULT_METRICS,
    "window": "length of the closing window [s]",
    "delta0": "δ(x3, θ) of (4.40) at the start (the zero dynamics are singular where δ = 0)",
    "t_below_1m": "first time after which the path error stays below 1 m [s]",
    "t_below_0.1m": "first time after which the path error stays below 0.1 m [s]",
    "sample_t_below_0.1m": "the same at the sampling instants only [s]",
    "max_error_window": "largest path error in the closing window [m]",
    "max_sample_error_window": "largest path error at the samples in the closing window [m]",
    "final_sample_error": "path error at the last sample [m]",
    "u_deviation_max": "largest |u - u_P| in the closing window, u_P of (4.47) [rad]",
    "v_deviation_max": "largest |v - v_P| in the closing window [m/s²]",
    "u_deviation_piece_mean_max": "largest |mean of u - u_P| over an input piece [rad]",
    "v_deviation_piece_mean_max": "largest |mean of v - v_P| over an input piece [m/s²]",
    "u_P_range": "[min, max] of u_P in the closing window [rad]",
    "v_P_range": "[min, max] of v_P in the closing window [m/s²]",
    "cycle_heading_deviation_max": "largest heading deviation from the nominal cycle's in the "
                                   "closing window [rad]",
    "zero_dynamics_theta_deviation_max": "largest |θ - θ of the zero dynamics (4.45a) from "
                                         "the window's start| [m]",
    "zero_dynamics_heading_deviation_max": "the same for the heading x3 [rad]",
}
"""The keys of this scenario's metrics.json (nested records as ``outer.inner``)."""

OPTIONAL_METRICS = OPTIONAL_FAULT_METRICS | frozenset({
    "u_deviation_max", "v_deviation_max", "u_deviation_piece_mean_max",
    "v_deviation_piece_mean_max", "u_P_range", "v_P_range", "cycle_heading_deviation_max",
    "zero_dynamics_theta_deviation_max", "zero_dynamics_heading_deviation_max"})
"""Written only when the closing window is on the forward branch (δ > 0), where u_P and
v_P of (4.47) exist; the zero-dynamics keys only when its simulation spans the window."""

C1, C2 = SHIP_C1, SHIP_C2
"""The path (4.48)."""
PATH_PERIOD = SHIP_PATH_PERIOD
"""Period of p' in θ, ≈ 4189 m."""

INITIAL_CONDITIONS = (
    (500.0, 300.0, 4.0, 0.0),
    (300.0, 800.0, 0.0, 0.0),
    (1500.0, 200.0, 2.5, 0.0),
    (1000.0, 1400.0, -0.5, 0.0),
    (3000.0, -700.0, -2.5, 0.01),
)
"""(x1, x2, x3, x4) [m, m, rad, rad/s]: 230-400 m off the path; the first, third and
fifth head away from the path's direction, δ(x3, θ(0)) < 0, as in Fig. 5.11."""


@dataclass(frozen=True)
class Config:
    """The thesis's settings of 5.2.3 (docs/thesis_examples.md, "Ship MPFC"); scaling and
    solver settings are ours."""

    x0: tuple[float, float, float, float] = INITIAL_CONDITIONS[0]
    """Initial ship state (x1, x2, x3, x4) [m, m, rad, rad/s]."""
    theta0: float | None = None
    """θ(0) [m]; None: the closest point (5.7)."""
    theta_dot0: float | None = None
    """θ'(0) [m/s]; None: p(θ) starts at the ship's speed, |p'(θ(0))| θ'(0) = |y'(0)| (at least
    ``theta_dot_min``)."""
    horizon: float = 500.0
    """T_p [s]."""
    period: float = 60.0
    """δ [s]."""
    intervals: int = 25
    """OCP intervals: inputs piecewise constant on T_p / 25 = 20 s."""
    substeps: int = 4
    """RK4 steps per interval (5 s)."""
    q: tuple[float, float, float, float] = (1.0, 1.0, 0.25, 0.25)
    """Q on (e, e'); the weights on θ and on (u, v) are zero."""
    v_bound: float = 0.2
    """V = [-v_bound, v_bound] on the virtual input v = θ'' [m/s²]."""
    theta_dot_min: float = 1.5
    """θ' >= theta_dot_min (forward motion) [m/s]."""
    path_end: float = 3e4
    """θ1 of the path's domain [0, θ1] [m]; θ must stay inside over the run and a horizon."""
    state_scale: tuple[float, ...] = (100.0, 100.0, 1.0, 0.01, 100.0, 1.0)
    """Solver scaling of (x1, x2, x3, x4, θ, θ')."""
    input_scale: tuple[float, float] = (0.1, 0.01)
    """Solver scaling of (u, v)."""
    soft_penalty: float = 1e8
    """Exact penalty on violations of θ' >= 1.5 (and of the domain) per scaled unit; above
    the constraint's multiplier while the ship is far from the path (cost ~ 1e9)."""
    max_iterations: int = 50
    """SQP iterations per sample at most (after the first sample)."""
    time_limit: float | None = None
    """Wall-time budget of each sample's SQP after the first [s] (`SQPOptions.time_limit`;
    None: none)."""
    first_iterations: int = 200
    """SQP iterations at the first (cold-started) sample."""
    duration: float = 1800.0
    """Simulated time [s]: about three periods of the path at ≈ 10 m/s."""
    log_period: float = 1.0
    """Logging period of the signals [s]."""
    integrator: str = "runge_kutta5"
    """The simulator's integrator (a name for Drake's ResetIntegratorFromFlags)."""
    accuracy: float = 1e-9
    """Target accuracy of the error-controlled integrator."""
    max_step: float = 10.0
    """Largest integration step [s]."""
    window: float = 600.0
    """The closing window of the run [s] (≈ one period of the path) over which the
    deviations from u_P, v_P and from the limit cycle are reported."""
    measurement_noise: tuple[float, ...] = ()
    """Standard deviation of the noise on each measured state (empty: none; see
    `drake_mpfc.scenarios.path_following.Faults`)."""
    input_bias: tuple[float, ...] = ()
    """A constant added to each input the plant receives (empty: none)."""
    delay: bool = False
    """The input computed at t_k is applied at t_{k+1}."""
    seed: int = 0
    """Seed of the measurement noise."""
    plant_params: dict = field(default_factory=dict)
    """Overrides of the simulated ship's `ShipParameters` (e.g. {"K": -0.030}); the
    controller predicts with the nominal ones."""
    offset_free: bool = False
    """Offset-free MPFC: the OCP predicts with x' = f(x, u + d̂), x̂ and d̂ from a
    `DisturbanceEstimator` (an EKF of (x, d)) between the measurement and the controller."""
    disturbance: str = "gain"
    """The disturbance model of offset_free: "gain", the model's rudder is u (1 + d) (a
    mismatch of K); "offset", u + d (a rudder bias)."""
    disturbance_std: float = 0.01
    """σ_d of the estimator's disturbance d per 20 s step (offset_free; rad for an
    offset)."""

    def __post_init__(self):
        check_time_limit(self.time_limit)
        plant_parameters(self.plant_params, ShipParameters())
        if self.disturbance not in ("gain", "offset"):
            raise ValueError(f"disturbance must be 'gain' or 'offset', got {self.disturbance!r}")
        if not (np.isfinite(self.disturbance_std) and self.disturbance_std > 0):
            raise ValueError(f"disturbance_std must be positive, got {self.disturbance_std}")
        check_faults(self, 4, 1)
        check_sampling(self.period, self.horizon, self.intervals)
        if len(self.x0) != 4 or not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0 must be 4 finite numbers, got {self.x0}")
        if self.duration <= 0 or self.period <= 0 or self.horizon < self.period:
            raise ValueError("need duration > 0 and 0 < period <= horizon")
        step = self.horizon / self.intervals
        if abs(self.period / step - round(self.period / step)) > 1e-9:
            raise ValueError(f"δ = {self.period} must be a multiple of the input step "
                             f"T_p / intervals = {step}")
        if not (self.v_bound > 0 and self.theta_dot_min >= 0 and self.log_period > 0
                and self.max_step > 0 and 0 < self.window < self.duration):
            raise ValueError("need v_bound > 0, theta_dot_min >= 0, log_period > 0, "
                             "max_step > 0 and 0 < window < duration")
        if self.theta0 is not None and not 0.0 <= self.theta0 <= self.path_end:
            raise ValueError(f"theta0 must lie in [0, {self.path_end}], got {self.theta0}")


def path(config: Config):
    return ship_path(C1, C2, 0.0, config.path_end)


def problem(config: Config) -> MPFCProblem:
    pth = path(config)
    # By default the rudder's gain is the disturbance (`InputDisturbanceModel`): a mismatch
    # of K is a constant gain, its equivalent offset (K/K_nom - 1) u changes with every turn.
    plant = (InputDisturbanceModel(ShipModel(), gain=config.disturbance == "gain")
             if config.offset_free else ShipModel())
    return MPFCProblem(
        plant=plant, path=pth, timing=IntegratorChainTimingLaw(2),
        Q=np.diag([*config.q, 0.0]), R=np.zeros((2, 2)), input_weight_semidefinite=True,
        horizon=config.horizon, intervals=config.intervals, substeps=config.substeps,
        error_derivative=True, v_bounds=(-config.v_bound, config.v_bound),
        z_bounds=Box([pth.domain[0], config.theta_dot_min], [pth.domain[1], np.inf]),
        state_scale=config.state_scale, input_scale=config.input_scale,
        soft_penalty=config.soft_penalty)


def controller(config: Config, options: SQPOptions | None = None) -> MPFC:
    """The MPFC of ``config``; ``options`` replace its SQP settings (default: the full SQP
    with ``config.max_iterations``; ``max_iterations=1`` a real-time iteration)."""
    options = (SQPOptions(max_iterations=config.max_iterations, time_limit=config.time_limit)
               if options is None else options)
    return MPFC(problem(config), config.period, options,
                first_iterations=config.first_iterations)


def initial_path_state(config: Config, pb: MPFCProblem) -> np.ndarray:
    """z(0) = (θ(0), θ'(0)): θ(0) by (5.7), θ'(0) = |y'(0)| / |p'(θ(0))|.

    The reference point starts at the ship's speed, whatever its heading; a slower start
    from a heading away from the path (the θ' minimising ||e'(0)|| is then 1.5) leads the
    cold-started SQP of the first sample to a worse local solution.
    """
    x0 = np.asarray(config.x0, dtype=float)
    C = pb.output_constant_jacobian
    theta0 = (pb.path.closest_parameter(C @ x0) if config.theta0 is None
              else float(config.theta0))
    if config.theta_dot0 is not None:
        return np.array([theta0, float(config.theta_dot0)])
    speed = np.linalg.norm(pb.path.derivatives(theta0, 1)[1])
    y_dot = C @ pb.plant.f(x0, pb.u_offset)  # y' does not depend on u (r = (2, 2))
    return np.array([theta0, max(config.theta_dot_min, float(np.linalg.norm(y_dot) / speed))])


ESTIMATOR_STD = ((0.1, 0.1, 1e-3, 1e-5), (0.1, 0.1, 1e-3, 1e-5))
"""σ_v (measurement) and σ_x (process, per step) of the ship's estimator, in the units of
(x1, x2, x3, x4); σ_v is the Config's measurement noise where it has one."""


def estimator(config: Config, ctrl: MPFC):
    """The `DisturbanceEstimator` of offset-free MPFC (None without ``offset_free``)."""
    if not config.offset_free:
        return None
    noise = np.asarray(config.measurement_noise or ESTIMATOR_STD[0], dtype=float)
    return offset_free_estimator(ctrl, np.maximum(noise, ESTIMATOR_STD[0]), ESTIMATOR_STD[1],
                                 [config.disturbance_std])


@dataclass
class Handles:
    diagram: object
    plant: Ship
    loop: PathFollowingLoopHandles
    z0: np.ndarray


@config_errors
def build(config: Config, options: SQPOptions | None = None) -> Handles:
    """Ship + timing law + MPFC + loggers: the closed loop of (5.17); ``options`` as in
    `controller`."""
    builder = DiagramBuilder()
    params = plant_parameters(config.plant_params, ShipParameters())
    ship = builder.AddNamedSystem("ship", Ship(ShipModel(params), x0=config.x0))
    ctrl = controller(config, options)
    z0 = initial_path_state(config, ctrl.problem)
    loop = AddPathFollowingLoop(builder, ship.get_state_output_port(),
                                ship.get_control_input_port(), ctrl, z0, config.log_period,
                                faults=Faults.of(config), predictions=True,
                                estimator=estimator(config, ctrl))
    diagram = builder.Build()
    diagram.set_name("ship_mpfc")
    return Handles(diagram, ship, loop, z0)


def analysis(config: Config) -> ShipPathFollowing:
    """Section 4.3.2 for this path: δ (4.40), zero dynamics (4.45a), u_P, v_P (4.47)."""
    return ShipPathFollowing(ShipModel().params, path=path(config), period=PATH_PERIOD)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def cycle_heading(spf: ShipPathFollowing, cycle: np.ndarray, theta) -> np.ndarray:
    """x3 on the forward limit cycle at θ (``cycle`` from ``spf.limit_cycle(1, 0.0)``)."""
    return np.interp(np.mod(theta, spf.period), cycle[:, 0], cycle[:, 1])


def _settling_time(t, err, level):
    """First time after which err stays below level (None if it never does)."""
    above = np.flatnonzero(err >= level)
    if above.size == 0:
        return float(t[0])
    return float(t[above[-1] + 1]) if above[-1] + 1 < t.size else None


def path_error(x, z, config: Config) -> np.ndarray:
    """|e| = |h(x) - p(θ)| (5.26b) along logged states x (n, 4) and z (n, 2)."""
    pth = path(config)
    return np.linalg.norm(x[..., :2] - pth(np.clip(z[..., 0], *pth.domain)), axis=-1)


def convergence(logs: dict, config: Config, spf: ShipPathFollowing | None = None,
                cycle: np.ndarray | None = None) -> dict:
    """What Section 5.2.3 reports, from one run's logs.

    The path error on the logging grid (continuous time) and at the sampling instants
    t_k: the times after which it stays below 1 m and 0.1 m, its largest value over the
    closing ``window`` (the whole run where it is shorter; reported as ``window``). Over
    that window: the largest |u - u_P| and |v - v_P| along the
    loop's own (θ, x3), (4.47), pointwise and against u_P, v_P averaged over each input
    piece (the inputs are constant on T_p / N, u_P is not), the largest heading
    distance to the forward limit cycle of (4.45a), and the largest distance of (θ, x3) to
    the solution of the zero dynamics (4.45a) from the loop's (θ, x3) at the window's
    start (on e = 0 the internal dynamics are the zero dynamics).
    """
    spf = analysis(config) if spf is None else spf
    cycle = spf.limit_cycle(1, 0.0, num=4001) if cycle is None else cycle
    t, x, z = logs["t"], logs["x"], logs["z"]
    e = path_error(x, z, config)
    ts, es = logs["sample_t"], path_error(logs["sample_x"], logs["sample_z"], config)
    # A run shorter than the window (``run``'s ``duration`` overrides the Config's):
    # the window is the whole run, and says so.
    window = min(config.window, float(t[-1] - t[0]))
    last, last_s = t >= t[-1] - window, ts >= t[-1] - window
    out = {
        "window": window,
        "delta0": float(spf.delta(x[0, 2], z[0, 0])),
        "t_below_1m": _settling_time(t, e, 1.0),
        "t_below_0.1m": _settling_time(t, e, 0.1),
        "sample_t_below_0.1m": _settling_time(ts, es, 0.1),
        "max_error_window": float(np.max(e[last])),
        "max_sample_error_window": float(np.max(es[last_s])),
        "final_sample_error": float(es[-1]),
    }
    eta = np.stack([z[last, 0], x[last, 2]], -1)
    if np.min(spf.delta(eta[:, 1], eta[:, 0])) <= 0:
        return out  # not on the forward branch: (4.47) is not defined there
    u_p, v_p = spf.exact_inputs(eta)
    # A log at t shows the piece held on (t - dt, t]: at a piece's start t_j the loggers
    # publish before the hold's update (Drake handles updates at the start of a step).
    du, dv = logs["u"][last, 0] - u_p, logs["v"][last, 0] - v_p
    piece = np.ceil(t[last] / (config.horizon / config.intervals) - 1e-9).astype(int)
    piece -= piece[0]
    counts = np.bincount(piece)
    full = counts[piece] == counts.max()  # pieces cut by the window's ends left out

    def piece_mean(a):
        return (np.bincount(piece, a) / np.maximum(counts, 1))[piece][full]

    out |= {
        "u_deviation_max": float(np.max(np.abs(du))),
        "v_deviation_max": float(np.max(np.abs(dv))),
        "u_deviation_piece_mean_max": float(np.max(np.abs(piece_mean(du)))),
        "v_deviation_piece_mean_max": float(np.max(np.abs(piece_mean(dv)))),
        "u_P_range": [float(u_p.min()), float(u_p.max())],
        "v_P_range": [float(v_p.min()), float(v_p.max())],
        "cycle_heading_deviation_max": float(np.max(np.abs(
            _wrap(eta[:, 1] - cycle_heading(spf, cycle, eta[:, 0]))))),
    }
    tw = t[last]
    _, eta_zd = spf.simulate_zero_dynamics(eta[0], tw[-1] - tw[0], num=tw.size)
    if eta_zd.shape[0] == tw.size:
        out["zero_dynamics_theta_deviation_max"] = float(np.max(np.abs(eta_zd[:, 0]
                                                                       - eta[:, 0])))
        out["zero_dynamics_heading_deviation_max"] = float(np.max(np.abs(
            _wrap(eta_zd[:, 1] - eta[:, 1]))))
    return out


def simulator(config: Config, h: Handles, duration: float):
    """The Simulator of a built loop with ``config``'s integrator, checked that θ stays
    in the path's domain over ``duration`` and a horizon."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    theta_reach = h.z0[0] + ShipModel().params.w * (duration + config.horizon)
    if theta_reach > config.path_end:
        # |p'| >= 1 for (4.48): on the path θ' <= w, so θ stays below θ(0) + w (t + T_p).
        raise ValueError(f"θ may reach {theta_reach:.0f} m beyond the path's domain "
                         f"[0, {config.path_end:g}]: raise path_end or shorten the run")
    sim = Simulator(h.diagram)
    ResetIntegratorFromFlags(sim, config.integrator, config.max_step)
    sim.get_mutable_integrator().set_target_accuracy(config.accuracy)
    return sim


def run(config: Config = Config(), out_dir=None, duration=None, progress=True,
        options: SQPOptions | None = None) -> Result:
    """One closed loop from ``config.x0``; with ``out_dir``: Figs. 5.9-5.11 and the diagram.
    ``options`` as in `controller`."""
    h = build(config, options)
    duration = config.duration if duration is None else float(duration)
    sim = simulator(config, h, duration)
    _, error = simulate_to_failure(h.diagram, sim, duration, progress, label="ship_mpfc")
    result = loop_result(config, h, sim, error)
    if out_dir is not None:
        from drake_mpfc.viz.diagram import render_diagram

        render_diagram(h.diagram, f"{out_dir}/diagram.svg")
        result.figures = draw_figures({"x0": result.logs}, config, out_dir)
    return result


def loop_result(config: Config, h: Handles, sim, error=None) -> Result:
    """The logs and metrics of a loop simulated by ``sim`` (``error``: the
    `SimulationError` it stopped on, if any)."""
    logs = collect_logs(h.loop, sim.get_context())
    metrics = path_following_metrics("ship_mpfc", h.loop.controller, logs, error)
    metrics["theta0"], metrics["theta_dot0"] = float(h.z0[0]), float(h.z0[1])
    metrics["max_applied_abs_u"] = float(np.max(np.abs(logs["u"])))
    metrics["max_applied_abs_v"] = float(np.max(np.abs(logs["v"])))
    metrics["faults"] = fault_metrics(h.loop.faults, config, logs)
    metrics |= convergence(logs, config)
    return Result(metrics, logs, h.diagram)


@dataclass
class FigureData:
    """What Figs. 5.9-5.11 show, from closed-loop logs (`figure_data`)."""

    runs: dict
    """{label: logs} of the runs in the plane (Fig. 5.9) and the (θ, x3) plane (Fig. 5.11)."""
    theta: np.ndarray
    """Grid of θ over [0, the largest θ of the runs]."""
    path_points: np.ndarray
    """p(θ) on ``theta``."""
    zoom: float
    """θ range of the enlarged plane: 1.1 periods of the path."""
    inputs: dict
    """{label: (θ, u, v, θ_e, u_P, v_P)} of the runs of Fig. 5.10: the applied inputs over
    θ, and (4.47) along the loop's own (θ, x3) at the θ_e where |e| < 5 m and δ > 0."""
    nominal: tuple
    """(θ, x3, u_P, v_P) along the nominal solution of (4.45a), θ within ``theta``."""
    u_max: float
    v_bound: float
    headings: dict
    """{label: (θ, x3)}, x3 shifted by 2πk to the branch of the nominal solution at the end."""
    singular_curves: list
    """x3 on δ(x3, θ) = 0 (4.40) over ``theta``: the branches within ``heading_range``."""
    heading_range: tuple[float, float]


def figure_data(runs: dict, config: Config, input_runs: dict | None = None) -> FigureData:
    """The data of Figs. 5.9-5.11 from ``runs`` ({label: logs}); Fig. 5.10 shows
    ``input_runs`` (default: all runs)."""
    spf, pth = analysis(config), path(config)
    theta_max = max(float(lg["z"][:, 0].max()) for lg in runs.values())
    th = np.linspace(0.0, theta_max, 1500)
    inputs = {}
    for label, lg in (input_runs or runs).items():
        theta, x3 = lg["z"][:, 0], lg["x"][:, 2]
        # (4.47) holds on e = 0 (and needs δ ≠ 0): drawn where the ship is within 5 m
        ok = (path_error(lg["x"], lg["z"], config) < 5.0) & (spf.delta(x3, theta) > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            u_p, v_p = spf.exact_inputs(np.stack([theta[ok], x3[ok]], -1))
        inputs[label] = (theta, lg["u"][:, 0], lg["v"][:, 0], theta[ok], u_p, v_p)
    nominal = spf.nominal_solution(t_final=1.2 * theta_max / 5.0, num=4001)
    inside = nominal.eta[:, 0] <= theta_max
    cycle = spf.limit_cycle(1, 0.0, num=4001)
    headings = {}
    for label, lg in runs.items():
        theta, x3 = lg["z"][:, 0], lg["x"][:, 2]
        branch = np.round((x3[-1] - cycle_heading(spf, cycle, theta[-1])) / (2 * np.pi))
        headings[label] = (theta, x3 - 2 * np.pi * branch)
    lo = min(-np.pi, *(float(x.min()) for _, x in headings.values())) - 0.2
    hi = max(1.5 * np.pi, *(float(x.max()) for _, x in headings.values())) + 0.2
    phi = spf.tangent_angle(th)
    curves = [c for k in range(-3, 4) for off in (np.pi / 2, -np.pi / 2)
              for c in (phi + off + 2 * np.pi * k,) if np.any((c > lo) & (c < hi))]
    return FigureData(
        runs=runs, theta=th, path_points=pth(th), zoom=1.1 * PATH_PERIOD, inputs=inputs,
        nominal=(nominal.eta[inside, 0], nominal.eta[inside, 1], nominal.u[inside],
                 nominal.v[inside]),
        u_max=ShipModel().params.u_max, v_bound=config.v_bound, headings=headings,
        singular_curves=curves, heading_range=(lo, hi))


def draw_figures(runs: dict, config: Config, out_dir, input_runs=None) -> list:
    """Figs. 5.9 (plane, heading arrows), 5.10 (u, v over θ against u_P, v_P along the
    loop's own (θ, x3)) and 5.11 ((θ, x3) with the nominal solution and δ = 0)."""
    from drake_mpfc.viz.figures import ship_mpfc as draw

    return draw.all_figures(figure_data(runs, config, input_runs), out_dir)


def run_all(config: Config = Config(), initial_conditions=INITIAL_CONDITIONS,
            duration=None) -> dict:
    """`run` from each initial condition: {"IC k": Result}."""
    from dataclasses import replace

    initial = with_progress(enumerate(initial_conditions), "ship_mpfc: initial condition",
                            lambda item: str(tuple(item[1])))
    return {f"IC {k + 1}": run(replace(config, x0=tuple(x0)), duration=duration)
            for k, x0 in initial}


def figures(out_dir, config: Config | None = None, duration=None) -> list:
    """Figs. 5.9-5.11 from all `INITIAL_CONDITIONS`; Fig. 5.10 shows IC 1 and IC 4.

    Runs ``config`` (default: the thesis's) from each initial condition over ``duration``
    (default: ``config.duration``).
    """
    config = Config() if config is None else config
    runs = {k: r.logs for k, r in run_all(config, duration=duration).items()}
    progress_note("ship_mpfc figures: drawing")
    return draw_figures(runs, config, out_dir, input_runs={k: runs[k] for k in ("IC 1", "IC 4")})
