"""Output MPFC of the UR5: the tool draws a tilted circle at a prescribed speed.

Beyond the thesis (whose robot has two joints): the Universal Robots UR5 of
example-robot-data (the extra ``robots``), 6 joints, its flange ``tool0`` as the output
y = h(q) in R^3, so three joints are redundant. The plant in the Diagram is the URDF's
continuous-time `MultibodyPlant`; the controller predicts with a `MultibodyPlantModel` of
the same URDF (exact derivatives). Output MPFC (5.19) with e' in the cost, timing law
θ'' = v, velocity assignment (Faulwasser & Findeisen, IEEE TAC 2016): the residual's θ
entry is θ' - θ'_ref(θ), θ'_ref = s / |p'(θ)| for a tool speed s (θ is the arc length
here, so θ'_ref = s). A posture term (q - q_rest)^T W (q - q_rest) fixes the self-motion.
The joint position, speed and effort limits of the URDF are hard at the nodes.

Defaults: δ = 25 ms (the sampling period equals the OCP step: one RTI iteration, one
linearisation of the 6-DoF dynamics at 4 x 16 RK4 stages, about 20 ms of computing on 2
shared cores, per sample; `benchmarks/ur5_path.py`), T_p = 0.4 s, 16 intervals, RK4 with
one substep, each QP condensed in blocks of 3 intervals; a circle of radius 0.15 m
in a plane tilted by 30° towards the robot, about 0.6 m in front of the base; the home
posture puts the flange 0.21 m off the path's start, at rest.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from drake_mpfc.bounds import Box
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.options import check_condensing, check_time_limit
from drake_mpfc.paths import FunctionPath
from drake_mpfc.plants.multibody import MultibodyPlantModel
from drake_mpfc.plants.robots import AddUR5, ur5_plant
from drake_mpfc.problems import MPFCProblem, braking_speed_reference, tool_speed_reference
from drake_mpfc.timing import IntegratorChainTimingLaw

from .arm_cartesian import convergence_time, speed_metrics, tool_speed
from .base import Result, config_errors
from .path_following import (
    PATH_FOLLOWING_METRICS,
    AddPathFollowingLoop,
    Mode,
    RobotLoopHandles,
    mpfc_controller,
    path_following_metrics,
    publish_robot_run,
    simulate_robot_loop,
)

THESIS_SECTION = None

METRICS: dict[str, str] = {
    **PATH_FOLLOWING_METRICS,
    "tool_error_final": "distance of the tool from p(θ) at the end [m]",
    "tool_convergence_time": "first time after which the tool error stays below 1 mm [s] "
                             "(null: never)",
    "tool_error_max_converged": "largest tool error after the convergence time [m]",
    "speed_window": "length of the window where the tool speed is compared with its "
                    "reference [s]",
    "speed_error_max": "largest relative deviation of the tool speed from its reference "
                       "in that window",
    "speed_error_mean": "mean relative deviation in that window",
    "max_node_joint_speed": "per joint, largest |q'| at the predictions' nodes [rad/s]",
    "max_node_joint_position": "per joint, largest |q| at the predictions' nodes [rad]",
    "max_joint_speed": "per joint, largest |q'| of the plant [rad/s]",
    "max_torque": "per joint, largest applied |u| [N m]",
}
"""The keys of this scenario's metrics.json (nested records as ``outer.inner``)."""

HOME = (0.0, -1.3, 1.7, -1.97, -1.57, 0.0)
"""Home posture [rad]: elbow up, the flange in front of the base, pointing down."""

NQ = 6


def circle(center, radius: float, tilt: float) -> FunctionPath:
    """p(θ) = c + ρ (cos(θ/ρ) a + sin(θ/ρ) b), θ in [-2πρ, 0] (arc length, one lap ending
    where it starts): a = y (sideways), b = z tilted by ``tilt`` [rad] about y towards the
    robot (b = (-sin tilt, 0, cos tilt))."""
    c = np.asarray(center, dtype=float)
    rho = float(radius)
    if not (c.shape == (3,) and np.all(np.isfinite(c)) and np.isfinite(rho) and rho > 0):
        raise ValueError(f"need a finite centre (x, y, z) and radius > 0, got {center}, "
                         f"{radius}")
    b = np.array([-np.sin(tilt), 0.0, np.cos(tilt)])

    def fn(th):
        ca, sa = rho * np.cos(th / rho), rho * np.sin(th / rho)
        return c[0] + b[0] * sa, c[1] + ca, c[2] + b[2] * sa

    return FunctionPath(fn, (-2 * np.pi * rho, 0.0), dim=3, name="UR5 tilted circle")


@functools.cache
def tool_model() -> MultibodyPlantModel:
    """The prediction model: the URDF's dynamics, y = the flange's origin in the world
    (built once per process: generating its derivatives takes seconds)."""
    return MultibodyPlantModel(ur5_plant(), "tool0", name="UR5 flange")


def gravity(model: MultibodyPlantModel, q) -> np.ndarray:
    """The joint torques holding the arm at rest in q."""
    x = np.r_[q, np.zeros(NQ)]
    return -model.mass_matrix(q) @ model.f(x[None, :], np.zeros((1, NQ)))[0, NQ:]


@dataclass(frozen=True)
class Config:
    """The UR5 drawing a tilted circle (not in the thesis)."""

    q0: tuple[float, ...] = HOME
    """Initial joint positions [rad] (at rest)."""
    center: tuple[float, float, float] = (0.5, 0.11, 0.4)
    """The circle's centre in the world [m] (the base at the origin, z up)."""
    radius: float = 0.15
    """The circle's radius [m]."""
    tilt: float = np.radians(30.0)
    """Tilt of the circle's plane about the world y axis [rad]."""
    tool_speed: float = 0.2
    """Velocity assignment: the flange's speed along the circle [m/s]."""
    theta_dot_max: float = 0.4
    """Bound on θ' [m/s]."""
    horizon: float = 0.4
    """T_p [s]."""
    period: float = 0.025
    """δ [s]."""
    intervals: int = 16
    """OCP intervals (RK4, inputs piecewise constant per interval)."""
    q: tuple[float, ...] = (1e4, 1e4, 1e4, 10.0, 10.0, 10.0, 1e3)
    """Q on (e, e', θ' - θ'_ref)."""
    r: float = 1e-3
    """R = r I on (u - ũ, v); ũ the gravity torques at the path's start."""
    posture_weight: float = 1e-2
    """W = w I of the posture term on the joints (q_rest: q at the circle's centre)."""
    v_bound: float = 10.0
    """|v| <= v_bound on the virtual input v = θ'' [m/s²]."""
    speed_margin: float = 0.01
    """Back-off of the joint-speed limits at the nodes [rad/s]."""
    mode: Mode = Mode.RTI
    """Full SQP per sample or one real-time iteration (`Mode`)."""
    max_iterations: int = 30
    """SQP iterations per sample at most (a real-time iteration takes one)."""
    time_limit: float | None = None
    """Wall-time budget of each sample's SQP after the first [s] (`SQPOptions.time_limit`;
    None: none)."""
    condensing: int = 3
    """Partial condensing of the real-time iteration's QPs (`SQPOptions.condensing`; a
    full SQP keeps the sparse QP): the states inside blocks of this many intervals are
    eliminated before Clarabel (1: none). 3 by
    `benchmarks/ur5_path.py` (δ = 10 ms, bound screening on, the variants in lockstep):
    the feedback's median 4.67 ms against 5.38 sparse and 5.00 with 2, the same failures
    (none) and tool error, the preparation ~1 ms longer; 4 ties with 3 (4.65 ms; in a
    2 s run 4.72 against 4.75 ms with a worse p99, 7.7 against 6.9 ms)."""
    duration: float = 5.0
    """Simulated time [s]."""
    meshcat: bool = True
    """Record the run in MeshCat and export OUT/meshcat.html."""

    def __post_init__(self):
        check_time_limit(self.time_limit)
        check_condensing(self.condensing)
        try:
            object.__setattr__(self, "mode", Mode(self.mode))
        except ValueError:
            raise ValueError(f"mode must be one of {[k.value for k in Mode]}, got "
                             f"{self.mode!r}") from None
        if len(self.q0) != NQ or not np.all(np.isfinite(self.q0)):
            raise ValueError(f"q0 must be {NQ} finite joint positions, got {self.q0}")
        if len(self.q) != 7 or min(self.q) <= 0:
            raise ValueError("q must be 7 positive weights on (e, e', θ' - θ'_ref)")
        if not (self.tool_speed > 0 and self.theta_dot_max > 0 and self.v_bound > 0):
            raise ValueError("need tool_speed > 0, theta_dot_max > 0 and v_bound > 0")
        if not (self.duration > 0 and 0 < self.period <= self.horizon and self.r > 0
                and self.posture_weight >= 0):
            raise ValueError("need duration > 0, 0 < period <= horizon, r > 0, "
                             "posture_weight >= 0")
        circle(self.center, self.radius, self.tilt)


def problem(config: Config) -> MPFCProblem:
    model = tool_model()
    path = circle(config.center, config.radius, config.tilt)
    theta0 = path.domain[0]
    # the path's samples reached one after another from q0, the first one the start
    q_start = model.check_reach(path(np.linspace(theta0, path.domain[1], 25)), config.q0)[0]
    q_rest = model.inverse_kinematics(np.asarray(config.center, dtype=float), q_start)
    margin = np.r_[np.zeros(NQ), np.full(NQ, config.speed_margin)]
    xb = model.state_bounds
    w = xb.upper[NQ:]
    return MPFCProblem(
        plant=model, path=path, timing=IntegratorChainTimingLaw(2), Q=np.diag(config.q),
        R=config.r * np.eye(NQ + 1), horizon=config.horizon, intervals=config.intervals,
        u_offset=gravity(model, q_start), error_derivative=True,
        v_bounds=(-config.v_bound, config.v_bound),
        z_bounds=Box([theta0, 0.0], [0.0, config.theta_dot_max]),
        # at the tool speed, brought to rest at the circle's end θ = 0 (the path is open)
        speed_reference=braking_speed_reference(tool_speed_reference(path, config.tool_speed),
                                                path, config.v_bound),
        posture=q_rest, posture_weight=config.posture_weight,
        state_scale=np.r_[np.full(NQ, np.pi), w, -theta0, config.theta_dot_max],
        input_scale=np.r_[model.input_bounds.upper, config.v_bound],
        state_bounds=Box(xb.lower + margin, xb.upper - margin),
        hard_state_bounds=True, hard_path_state_bounds=True)


def controller(config: Config) -> MPFC:
    return mpfc_controller(problem(config), config.period, config.mode, config.max_iterations,
                           condensing=config.condensing, time_limit=config.time_limit)


@config_errors
def build(config: Config, meshcat=None) -> RobotLoopHandles:
    """The UR5's MultibodyPlant + SceneGraph + timing law + MPFC + loggers (+ MeshCat)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    AddUR5(plant)
    plant.Finalize()
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    ctrl = controller(config)
    loop = AddPathFollowingLoop(builder, plant.get_state_output_port(),
                                plant.get_actuation_input_port(), ctrl,
                                [ctrl.problem.path.domain[0], 0.0], reducers={
                                    "node_joint_speed":
                                        lambda d: np.abs(d.x_pred[1:, NQ:2 * NQ]).max(0),
                                    "node_joint_position":
                                        lambda d: np.abs(d.x_pred[1:, :NQ]).max(0)})
    diagram = builder.Build()
    diagram.set_name("ur5_path")
    return RobotLoopHandles(diagram, plant, loop, visualizer, meshcat)


def loop_metrics(h: RobotLoopHandles, logs: dict, error=None) -> dict:
    """The closed loop's metrics (`METRICS`) from its handles and `collect_logs` (which
    gets the tool's error and speed as ``tool_error`` and ``tool_speed``); ``error``: the
    one-line error that stopped the run, or None."""
    pb = h.loop.controller.problem
    metrics = path_following_metrics("ur5_path", h.loop.controller, logs, error)
    logs["tool_error"] = logs["path_error"]  # |h(x) - p(θ)| [m]
    logs["tool_speed"] = tool_speed(pb, logs)
    metrics["tool_error_final"] = float(logs["tool_error"][-1])
    metrics["tool_convergence_time"] = convergence_time(logs["t"], logs["tool_error"])
    after = logs["t"] >= metrics["tool_convergence_time"]
    metrics["tool_error_max_converged"] = float(np.max(logs["tool_error"][after],
                                                       initial=0.0))
    # the speed from one horizon after the tool reached the path (it accelerates there)
    metrics.update(speed_metrics(pb, logs, metrics["tool_convergence_time"], pb.horizon))
    decisions = h.loop.decisions
    metrics["max_node_joint_speed"] = np.max(decisions.column("node_joint_speed"),
                                             axis=0).tolist()
    metrics["max_node_joint_position"] = np.max(decisions.column("node_joint_position"),
                                                axis=0).tolist()
    metrics["max_joint_speed"] = np.abs(logs["x"][:, NQ:]).max(axis=0).tolist()
    metrics["max_torque"] = np.abs(logs["sample_u"]).max(axis=0).tolist()
    return metrics


def run(config: Config = Config(), out_dir=None, duration=None, progress=True,
        meshcat=None) -> Result:
    """One closed loop from ``config.q0`` at rest; with ``out_dir`` the figures, the block
    diagram and, if recorded, OUT/meshcat.html."""
    h, logs, error = simulate_robot_loop(build, config, np.r_[config.q0, np.zeros(NQ)],
                                         out_dir, duration, progress, meshcat, "ur5_path")
    metrics = loop_metrics(h, logs, error)
    pb = h.loop.controller.problem
    result = Result(metrics, logs, h.diagram)
    if out_dir is not None:
        from drake_mpfc.viz.diagram import render_diagram
        from drake_mpfc.viz.figures import ur5_path as draw

        render_diagram(h.diagram, f"{out_dir}/diagram.svg")
        bounds = pb.plant
        result.figures = draw.closed_loop(logs, config.tool_speed,
                                          bounds.input_bounds.upper,
                                          bounds.state_bounds.upper[NQ:], out_dir)
    if h.meshcat is not None:
        result.figures += publish_robot_run(
            h, logs, out_dir, "task", tool_frame="tool0", reach=0.9, marker_radius=0.02,
            camera_target=np.asarray(config.center) / 2, camera_direction=(1.0, 0.8, 0.5))
    return result


def figures(out_dir, config: Config | None = None, duration=None) -> list:
    """The closed loop of ``config``: tool error, tool speed against the reference, the
    joint torques and speeds against their limits, and the MeshCat playback."""
    config = Config() if config is None else config
    return run(config, out_dir, duration).figures
