"""Wiring and metrics shared by the path-following scenarios (car, robot, ship).

`AddPathFollowingLoop` closes the loop of (5.17) around a plant's ports: the timing
law beside the plant, the MPFC measuring both; the loggers of `LogLoop` (plant state,
path state, u and v, the decisions); between plant and controller the `Faults` of a run
(seeded measurement noise, a constant input bias, a one-period delay of the input) and,
for offset-free MPFC, the `DisturbanceEstimator` of (x, d) (`offset_free_estimator`).
`collect_logs` reads them after a simulation, `path_following_metrics` computes what
every path-following run reports; `check_prediction_model`, `check_sampling` and
`check_faults` validate a Config's fields.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from drake_mpfc.bounds import check_vector
from drake_mpfc.controllers.decision_log import DecisionLogger
from drake_mpfc.controllers.estimator import DisturbanceEstimator
from drake_mpfc.controllers.loop_log import LogLoop, LoopLog
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.shooting import substeps_over
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.problems import MPFCProblem
from drake_mpfc.timing import TimingLawSystem

from .base import SOFT_BOUND_METRICS, SOLVER_METRICS, prefixed, simulate_to_failure, solver_summary


class Mode(enum.Enum):
    """How the controller solves each sample's OCP."""

    SQP = "sqp"
    """Iterate to convergence every sample."""
    RTI = "rti"
    """One SQP iteration (one QP) per sample, after a converged first sample."""


PREDICTION_MODELS = ("hand_written", "symbolic")
"""The prediction models a path-following Config can name: the plant's hand-written model
or the same equations as a `SymbolicPlantModel` (derivatives generated)."""


def check_prediction_model(model: str) -> str:
    """``model`` if it is one of `PREDICTION_MODELS`, else a ValueError naming them."""
    if model not in PREDICTION_MODELS:
        raise ValueError(f"model must be one of {', '.join(map(repr, PREDICTION_MODELS))}, "
                         f"got {model!r}")
    return model


def mpfc_controller(problem: MPFCProblem, period: float, mode: Mode, max_iterations: int,
                    hessian: str = "gauss_newton", condensing: int = 1,
                    time_limit: float | None = None, active_set: bool = False,
                    multistart: bool = False) -> MPFC:
    """The MPFC of a scenario: full SQP or real-time iteration."""
    iterations = 1 if mode is Mode.RTI else max_iterations
    return MPFC(problem, period, SQPOptions(max_iterations=iterations, hessian=hessian,
                                            condensing=condensing, time_limit=time_limit,
                                            active_set=active_set), multistart=multistart)


@dataclass(frozen=True)
class Faults:
    """What a closed loop suffers besides its model: all off by default, all deterministic.

    The scenarios' Configs carry the same four fields (``measurement_noise``,
    ``input_bias``, ``delay``, ``seed``; `Faults.of` reads them), so ``--set`` reaches
    them, and metrics.json records them under ``faults``.
    """

    measurement_noise: tuple[float, ...] = ()
    """Standard deviation of a Gaussian noise on each measured state (nx entries; empty:
    none), drawn anew at every sample t_k = k δ: w_k from a generator seeded by
    (``seed``, k), the same in every run. The timing law's z is the controller's own
    state and is measured exactly."""
    input_bias: tuple[float, ...] = ()
    """A constant added to each input the plant receives (nu entries; empty: none)."""
    delay: bool = False
    """The input computed from the measurement at t_k reaches the plant at t_{k+1}
    (the hold's pieces delayed by δ); ũ of the problem is applied over [t_0, t_1)."""
    seed: int = 0

    @classmethod
    def of(cls, config) -> Faults:
        return cls(tuple(config.measurement_noise), tuple(config.input_bias),
                   bool(config.delay), int(config.seed))

    def check(self, nx: int, nu: int) -> Faults:
        """Sizes and signs (a ValueError naming the field); returns self."""
        if self.measurement_noise:
            noise = check_vector(self.measurement_noise, nx, "measurement_noise")
            if np.any(noise < 0):
                raise ValueError(f"measurement_noise must be >= 0, got {noise.tolist()}")
        if self.input_bias:
            check_vector(self.input_bias, nu, "input_bias")
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        return self

    @property
    def active(self) -> bool:
        return bool(self.noisy or self.input_bias and any(self.input_bias) or self.delay)

    @property
    def noisy(self) -> bool:
        return bool(self.measurement_noise) and any(self.measurement_noise)


def check_sampling(period, horizon, intervals) -> None:
    """δ > 0, T_p >= δ and a positive integer number of intervals (a ValueError naming
    the field)."""
    for name, value in (("period", period), ("horizon", horizon)):
        if isinstance(value, bool) or not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value}")
    if horizon < period:
        raise ValueError(f"horizon T_p = {horizon} is shorter than the period δ = {period}")
    if isinstance(intervals, bool) or int(intervals) != intervals or intervals < 1:
        raise ValueError(f"intervals must be a positive integer, got {intervals}")


def check_speed_reference(speed, unit: str) -> None:
    """None or a positive finite speed along the path (a ValueError naming the field)."""
    if speed is None:
        return
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not (
            np.isfinite(speed) and speed > 0):
        raise ValueError(f"speed_reference must be a positive speed [{unit}] or null, got "
                         f"{speed!r}")


def plant_parameters(overrides, defaults):
    """The parameter dataclass ``defaults`` with ``overrides`` ({name: number}) applied:
    the simulated plant's parameters (the controller keeps its nominal model). An unknown
    name, a value that is not a number or a value the parameters refuse is a ValueError
    naming the valid names."""
    valid = [f.name for f in dataclasses.fields(defaults)]
    if not isinstance(overrides, dict):
        raise ValueError(f"plant_params must be a mapping of names to numbers, got "
                         f"{overrides!r}")
    unknown = sorted(set(overrides) - set(valid))
    if unknown:
        raise ValueError(f"plant_params: unknown parameter{'s' * (len(unknown) > 1)} "
                         f"{', '.join(map(repr, unknown))}; valid: {', '.join(valid)}")
    for name, value in overrides.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"plant_params[{name!r}] must be a number, got {value!r}")
    try:
        return dataclasses.replace(defaults, **{k: float(v) for k, v in overrides.items()})
    except (TypeError, ValueError) as err:
        raise ValueError(f"plant_params: {err}") from None


def check_faults(config, nx: int, nu: int) -> None:
    """Validate a Config's fault fields (call it in ``__post_init__``)."""
    Faults.of(config).check(nx, nu)


class MeasurementNoise(LeafSystem):
    """y = x + w_k on [t_k, t_{k+1}), w_k ~ N(0, diag(σ²)) from a generator seeded by
    (seed, k): deterministic, the same noise in every run with the same seed.

    @system
    name: MeasurementNoise
    input_ports:
    - x
    output_ports:
    - y
    @endsystem
    """

    def __init__(self, sigma, period: float, seed: int = 0):
        super().__init__()
        self.sigma = np.asarray(sigma, dtype=float)
        self.period, self.seed = float(period), int(seed)
        n = self.sigma.size
        self._x = self.DeclareVectorInputPort("x", n)
        self.DeclareVectorOutputPort(
            "y", n, lambda c, o: o.SetFromVector(self._x.Eval(c) + self.noise(c.get_time())),
            {self.time_ticket(), self._x.ticket()})

    def noise(self, t: float) -> np.ndarray:
        """w_k of the sample holding t."""
        k = int(np.floor(t / self.period + 1e-9))
        return self.sigma * np.random.default_rng([self.seed, k]).standard_normal(self.sigma.size)


class InputBias(LeafSystem):
    """y = u + b.

    @system
    name: InputBias
    input_ports:
    - u
    output_ports:
    - y
    @endsystem
    """

    def __init__(self, bias):
        super().__init__()
        self.bias = np.asarray(bias, dtype=float)
        self._u = self.DeclareVectorInputPort("u", self.bias.size)
        self.DeclareVectorOutputPort("y", self.bias.size,
                                     lambda c, o: o.SetFromVector(self._u.Eval(c) + self.bias),
                                     {self._u.ticket()})


class InputDelay(LeafSystem):
    """The piecewise-constant input u (pieces of h) delayed by ``steps`` pieces; the
    initial value before.

    @system
    name: InputDelay
    input_ports:
    - u
    output_ports:
    - y
    @endsystem

    At each t_j = j h (j >= 1) the value held over [t_{j-1}, t_j) (Drake's discrete
    updates read the state before the instant's updates) enters a buffer of ``steps``
    pieces; the output is the oldest.
    """

    def __init__(self, initial, h: float, steps: int):
        super().__init__()
        initial = np.asarray(initial, dtype=float).reshape(-1)
        self.n, self.steps = initial.size, int(steps)
        self._u = self.DeclareVectorInputPort("u", self.n)
        self._buffer = self.DeclareDiscreteState(BasicVector(np.tile(initial, self.steps)))
        self.DeclarePeriodicDiscreteUpdateEvent(h, h, self._push)
        self.DeclareVectorOutputPort(
            "y", self.n, lambda c, o: o.SetFromVector(
                c.get_discrete_state(self._buffer).get_value()[: self.n]),
            {self.discrete_state_ticket(self._buffer)})

    def _push(self, context, state):
        buffer = context.get_discrete_state(self._buffer).get_value()
        state.get_mutable_vector(self._buffer).SetFromVector(
            np.r_[buffer[self.n:], self._u.Eval(context)])


@dataclass
class PathFollowingLoopHandles:
    """What `AddPathFollowingLoop` added; ``log.logs(context)`` reads the loggers after a
    simulation (`LoopLog`)."""

    controller: MPFC
    timing: TimingLawSystem
    log: LoopLog
    faults: Faults = Faults()
    estimator: DisturbanceEstimator | None = None

    @property
    def decisions(self) -> DecisionLogger:
        return self.log.decisions


@dataclass
class RobotLoopHandles:
    """A robot's closed loop: its diagram, the `MultibodyPlant`, the loop and MeshCat's
    visualizer (for the recording) and instance, each None where not added."""

    diagram: object
    plant: object
    loop: PathFollowingLoopHandles
    visualizer: object | None
    meshcat: object | None


def simulate_robot_loop(build, config, x0, out_dir, duration, progress, meshcat, label):
    """Build a robot scenario's loop (``build(config, meshcat)`` -> `RobotLoopHandles`),
    start its plant at x0 = (q, v) and simulate it (to ``duration``, else
    ``config.duration``), drawn live where MeshCat is on: given, or made for ``out_dir``
    when ``config.meshcat`` (`publish_robot_run` replays it afterwards). Returns
    (handles, `collect_logs` of the run, the one-line error that stopped it or None)."""
    from pydrake.systems.analysis import Simulator

    if meshcat is None and config.meshcat and out_dir is not None:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    h = build(config, meshcat)
    sim = Simulator(h.diagram)
    ctx = sim.get_context()
    h.plant.SetPositionsAndVelocities(h.plant.GetMyMutableContextFromRoot(ctx),
                                      np.asarray(x0, dtype=float))
    sim.get_mutable_integrator().set_target_accuracy(1e-8)
    _, error = simulate_to_failure(h.diagram, sim, config.duration if duration is None
                                   else duration, progress, label=label)
    return h, collect_logs(h.loop, ctx), error


def publish_robot_run(h: RobotLoopHandles, logs: dict, out_dir, space, **view) -> list:
    """The run's playback in ``h.meshcat`` (`drake_mpfc.viz.export_robot_recording`: the
    path in joint or task ``space``, the tool's trace, the reference p(θ(t)), t and θ)
    and, with ``out_dir``, OUT/meshcat.html: [the page], else []. ``view``: the tool and
    camera keywords of `export_robot_recording`."""
    from drake_mpfc.viz.meshcat import export_robot_recording

    page = export_robot_recording(h.meshcat, h.diagram, logs["t"], logs["x"], logs["z"][:, 0],
                                  h.loop.controller.problem.path, out_dir, space=space,
                                  title=h.diagram.get_name(), **view)
    return [] if page is None else [page]


def hold_interval(controller: MPFC) -> float:
    """The interval on which the controller's input is constant: the OCP's h where it is
    shorter than δ (the hold applies the prediction piece by piece), else δ."""
    step = controller.ocp.step
    return step if step < controller.period * (1 - 1e-9) else controller.period


def offset_free_estimator(controller: MPFC, measurement_std, process_std,
                          disturbance_std) -> DisturbanceEstimator:
    """The `DisturbanceEstimator` of offset-free MPFC for ``controller`` (whose plant is an
    `InputDisturbanceModel`): its nominal model and kind of disturbance, at the hold's
    interval, RK4 with the OCP's substeps per interval h."""
    plant = controller.problem.plant
    h = hold_interval(controller)
    substeps = substeps_over(h, controller.ocp.step, controller.ocp.substeps)
    return DisturbanceEstimator(plant.model, h, measurement_std, process_std, disturbance_std,
                                substeps=substeps, gain=plant.gain)


def AddPathFollowingLoop(builder: DiagramBuilder, state_port, control_port, controller: MPFC,
                         z0, log_period: float | None = None, faults: Faults | None = None,
                         predictions: bool = False, reducers=None,
                         estimator: DisturbanceEstimator | None = None
                         ) -> PathFollowingLoopHandles:
    """Add the timing law, the controller and loggers to ``builder`` and close the loop.

    ``state_port`` is the plant's state output (the controller's measurement),
    ``control_port`` its control input; ``z0`` the timing law's initial path state. Adds
    the systems "mpfc", "timing_law" and "decision_log" (the controller's decision at
    every sample) and loggers "state_log", "path_state_log", "control_log" and "v_log"
    of x, z, u and v every ``log_period`` seconds (default: the controller's period).
    The state log is the plant's true state, the control log the controller's output.

    ``faults``: "measurement_noise" between the plant's state and the controller,
    "input_bias" and (with ``delay``) "input_delay" between the controller's control
    and the plant. ``predictions`` and ``reducers`` go to the `DecisionLogger`.

    ``estimator`` (offset-free MPFC, "estimator"): between the measurement and the
    controller, fed with the controller's control (what it commands, before any fault);
    its estimated disturbance goes to the controller.
    """
    faults = Faults() if faults is None else faults.check(controller.nx, controller.nu)
    controller = builder.AddNamedSystem("mpfc", controller)
    timing = builder.AddNamedSystem("timing_law",
                                    TimingLawSystem(controller.problem.timing, z0))
    measured = state_port
    if faults.noisy:
        noise = builder.AddNamedSystem("measurement_noise", MeasurementNoise(
            faults.measurement_noise, controller.period, faults.seed))
        builder.Connect(state_port, noise.get_input_port())
        measured = noise.get_output_port()
    if estimator is not None:
        if controller.get_estimated_disturbance_input_port() is None:
            raise ValueError("an estimator needs an MPFC whose plant is an "
                             "InputDisturbanceModel")
        estimator = builder.AddNamedSystem("estimator", estimator)
        builder.Connect(measured, estimator.get_measurement_input_port())
        builder.Connect(controller.get_control_output_port(),
                        estimator.get_control_input_port())
        builder.Connect(estimator.get_estimated_disturbance_output_port(),
                        controller.get_estimated_disturbance_input_port())
        measured = estimator.get_estimated_state_output_port()
    builder.Connect(measured, controller.get_estimated_state_input_port())
    builder.Connect(timing.get_z_output_port(), controller.get_path_state_input_port())
    applied = controller.get_control_output_port()
    if faults.delay:
        h = hold_interval(controller)
        delay = builder.AddNamedSystem("input_delay", InputDelay(
            controller.problem.u_offset, h, int(round(controller.period / h))))
        builder.Connect(applied, delay.get_input_port())
        applied = delay.get_output_port()
    if faults.input_bias and any(faults.input_bias):
        bias = builder.AddNamedSystem("input_bias", InputBias(faults.input_bias))
        builder.Connect(applied, bias.get_input_port())
        applied = bias.get_output_port()
    builder.Connect(applied, control_port)
    builder.Connect(controller.get_virtual_input_output_port(), timing.get_v_input_port())
    log = LogLoop(builder, controller, state_port, timing.get_z_output_port(), log_period,
                  predictions, reducers)
    return PathFollowingLoopHandles(controller, timing, log, faults, estimator)


def collect_logs(handles: PathFollowingLoopHandles, context) -> dict[str, np.ndarray]:
    """The loop's signals after a simulation (`LoopLog.logs`); of an offset-free loop also
    the estimator's final d̂ ("disturbance_estimate")."""
    logs = handles.log.logs(context)
    if handles.estimator is not None:
        est = handles.estimator
        _, xi, _ = est.stored(est.GetMyContextFromRoot(context))
        logs["disturbance_estimate"] = xi[est.nx:].copy()
    return logs


def path_following_metrics(name: str, controller: MPFC, logs: dict, error=None,
                           end_tolerance: float = 0.01) -> dict:
    """The metrics every path-following run reports (see the CLI's metrics.json).

    The path error is measured on the branch of the angles the controller chose.
    ``error``: the `SimulationError` that stopped the run early (reported as
    ``error``, the metrics being those of the run up to it), or None.
    """
    pb = controller.problem
    th = logs["z"][:, 0]
    e = logs["path_error"]
    theta_dot = pb.timing.f(logs["z"], logs["v"])[:, 0]
    reached = np.flatnonzero(th >= pb.path.domain[1] - end_tolerance)
    u, v = logs["sample_u"], logs["sample_v"][:, 0]
    input_violation = max(
        float(np.max(pb.plant.input_bounds.violation(u), initial=0.0)),
        float(np.max(np.maximum(pb.v_bounds[0] - v, v - pb.v_bounds[1]), initial=0.0)))
    preparation = logs.get("preparation_ms", np.zeros(len(logs["solve_ms"])))
    limited = logs.get("time_limited", np.zeros(len(logs["solve_ms"]), dtype=bool))
    statuses = [{"success": bool(s), "converged": bool(c), "fallback": bool(f),
                 "solve_time": 1e-3 * ms, "iterations": int(i), "preparation_time": 1e-3 * pm,
                 "soft_violation": float(w), "time_limited": bool(tl)}
                for s, c, f, ms, i, pm, w, tl in zip(
                    logs["success"], logs["converged"], logs["fallback"], logs["solve_ms"],
                    logs["iterations"], preparation, logs["soft_violation"], limited)]
    metrics = {
        "scenario": name,
        "sim_time": float(logs["t"][-1]),
        "final_path_error": float(e[-1]),
        "theta_final": float(th[-1]),
        "path_end_time": float(logs["t"][reached[0]]) if reached.size else None,
        "min_theta_dot": float(np.min(theta_dot)),
        "max_input_violation": input_violation,
        "max_state_violation": float(np.max(pb.plant.state_bounds.violation(logs["x"]),
                                            initial=0.0)),
        "solver": solver_summary(statuses, controller.period),
    }
    guesses = controller.solver.qp.active_set
    metrics["solver"]["qp_guesses_tried"] = 0 if guesses is None else guesses.tried
    metrics["solver"]["qp_guesses_held"] = 0 if guesses is None else guesses.held
    if error is not None:
        metrics["error"] = str(error)
    return metrics


PATH_FOLLOWING_METRICS: dict[str, str] = {
    "scenario": "the scenario's name",
    "sim_time": "simulated time at the end of the run [s]",
    "final_path_error": "|h(x) - p(θ)| at the end of the run (the output's unit)",
    "theta_final": "θ at the end of the run",
    "path_end_time": "first time θ reached the path's end θ1 [s] (null: never)",
    "min_theta_dot": "smallest θ' of the run (>= 0: never backwards)",
    "max_input_violation": "largest violation of the input bounds U and V by an applied input",
    "max_state_violation": "largest violation of the state bounds X by the plant's state",
    **prefixed("solver", SOLVER_METRICS),
    **prefixed("solver", SOFT_BOUND_METRICS),
    "solver.qp_guesses_tried": "QPs of the OCP first solved on the active set of the QP "
                               "before (`SQPOptions.active_set`; 0 without)",
    "solver.qp_guesses_held": "of those, the QPs whose guess held: no interior-point solve "
                              "of the full QP",
    "error": "why the run stopped early (only then)",
}
"""The keys of `path_following_metrics`, shared by the path-following scenarios."""

FAULT_METRICS: dict[str, str] = {
    "faults.measurement_noise": "standard deviation of the noise on each measured state",
    "faults.input_bias": "constant added to each applied input",
    "faults.delay": "the input computed at t_k was applied at t_{k+1}",
    "faults.seed": "seed of the measurement noise",
    "faults.plant_params": "overrides of the simulated plant's parameters (ship)",
    "faults.payload": "mass at the tool of the simulated arm [kg] (robot)",
    "faults.offset_free": "offset-free MPFC: the estimator's x̂ and d̂ predicted with",
    "faults.disturbance_estimate": "the estimator's final d̂ (offset-free runs)",
}
"""The keys of `fault_metrics`."""

OPTIONAL_FAULT_METRICS = frozenset({"faults.plant_params", "faults.payload",
                                    "faults.offset_free", "faults.disturbance_estimate"})
"""Written where the scenario has the option (plant_params, payload, offset_free) or the
run was offset-free (disturbance_estimate)."""


def fault_metrics(faults: Faults, config=None, logs=None) -> dict:
    """The faults of a run as metrics.json records them; with ``config``, also the
    ``plant_params``, ``payload`` and ``offset_free`` it has; with ``logs`` of an
    offset-free run, the final ``disturbance_estimate`` d̂."""
    out = {"measurement_noise": list(faults.measurement_noise),
           "input_bias": list(faults.input_bias), "delay": faults.delay,
           "seed": faults.seed}
    if hasattr(config, "plant_params"):
        out["plant_params"] = dict(config.plant_params)
    if hasattr(config, "payload"):
        out["payload"] = float(config.payload)
    if hasattr(config, "offset_free"):
        out["offset_free"] = bool(config.offset_free)
    if logs is not None and "disturbance_estimate" in logs:
        out["disturbance_estimate"] = np.asarray(logs["disturbance_estimate"]).tolist()
    return out
