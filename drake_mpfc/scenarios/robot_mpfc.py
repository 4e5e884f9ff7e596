"""Output MPFC of the 2-DoF robot from its URDF, terminal region of Appendix F (Section 5.2.2).

The plant is the URDF's `MultibodyPlant` (joint torques in, state out); the
controller predicts with `TwoLinkArmModel`, the same dynamics (5.21), and follows
the joint-space path (5.23) with the timing law θ'' = v, the cost of Remark 5.2 and
the terminal region (5.25): (e, e')ᵀ P_ξ (e, e') <= c², z in E_z.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from drake_mpfc.bounds import Box, check_flag
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.options import check_condensing, check_time_limit
from drake_mpfc.plants.disturbance import InputDisturbanceModel
from drake_mpfc.plants.two_link_arm import TOOL_TIP_OFFSET, AddTwoLinkArm, TwoLinkArmModel
from drake_mpfc.problems import MPFCProblem, braking_speed_reference, tool_speed_reference
from drake_mpfc.thesis.robot import (
    PLANT_PARAMS,
    ROBOT_TERMINAL_RADIUS,
    ROBOT_V_BOUND,
    robot_path,
    robot_terminal_region,
    two_link_arm_symbolic_model,
)
from drake_mpfc.timing import IntegratorChainTimingLaw

from .base import Result, config_errors, progress_note, with_progress
from .path_following import (
    FAULT_METRICS,
    OPTIONAL_FAULT_METRICS,
    PATH_FOLLOWING_METRICS,
    AddPathFollowingLoop,
    Faults,
    Mode,
    RobotLoopHandles,
    check_faults,
    check_prediction_model,
    check_sampling,
    check_speed_reference,
    fault_metrics,
    mpfc_controller,
    offset_free_estimator,
    path_following_metrics,
    publish_robot_run,
    simulate_robot_loop,
)

THESIS_SECTION = "5.2.2"

METRICS: dict[str, str] = {
    **PATH_FOLLOWING_METRICS,
    "max_joint_speed": "largest |q1'|, |q2'| of the plant [rad/s] (bound (5.22b): 3 rad/s)",
    **FAULT_METRICS,
}
"""The keys of this scenario's metrics.json (nested records as ``outer.inner``)."""

OPTIONAL_METRICS = OPTIONAL_FAULT_METRICS

# PLANT_PARAMS: the URDF's g2 = 25 kg * 9.81 m/s^2 * 1 m = 245.25 N m (Table 5.1 rounds to
# 245.3; docs/thesis_examples.md, D3); the prediction model uses the plant's value.
_speeds = np.array([0.0, 0.0, 1.0, 1.0])
_w, _u = PLANT_PARAMS.joint_speed_limit, PLANT_PARAMS.torque_limit
SCALE = ([1.0, 1.0, _w, _w, 5.3, 1.0], [_u, _u, 50.0])
"""The solver's scaling of (q, q', θ, θ') and (u, v): the magnitudes of the bounds and of
the path's domain (fewer interior-point iterations than unit scales)."""

ARM_VIEW = dict(tool_offset=TOOL_TIP_OFFSET, marker_radius=0.075)
"""The arm's playback: the tool tip's sphere (r = 0.06) traced, a translucent halo of
r = 0.075 at the reference (the camera frames the path, the trace and the arm)."""


@dataclass(frozen=True)
class Config:
    """The thesis's settings of 5.2.2 (docs/thesis_examples.md, "Robot")."""

    x0: tuple[float, float, float, float] = (-5.86, 2.43, 0.0, 0.0)
    """Initial (q1, q2, q1', q2') [rad, rad/s]; any 2π-branch (the controller picks one)."""
    theta0: float = -5.3
    """θ(0), in the path's domain [-5.3, 0]."""
    horizon: float = 0.75
    """T_p [s]."""
    period: float = 0.005
    """δ [s]."""
    intervals: int = 30
    """OCP intervals (RK4, inputs piecewise constant per interval)."""
    q: tuple[float, ...] = (1e5, 1e5, 10.0, 10.0, 5.0)
    """Q on (e, e', θ)."""
    r: tuple[float, float, float] = (1e-6, 1e-6, 1e-4)
    """R on (u - ũ, v); ũ = g(p(0))."""
    v_bound: float = ROBOT_V_BOUND
    """|v| <= v_bound on the virtual input v = θ'' (5.22c) [1/s²]."""
    speed_margin: float = 0.01
    """Back-off of the joint-speed bound in the OCP [rad/s]: the bound is imposed at the
    nodes (every 25 ms), the plant may exceed a node value in between."""
    terminal_region: bool = True
    """Use the terminal region (5.25); otherwise no terminal constraint."""
    terminal_radius: float | None = ROBOT_TERMINAL_RADIUS
    """c of (5.25); None: the radius (F.9) computed from the bounds (2.65 here)."""
    mode: Mode = Mode.SQP
    """Full SQP per sample or one real-time iteration (`Mode`)."""
    max_iterations: int = 50
    """SQP iterations per sample at most (a real-time iteration takes one)."""
    time_limit: float | None = None
    """Wall-time budget of each sample's SQP after the first [s] (`SQPOptions.time_limit`;
    None: none)."""
    condensing: int = 1
    """Partial condensing of the real-time iteration's QPs (`SQPOptions.condensing`; a
    full SQP keeps the sparse QP): the states inside blocks of this many intervals are
    eliminated before Clarabel (1: none). 3 gives the robot's real-time iteration its
    shortest feedback (`benchmarks/robot_rti.py`)."""
    active_set: bool = False
    """Each QP first solved on the active set of the QP before, checked against the full
    QP (`SQPOptions.active_set`): the converged SQP's feedback 0.76 over the whole path and
    0.89 in the transient, the real-time iteration's 1.11 (`benchmarks/robot_mpfc.py`,
    `benchmarks/robot_rti.py`)."""
    duration: float = 4.0
    """Simulated time [s]."""
    meshcat: bool = True
    """Record the run in MeshCat and export OUT/meshcat.html."""
    model: str = "hand_written"
    """The OCP's prediction model: "hand_written" (`TwoLinkArmModel`) or "symbolic" (the
    same (5.21) as a `SymbolicPlantModel`, `two_link_arm_symbolic_model`). The simulated
    plant is the URDF's either way."""
    measurement_noise: tuple[float, ...] = ()
    """Standard deviation of the noise on each measured state (empty: none; see
    `drake_mpfc.scenarios.path_following.Faults`)."""
    input_bias: tuple[float, ...] = ()
    """A constant added to each input the plant receives (empty: none)."""
    delay: bool = False
    """The input computed at t_k is applied at t_{k+1}."""
    seed: int = 0
    """Seed of the measurement noise."""
    speed_reference: float | None = None
    """Velocity assignment: the speed |d/dt p(θ)| [rad/s] at which the joints should move
    along the path (`tool_speed_reference`); the cost weights θ' - θ'_ref(θ) by
    ``speed_weight`` instead of θ by Q's last entry. None: the thesis's cost (5.24)."""
    speed_weight: float = 1e3
    """The weight of (θ' - θ'_ref)² with a speed reference: 1e3 holds the speed to 0.1 %
    once on the path; the thesis's θ weight (5) would let the path-error terms (1e5) trade
    about 10 % of it."""
    payload: float = 0.0
    """A mass [kg] at the tool (the tip of link 2) of the simulated arm (`AddTwoLinkArm`);
    the controller predicts with the nominal (5.21)."""
    offset_free: bool = False
    """Offset-free MPFC: the OCP predicts with x' = f(x, u + d̂), a constant torque offset
    d̂, x̂ and d̂ from a `DisturbanceEstimator` (an EKF of (x, d)) between the measurement
    and the controller."""
    disturbance_std: float = 5.0
    """σ_d of the estimator's torque offset per 5 ms step [N m] (offset_free)."""

    def __post_init__(self):
        check_time_limit(self.time_limit)
        check_prediction_model(self.model)
        check_condensing(self.condensing)
        check_flag(self.active_set, "active_set")
        if not (np.isfinite(self.payload) and self.payload >= 0):
            raise ValueError(f"payload must be a mass >= 0 [kg], got {self.payload}")
        if not (np.isfinite(self.disturbance_std) and self.disturbance_std > 0):
            raise ValueError(f"disturbance_std must be positive, got {self.disturbance_std}")
        check_speed_reference(self.speed_reference, "rad/s")
        if not (np.isfinite(self.speed_weight) and self.speed_weight > 0):
            raise ValueError(f"speed_weight must be positive and finite, got "
                             f"{self.speed_weight}")
        check_faults(self, 4, 2)
        check_sampling(self.period, self.horizon, self.intervals)
        if self.terminal_radius is not None and not (np.isfinite(self.terminal_radius)
                                                     and self.terminal_radius > 0):
            raise ValueError(f"terminal_radius must be positive (or null for the radius "
                             f"(F.9)), got {self.terminal_radius}")
        if len(self.x0) != 4 or not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0 must be 4 finite numbers, got {self.x0}")
        if np.max(np.abs(self.x0[2:])) > PLANT_PARAMS.joint_speed_limit:
            raise ValueError(f"the joint speeds of x0 {self.x0[2:]} exceed the bound "
                             f"{PLANT_PARAMS.joint_speed_limit:.4f} rad/s (1.5π)")
        if not -5.3 <= self.theta0 <= 0.0:
            raise ValueError(f"theta0 must lie in the path's domain [-5.3, 0], got {self.theta0}")
        if self.duration <= 0 or self.period <= 0 or self.horizon < self.period:
            raise ValueError("need duration > 0 and 0 < period <= horizon")


def speed_reference(config: Config, path):
    """The joints' speed along the path (velocity assignment), brought to rest at its end
    θ = 0 within the virtual input's bound (`braking_speed_reference`); None without."""
    if config.speed_reference is None:
        return None
    return braking_speed_reference(tool_speed_reference(path, config.speed_reference), path,
                                   config.v_bound)


def problem(config: Config) -> MPFCProblem:
    model, path = TwoLinkArmModel(PLANT_PARAMS), robot_path()
    region = robot_terminal_region(model, path, virtual_input_bounds=(-config.v_bound,
                                                                      config.v_bound))
    if config.terminal_radius is not None:
        region = region.with_radius(config.terminal_radius)
    plant = model if config.model == "hand_written" else two_link_arm_symbolic_model(model)
    q = config.q if config.speed_reference is None else (*config.q[:-1], config.speed_weight)
    if config.offset_free:
        plant = InputDisturbanceModel(plant)
    return MPFCProblem(
        plant=plant, path=path, timing=IntegratorChainTimingLaw(2), Q=np.diag(q),
        R=np.diag(config.r), horizon=config.horizon, intervals=config.intervals,
        u_offset=model.gravity(path(0.0)), error_derivative=True,
        v_bounds=(-config.v_bound, config.v_bound),
        terminal=region if config.terminal_region else None,
        periodic_states=(0, 1), state_scale=SCALE[0], input_scale=SCALE[1],
        speed_reference=speed_reference(config, path),
        terminal_law=region.terminal_control,  # (F.3)/(F.6), the fallback of last resort
        state_bounds=Box(model.state_bounds.lower + config.speed_margin * _speeds,
                         model.state_bounds.upper - config.speed_margin * _speeds),
        # |q'| <= 1.5π - margin hard at the nodes: within one δ the torques undo more than
        # the plant's overshoot between samples (tests/scenarios/test_robot_mpfc.py).
        hard_state_bounds=True,
        hard_path_state_bounds=True)  # θ' >= 0 exactly; feasible on the grid fixed in time


def controller(config: Config) -> MPFC:
    return mpfc_controller(problem(config), config.period, config.mode, config.max_iterations,
                           condensing=config.condensing, time_limit=config.time_limit,
                           active_set=config.active_set)


ESTIMATOR_STD = ((1e-4, 1e-4, 1e-3, 1e-3), (1e-6, 1e-6, 1e-4, 1e-4))
"""σ_v (measurement) and σ_x (process, per 5 ms step) of the arm's estimator on (q, q')
[rad, rad/s]; σ_v is the Config's measurement noise where that is larger."""


def estimator(config: Config, ctrl: MPFC):
    """The `DisturbanceEstimator` of offset-free MPFC (None without ``offset_free``)."""
    if not config.offset_free:
        return None
    noise = np.asarray(config.measurement_noise or ESTIMATOR_STD[0], dtype=float)
    return offset_free_estimator(ctrl, np.maximum(noise, ESTIMATOR_STD[0]), ESTIMATOR_STD[1],
                                 [config.disturbance_std] * 2)


@config_errors
def build(config: Config, meshcat=None) -> RobotLoopHandles:
    """MultibodyPlant + SceneGraph + timing law + MPFC + loggers (+ MeshCat)."""
    builder = DiagramBuilder()
    arm = AddTwoLinkArm(builder, time_step=0.0, meshcat=meshcat, payload=config.payload)
    ctrl = controller(config)
    loop = AddPathFollowingLoop(builder, arm.plant.get_state_output_port(),
                                arm.plant.get_actuation_input_port(), ctrl,
                                [config.theta0, 0.0], faults=Faults.of(config),
                                estimator=estimator(config, ctrl))
    diagram = builder.Build()
    diagram.set_name("robot_mpfc")
    return RobotLoopHandles(diagram, arm.plant, loop, arm.visualizer, meshcat)


def run(config: Config = Config(), out_dir=None, duration=None, progress=True,
        meshcat=None) -> Result:
    """One closed loop from ``config.x0``.

    With ``meshcat`` (or ``config.meshcat`` and an ``out_dir``: a new `Meshcat`) the
    run is replayed there as a recording when the simulation ends. With
    ``out_dir``: the block diagram, Fig. 5.7 and, if recorded, OUT/meshcat.html.
    """
    h, logs, error = simulate_robot_loop(build, config, config.x0, out_dir, duration, progress,
                                         meshcat, "robot_mpfc")
    metrics = path_following_metrics("robot_mpfc", h.loop.controller, logs, error)
    metrics["max_joint_speed"] = float(np.max(np.abs(logs["x"][:, 2:])))
    metrics["faults"] = fault_metrics(h.loop.faults, config, logs)
    result = Result(metrics, logs, h.diagram)
    if out_dir is not None:
        from drake_mpfc.viz.diagram import render_diagram
        from drake_mpfc.viz.figures import robot_mpfc as draw

        render_diagram(h.diagram, f"{out_dir}/diagram.svg")
        result.figures = draw.closed_loop(h.loop.controller.problem.path, logs, out_dir)
    if h.meshcat is not None:
        result.figures += publish_robot_run(h, logs, out_dir, "joint", **ARM_VIEW)
    return result


INITIAL_CONDITIONS = (
    (-5.86, 2.43, 0.0, 0.0),
    (-4.5, -2.0, 0.0, 0.0),
    (-6.5, -5.0, 0.0, 0.0),
    (-4.4, -5.5, 0.0, 0.0),
    (-6.0, -3.0, 1.0, -1.0),
)
"""Fig. 5.8's spread: joints off the path start p(θ0) = (-6.35, -3.93) by up to 2 rad."""


def figures(out_dir, config: Config | None = None, duration=None) -> list:
    """Fig. 5.7 and Fig. 5.8 (several initial conditions in the joint plane and in
    Cartesian space).

    Runs the closed loop of ``config`` (default: the thesis's) for Fig. 5.7, writing its
    figures and block diagram into ``out_dir``, and one from each of `INITIAL_CONDITIONS`
    with real-time iterations for Fig. 5.8; each over ``duration`` (default:
    ``config.duration``), without MeshCat.
    """
    from drake_mpfc.viz.figures import robot_mpfc as draw

    config = Config() if config is None else config
    progress_note("robot_mpfc figures: the closed loop of Fig. 5.7")
    first = run(replace(config, meshcat=False), out_dir=out_dir, duration=duration)
    written = [p for p in first.figures if p.suffix == ".png"]
    runs = [run(replace(config, x0=x0, meshcat=False, mode=Mode.RTI), duration=duration).logs
            for x0 in with_progress(INITIAL_CONDITIONS, "robot_mpfc figures: Fig. 5.8, x0",
                                    lambda x0: str(tuple(x0)))]
    progress_note("robot_mpfc figures: drawing")
    return written + draw.initial_conditions(robot_path(), TwoLinkArmModel(PLANT_PARAMS), runs,
                                             out_dir)
