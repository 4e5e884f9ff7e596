"""Tracking NMPC of the CSTR with time-varying terminal regions, and a 2-DoF controller (3.5.5).

The Henson–Seborg CSTR (3.53) follows a set-point change of c_A from 0.6 to 0.45 mol/l in
18 min (reference by system inversion, Fig. 3.4). Offline: the RDE (3.21) with Q(t) of
(3.29) and P(T) from the ARE (3.22), the feedback K(t) of (3.24), π(t) from LP (3.39) and
π~(t) from (3.44) on the grid δt = 1e-3 min (Fig. 3.5). Online: the NMPC (3.15) with
T_p = 1 min, δ = 0.01 min, the stage cost of Assumption 3.3 and the terminal region
e(t_k + T_p) in L~_{t_k+T_p}, E(t) dropped (Lemma 3.5); against it the 2-DoF controller
u = clip(K(t)e + u_r(t)) (continuous in time), from several initial states at t = 0
(Fig. 3.6). Time in minutes.
"""

from __future__ import annotations

import enum
import functools
import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_mpfc.bounds import Box
from drake_mpfc.controllers.decision_log import DecisionLogger
from drake_mpfc.controllers.tracking import TrackingNMPC, TwoDofController, TwoDofLaw
from drake_mpfc.design.level_sets import compare_with_constant_level, design_level_sets
from drake_mpfc.design.riccati import design_riccati
from drake_mpfc.ocp.options import check_time_limit
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.plants.cstr import Cstr, CstrModel
from drake_mpfc.problems import TrackingProblem, ZeroTerminalConstraint
from drake_mpfc.thesis.cstr import (
    CSTR_C_A_END,
    CSTR_C_A_START,
    CSTR_Q_F,
    CSTR_R_F,
    CSTR_TRANSITION,
    cstr_reference,
)

from .base import SOLVER_METRICS, Result, prefixed, progress_note, simulate, solver_summary

THESIS_SECTION = "3.5.5"

METRICS: dict[str, str] = {
    "scenario": "the scenario's name",
    "sim_time": "simulated time of every loop [min]",
    "final_tracking_error": "largest |x - x_r| at the end over the NMPC loops",
    "max_input_violation": "largest violation of U by the NMPC's inputs [K]",
    "max_state_violation": "largest violation of X by the NMPC loops' states",
    "max_terminal_violation": "largest violation of the terminal constraint by an accepted "
                              "prediction",
    **prefixed("solver", SOLVER_METRICS),
    "comparison": "per initial state: x0 and, for the NMPC and the 2-DoF controller, the "
                  "tracking cost, band time, violations, largest temperature and errors",
    "design.times_s.reference_s": "time to compute the reference by inversion [s]",
    "design.times_s.riccati_s": "time of the Riccati design (3.29) [s]",
    "design.times_s.level_sets_s": "time of the level sets π, π~ [s]",
    "design.times_s.lp_clarabel_s": "time of the LP (3.39) in Clarabel [s]",
    "design.times_s.constant_level_s": "time of the constant level for comparison [s]",
    "design.grid_points": "points of the design grid",
    "design.pi_range": "[min, max] of π(t) of the LP (3.39)",
    "design.pi_tilde_range": "[min, max] of π~(t) after the shrinking (3.44)",
    "design.pi_tilde_le_pi": "π~ <= π everywhere",
    "design.constant_level": "the largest constant level of the same region",
    "design.volume_ratio_mean": "mean volume ratio of the time-varying to the constant region",
    "design.volume_ratio_min": "smallest volume ratio",
    "design.volume_ratio_max": "largest volume ratio",
    "design.lp.status": "the LP's solution result",
    "design.lp.iterations": "the LP's interior-point iterations",
    "design.lp.solve_time": "the LP's solve time [s]",
    "design.lp.rows": "the LP's constraint rows",
    "design.shrinking.sweeps": "sweeps of the shrinking (3.44)",
    "design.shrinking.evaluations": "evaluations of (3.44) in the shrinking",
    "design.shrinking.residual": "residual of (3.44) at the end of the shrinking",
    "design.shrinking.halvings": "halvings of π(T) to meet (3.44b)",
    "design.shrinking.phi_T_max": "largest φ(T) of (3.44b) at the terminal level (<= 0)",
}
"""The keys of this scenario's metrics.json (nested records as ``outer.inner``)."""

INITIAL_STATES = ((0.5, 360.0), (0.8, 330.0), (0.4, 320.0), (0.7, 350.0), (0.3, 350.0))
"""(c_A [mol/l], T [K]) at t = 0, off x_r(0) = (0.6, 344.4). From (0.5, 360) the clipped
2-DoF loop runs away thermally above T = 400 K (the state constraint violation of Fig. 3.6);
the others converge under both controllers, the 2-DoF loop slowly."""


class Terminal(enum.Enum):
    LEVEL_SET = "level_set"
    """e(t_k + T_p) in the level set (3.44) of the solve's end time (3.15e)."""
    EQUALITY = "equality"
    """Zero terminal constraint e(t_k + T_p) = 0."""
    NONE = "none"


class Controller(enum.Enum):
    NMPC = "nmpc"
    TWO_DOF = "two_dof"


@dataclass(frozen=True)
class Config:
    """The thesis's settings of 3.5.5 (docs/thesis_examples.md, "CSTR"); time in minutes."""

    initial_states: tuple[tuple[float, float], ...] = INITIAL_STATES
    """The spread of initial states (c_A, T) at t = 0 [mol/l, K]."""
    concentration_start: float = CSTR_C_A_START
    """c_A of the reference before the transition [mol/l] (steady, T = 344.4 K)."""
    concentration_end: float = CSTR_C_A_END
    """c_A after the transition [mol/l] (steady, T = 352.8 K)."""
    transition: float = CSTR_TRANSITION
    """Length T of the reference's transition [min]."""
    q_f: tuple[tuple[float, float], tuple[float, float]] = tuple(map(tuple, CSTR_Q_F.tolist()))
    """Q_F (= Q~ of (3.29))."""
    r_f: float = float(CSTR_R_F[0, 0])
    """R_F (= R of (3.21))."""
    state_lower: tuple[float, float] = (0.1, 300.0)
    """Lower bounds of X on (c_A, T) [mol/l, K]."""
    state_upper: tuple[float, float] = (0.9, 400.0)
    """Upper bounds of X on (c_A, T) [mol/l, K]."""
    input_lower: float = 270.0
    """Lower bound of U on the coolant temperature [K]."""
    input_upper: float = 350.0
    """Upper bound of U on the coolant temperature [K]."""
    design_dt: float = 1e-3
    """Grid of the RDE, LP (3.39) and shrinking (3.44) [min]."""
    horizon: float = 1.0
    """T_p [min]."""
    period: float = 0.01
    """δ [min]."""
    intervals: int = 20
    """OCP intervals (inputs piecewise constant on T_p / intervals)."""
    terminal: Terminal = Terminal.LEVEL_SET
    """The terminal constraint: the time-varying level set (3.44), e = 0 or none (`Terminal`)."""
    end_penalty_weight: float = 0.0
    """η of (3.50); 0 drops the end penalty (Lemma 3.5)."""
    max_iterations: int = 50
    """SQP iterations per sample at most."""
    time_limit: float | None = None
    """Wall-time budget of each sample's SQP after the first [s] (`SQPOptions.time_limit`;
    None: none): seconds of wall time, not the model's minutes."""
    two_dof_period: float | None = None
    """Sampling period of the 2-DoF feedback [min]; None: continuous in time."""
    band: float = 0.01
    """Relative band |x_i - x_r,i| <= band |x_r,i| for the settling time."""
    duration: float = 25.0
    """Simulated time [min] (past the reference's end at 18 min)."""

    def __post_init__(self):
        check_time_limit(self.time_limit)
        states = np.asarray(self.initial_states, dtype=float)
        if states.ndim != 2 or states.shape[1] != 2 or states.shape[0] < 1 \
                or not np.all(np.isfinite(states)):
            raise ValueError(f"initial_states must be a list of (c_A, T) pairs, got "
                             f"{self.initial_states}")
        Box(self.state_lower, self.state_upper)
        Box([self.input_lower], [self.input_upper])
        for name in ("transition", "design_dt", "horizon", "period", "duration", "r_f"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        if self.period > self.horizon:
            raise ValueError(f"period δ = {self.period} exceeds the horizon T_p = {self.horizon}")
        if not 0 < self.band < 1:
            raise ValueError(f"band must lie in (0, 1), got {self.band}")
        if self.two_dof_period is not None and not self.two_dof_period > 0:
            raise ValueError(f"two_dof_period must be positive or None, got {self.two_dof_period}")


# --------------------------------------------------------------------------- offline design

@dataclass(frozen=True, eq=False)
class Design:
    """The offline design of 3.5.5 and how long each part took [s]."""

    model: CstrModel
    reference: object
    riccati: object
    level_sets: object
    constant_level: object
    times: dict


def model(config: Config) -> CstrModel:
    """The CSTR with the constraints of the Config."""
    return _model(config.state_lower, config.state_upper, config.input_lower,
                  config.input_upper)


def _model(state_lower, state_upper, input_lower, input_upper) -> CstrModel:
    m = CstrModel()
    m.state_bounds = Box(state_lower, state_upper)
    m.input_bounds = Box([input_lower], [input_upper])
    return m


def design(config: Config) -> Design:
    """Reference, RDE, LP (3.39), shrinking (3.44), computed once per process and data."""
    return _design(config.concentration_start, config.concentration_end, config.transition,
                   tuple(map(tuple, config.q_f)), config.r_f, tuple(config.state_lower),
                   tuple(config.state_upper), config.input_lower, config.input_upper,
                   config.design_dt)


@functools.lru_cache(maxsize=4)
def _design(c_A_start, c_A_end, transition, q_f, r_f, state_lower, state_upper, input_lower,
            input_upper, dt) -> Design:
    m = _model(state_lower, state_upper, input_lower, input_upper)
    times = {}
    start = time.perf_counter()
    reference = cstr_reference(m, c_A_start, c_A_end, transition)
    times["reference_s"] = time.perf_counter() - start
    start = time.perf_counter()
    riccati = design_riccati(reference, np.array(q_f), np.array([[r_f]]), dt=dt)
    times["riccati_s"] = time.perf_counter() - start
    start = time.perf_counter()
    level_sets = design_level_sets(riccati)
    times["level_sets_s"] = time.perf_counter() - start
    times["lp_clarabel_s"] = level_sets.lp_info["solve_time"]
    start = time.perf_counter()
    constant = compare_with_constant_level(level_sets)
    times["constant_level_s"] = time.perf_counter() - start
    return Design(m, reference, riccati, level_sets, constant, times)


def tabulated_gain(riccati):
    """t -> K(t) of (3.24) interpolated linearly on the design grid (constant after T);
    cheaper than `RiccatiDesign.K_at` inside an integrator, O(δt²) away from it."""
    t, K = riccati.t, riccati.K
    flat = K.reshape(t.size, -1)

    def gain(s: float) -> np.ndarray:
        s = min(max(float(s), 0.0), float(t[-1]))
        k = min(int(np.searchsorted(t, s, side="right")) - 1, t.size - 2)
        a = (s - t[k]) / (t[k + 1] - t[k])
        return ((1.0 - a) * flat[k] + a * flat[k + 1]).reshape(K.shape[1:])

    return gain


def two_dof_law(d: Design) -> TwoDofLaw:
    return TwoDofLaw(d.reference, tabulated_gain(d.riccati), d.model.input_bounds)


def problem(config: Config, d: Design | None = None) -> TrackingProblem:
    d = design(config) if d is None else d
    return TrackingProblem(
        model=d.model, reference=d.reference, Q=np.array(config.q_f), R=np.array([[config.r_f]]),
        horizon=config.horizon, intervals=config.intervals, terminal=terminal_set(config, d),
        end_penalty_weight=config.end_penalty_weight, terminal_law=two_dof_law(d),
        state_scale=[0.1, 10.0], input_scale=[10.0])


def terminal_set(config: Config, d: Design):
    """The terminal set of the configuration: the level sets of the design, e = 0 or none."""
    if config.terminal is Terminal.LEVEL_SET or config.end_penalty_weight > 0:
        # (3.50)'s end penalty uses the level sets' matrix as well.
        if config.terminal is not Terminal.LEVEL_SET:
            raise ValueError("end_penalty_weight > 0 needs terminal=level_set (3.50)")
        return d.level_sets
    return ZeroTerminalConstraint() if config.terminal is Terminal.EQUALITY else None


def controller(config: Config, d: Design | None = None) -> TrackingNMPC:
    return TrackingNMPC(problem(config, d), config.period,
                        SQPOptions(max_iterations=config.max_iterations,
                                   time_limit=config.time_limit))


# --------------------------------------------------------------------------- closed loops

@dataclass
class Handles:
    diagram: object
    plant: Cstr
    controller: object
    state_log: object
    control_log: object
    decisions: DecisionLogger | None


def build(config: Config, x0=None, kind: Controller = Controller.NMPC) -> Handles:
    """One closed loop: CSTR + NMPC (or 2-DoF controller) + loggers at δ."""
    d = design(config)
    x0 = config.initial_states[0] if x0 is None else x0
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("cstr", Cstr(d.model, x0=x0))
    if kind is Controller.NMPC:
        ctrl = builder.AddNamedSystem("tracking_nmpc", controller(config, d))
    else:
        ctrl = builder.AddNamedSystem("two_dof", TwoDofController(two_dof_law(d),
                                                                  config.two_dof_period))
    builder.Connect(plant.get_state_output_port(), ctrl.get_estimated_state_input_port())
    builder.Connect(ctrl.get_control_output_port(), plant.get_control_input_port())
    decisions = None
    if kind is Controller.NMPC:
        bounds = d.model.state_bounds
        decisions = builder.AddNamedSystem("decision_log", DecisionLogger(
            config.period, reducers={
                "terminal_violation": ctrl.terminal_violation,
                "prediction_state_violation": lambda dd: np.max(bounds.violation(dd.x_pred))}))
        builder.Connect(ctrl.get_predicted_trajectory_output_port(),
                        decisions.get_decision_input_port())
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, config.period)
    control_log = LogVectorOutput(ctrl.get_control_output_port(), builder, config.period)
    diagram = builder.Build()
    diagram.set_name(f"cstr_tracking_{kind.value}")
    return Handles(diagram, plant, ctrl, state_log, control_log, decisions)


def simulate_loop(config: Config, x0, kind: Controller, duration: float,
                  progress: bool = False) -> dict:
    """Simulate one loop; its signals on the δ grid (and the NMPC's per-sample records)."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    h = build(config, x0, kind)
    sim = Simulator(h.diagram)
    # Fifth-order error-controlled steps of at most δ: the clipped 2-DoF input has kinks
    # and the runaway of the 2-DoF loop is fast; accurate far below the 1e-4 error tested.
    ResetIntegratorFromFlags(sim, "runge_kutta5", config.period).set_target_accuracy(1e-10)
    simulate(h.diagram, sim, duration, progress, label=f"cstr_tracking {kind.value} x0={x0}")
    ctx = sim.get_context()
    xs, us = h.state_log.FindLog(ctx), h.control_log.FindLog(ctx)
    out = {"t": xs.sample_times(), "x": xs.data().T, "u": us.data().T}
    if h.decisions is not None:
        log = h.decisions
        out.update(
            sample_t=log.column("t"), solve_ms=1e3 * log.column("solve_time"),
            iterations=log.column("iterations"), success=log.column("success"),
            fallback=log.column("fallback"), converged=log.column("converged"),
            time_limited=log.column("time_limited"),
            terminal_violation=log.column("terminal_violation"),
            sample_u=log.column("u"), x_end=log.column("x_end"),
            prediction_state_violation=log.column("prediction_state_violation"))
    return out


def loop_metrics(config: Config, loop: dict) -> dict:
    """Tracking cost, settling time into the band, constraint violations, errors."""
    d = design(config)
    t, x, u = loop["t"], loop["x"], loop["u"]
    x_r, u_r = d.reference.state_and_input(t)
    e, w = x - x_r, u - u_r
    Q, R = np.array(config.q_f), np.array([[config.r_f]])
    stage = np.einsum("ki,ij,kj->k", e, Q, e) + np.einsum("ki,ij,kj->k", w, R, w)
    outside = np.any(np.abs(e) > config.band * np.abs(x_r), axis=1)
    last_out = np.flatnonzero(outside)
    if not last_out.size:
        band_time = float(t[0])
    elif last_out[-1] + 1 < t.size:
        band_time = float(t[last_out[-1] + 1])
    else:
        band_time = None
    state_violation = d.model.state_bounds.violation(x)
    input_violation = d.model.input_bounds.violation(u)
    error = np.linalg.norm(e, axis=1)
    after = t >= d.reference.T
    return {
        "x0": x[0].tolist(),
        "tracking_cost": float(np.trapezoid(stage, t)),
        "band_time": band_time,
        "state_violation_count": int(np.sum(state_violation > 0)),
        "input_violation_count": int(np.sum(input_violation > 0)),
        "max_state_violation": float(np.max(state_violation, initial=0.0)),
        "max_input_violation": float(np.max(input_violation, initial=0.0)),
        "max_temperature": float(np.max(x[:, 1])),
        "final_tracking_error": float(error[-1]),
        "max_error_after_reference_end": (float(np.max(error[after])) if after.any()
                                          else None),
    }


def solver_metrics(loop: dict, period: float | None = None) -> dict:
    """`solver_summary` of the NMPC's per-sample records (``period``: δ, for the
    deadline misses)."""
    statuses = [{"success": bool(s), "converged": bool(c), "fallback": bool(f),
                 "solve_time": 1e-3 * ms, "iterations": int(i), "time_limited": bool(tl)}
                for s, c, f, ms, i, tl in zip(
                    loop["success"], loop["converged"], loop["fallback"], loop["solve_ms"],
                    loop["iterations"], loop["time_limited"])]
    return solver_summary(statuses, period)


def nmpc_metrics(loop: dict, period: float) -> dict:
    """Solver records (``period``: δ in wall seconds), feasibility and the terminal
    constraint of the accepted predictions."""
    accepted = ~loop["fallback"]
    return {
        "solver": solver_metrics(loop, period),
        "first_sample_feasible": bool(accepted[0]),
        "infeasible_samples_after_first": int(np.sum(~accepted[1:])),
        "max_terminal_violation": float(np.max(loop["terminal_violation"][accepted],
                                               initial=0.0)),
    }


def design_metrics(d: Design) -> dict:
    ls, cmp = d.level_sets, d.constant_level
    return {
        "times_s": dict(d.times),
        "grid_points": int(ls.t.size),
        "pi_range": [float(ls.pi.min()), float(ls.pi.max())],
        "pi_tilde_range": [float(ls.pi_tilde.min()), float(ls.pi_tilde.max())],
        "pi_tilde_le_pi": bool(np.all(ls.pi_tilde <= ls.pi + 1e-12)),
        "constant_level": float(cmp.c),
        "volume_ratio_mean": cmp.mean_ratio,
        "volume_ratio_min": float(np.min(cmp.volume_time_varying / cmp.volume_constant)),
        "volume_ratio_max": float(np.max(cmp.volume_time_varying / cmp.volume_constant)),
        "lp": {k: ls.lp_info[k] for k in ("status", "iterations", "solve_time", "rows")},
        "shrinking": dict(ls.shrink_info),
    }


def run(config: Config = Config(), out_dir=None, duration=None, progress=True) -> Result:
    """The spread: NMPC and 2-DoF loops from every initial state, metrics and logs; with
    ``out_dir``: Figs. 3.4-3.6."""
    if progress:
        progress_note("cstr_tracking: designing the reference, P(t) (3.29), the level sets "
                      "(LP (3.39), shrinking (3.44))")
    d = design(config)
    duration = config.duration if duration is None else float(duration)
    loops = {kind: [simulate_loop(config, x0, kind, duration, progress)
                    for x0 in config.initial_states] for kind in Controller}
    comparison = []
    for i, x0 in enumerate(config.initial_states):
        entry = {"x0": list(x0)}
        for kind in Controller:
            entry[kind.value] = loop_metrics(config, loops[kind][i])
        # (the deadline in wall seconds: the model's time is in minutes)
        entry["nmpc"].update(nmpc_metrics(loops[Controller.NMPC][i], 60.0 * config.period))
        comparison.append(entry)
    nm = [c["nmpc"] for c in comparison]
    all_nmpc = {k: np.concatenate([lp[k] for lp in loops[Controller.NMPC]])
                for k in ("success", "fallback", "solve_ms", "iterations", "converged",
                          "time_limited")}
    metrics = {
        "scenario": "cstr_tracking",
        "sim_time": duration,
        "final_tracking_error": max(m["final_tracking_error"] for m in nm),
        "max_input_violation": max(m["max_input_violation"] for m in nm),
        "max_state_violation": max(m["max_state_violation"] for m in nm),
        "max_terminal_violation": max(m["max_terminal_violation"] for m in nm),
        "solver": {**solver_metrics(all_nmpc), "deadline_misses": sum(
            m["solver"]["deadline_misses"] for m in nm)},  # each loop's first sample apart
        "comparison": comparison,
        "design": design_metrics(d),
    }
    logs = _stack_logs(d, loops)
    result = Result(metrics, logs, None)
    if out_dir is not None:
        result.figures = draw_figures(config, d, logs, out_dir)
    return result


def _stack_logs(d: Design, loops: dict) -> dict:
    """Signals of all loops on a common δ grid (time along axis 0, then the initial state)."""
    n = min(lp["t"].size for kind in loops for lp in loops[kind])
    t = loops[Controller.NMPC][0]["t"][:n]
    x_r, u_r = d.reference.state_and_input(t)
    logs = {"t": t, "x_r": x_r, "u_r": u_r, "design_t": d.level_sets.t,
            "pi": d.level_sets.pi, "pi_tilde": d.level_sets.pi_tilde}
    for kind in Controller:
        logs[f"{kind.value}_x"] = np.stack([lp["x"][:n] for lp in loops[kind]], axis=1)
        logs[f"{kind.value}_u"] = np.stack([lp["u"][:n] for lp in loops[kind]], axis=1)
    ns = min(lp["sample_t"].size for lp in loops[Controller.NMPC])
    for key in ("sample_t", "solve_ms", "iterations", "success", "fallback",
                "terminal_violation", "x_end", "sample_u"):
        logs[f"nmpc_{key}"] = np.stack([lp[key][:ns] for lp in loops[Controller.NMPC]], axis=1)
    return logs


# --------------------------------------------------------------------------- figures

def terminal_tube(d: Design, t) -> np.ndarray:
    """Half-widths of the projection of L~_t onto each state axis:
    max e_i over {eᵀ(P + I)e <= π~²} = π~ sqrt(((P + I)⁻¹)_ii); shape (*t.shape, nx)."""
    M, radius = d.level_sets.terminal_region(t)
    return np.asarray(radius)[..., None] * np.sqrt(np.diagonal(np.linalg.inv(M), axis1=-2,
                                                               axis2=-1))


def _ellipse(M, level, center, n=200):
    """Points of {x | (x - c)ᵀ M (x - c) = level²} in the plane."""
    w, U = np.linalg.eigh(M)
    a = np.linspace(0.0, 2 * np.pi, n)
    circle = np.stack([np.cos(a), np.sin(a)], axis=-1)
    return center + level * (circle / np.sqrt(w)) @ U.T


@dataclass
class FigureData:
    """What Figs. 3.4-3.6 show (`figure_data`); time in minutes."""

    reference_t: np.ndarray
    reference_x: np.ndarray
    reference_u: np.ndarray
    """x_r, u_r over [0, ``config.duration``] (Fig. 3.4)."""
    transition: float
    """End T of the reference's transition."""
    level_t: np.ndarray
    pi: np.ndarray
    pi_tilde: np.ndarray
    """π (LP (3.39)) and π~ (3.44) on the design grid (Fig. 3.5)."""
    constant_level: float
    """The largest constant level c."""
    volume_t: np.ndarray
    volume_time_varying: np.ndarray
    volume_constant: np.ndarray
    volume_ratio_mean: float
    plane_reference: np.ndarray
    """x_r on the design grid, in the c_A-T plane."""
    ellipses: list
    """(L_t, L~_t) boundary points along the reference every 1.5 min."""
    t: np.ndarray
    x_r: np.ndarray
    u_r: np.ndarray
    tube: np.ndarray
    """Closed-loop grid, reference on it and the half-widths of L~_t (`terminal_tube`)."""
    loops: dict
    """{"two_dof": (x, u), "nmpc": (x, u)}, stacked over the initial states (axis 1)."""
    state_bounds: tuple
    """((lower, upper) of c_A, (lower, upper) of T)."""
    input_bounds: tuple
    horizon: float
    period: float


def figure_data(config: Config, d: Design, logs: dict) -> FigureData:
    """The data of Figs. 3.4-3.6 from the design and the logs of `run`."""
    b, ib, ls = d.model.state_bounds, d.model.input_bounds, d.level_sets
    t_ref = np.linspace(0.0, config.duration, 1001)
    x_ref, u_ref = d.reference.state_and_input(t_ref)
    ellipses = []
    for tk in np.arange(0.0, d.reference.T + 1e-9, 1.5):
        M, c = d.riccati.shape_matrix(tk), d.reference.state(np.array(tk))
        ellipses.append(tuple(_ellipse(M, float(level), c)
                              for level in (ls.pi_at(tk), ls.pi_tilde_at(tk))))
    cmp = d.constant_level
    return FigureData(
        reference_t=t_ref, reference_x=x_ref, reference_u=u_ref, transition=d.reference.T,
        level_t=ls.t, pi=ls.pi, pi_tilde=ls.pi_tilde, constant_level=cmp.c,
        volume_t=cmp.t, volume_time_varying=cmp.volume_time_varying,
        volume_constant=cmp.volume_constant, volume_ratio_mean=cmp.mean_ratio,
        plane_reference=d.reference.state(ls.t), ellipses=ellipses,
        t=logs["t"], x_r=logs["x_r"], u_r=logs["u_r"], tube=terminal_tube(d, logs["t"]),
        loops={kind.value: (logs[f"{kind.value}_x"], logs[f"{kind.value}_u"])
               for kind in Controller},
        state_bounds=((b.lower[0], b.upper[0]), (b.lower[1], b.upper[1])),
        input_bounds=(ib.lower[0], ib.upper[0]), horizon=config.horizon,
        period=config.period)


def draw_figures(config: Config, d: Design, logs: dict, out_dir) -> list:
    """Figs. 3.4 (reference), 3.5 (level sets) and 3.6 (closed loops) into ``out_dir``."""
    from drake_mpfc.viz.figures import cstr_tracking as draw

    return draw.all_figures(figure_data(config, d, logs), out_dir)


def figures(out_dir, config: Config | None = None, duration=None) -> list:
    """Figs. 3.4-3.6: runs the spread of ``config`` (default: the thesis's) over
    ``duration`` (default: ``config.duration``) and draws it, as `run` does."""
    config = Config() if config is None else config
    return run(config, out_dir=out_dir, duration=duration).figures
