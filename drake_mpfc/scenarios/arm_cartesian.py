"""Output MPFC of the 2-DoF arm along a tool path in Cartesian space (nonlinear output).

The robot of Section 5.2.2 draws a closed figure in its plane with the tool tip: the
output is the tool position y_ca = h(q) of (5.21g), not the joints, so the path error
e = h(q) - p(θ) and e' = J(q) q' - p'(θ) θ' are nonlinear in the state (5.19). The plant
is the URDF's `MultibodyPlant`; the controller predicts with the dynamics (5.21) and the
tool-tip output, written symbolically (`SymbolicPlantModel`, every derivative generated),
by hand (`TwoLinkArmToolModel`) or taken from the URDF's plant (`MultibodyPlantModel`).
Timing law θ'' = v, the cost of Remark 5.2, torque bounds (5.22a), joint-speed bounds
(5.22b) hard at the nodes; no terminal constraint, or the zero-path-error manifold
e = e' = 0 at the end of the horizon.

The figure (a circle or a lemniscate of Gerono) lies inside the annulus the tool can
reach, away from the stretched and folded arm (q2 = 0, π, where J(q) is singular).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.symbolic import cos, sin
from pydrake.systems.framework import DiagramBuilder

from drake_mpfc.bounds import Box
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.options import check_time_limit
from drake_mpfc.paths import FunctionPath
from drake_mpfc.plants.multibody import MultibodyPlantModel
from drake_mpfc.plants.two_link_arm import (
    TWO_LINK_ARM_URL,
    AddTwoLinkArm,
    ConfigureParser,
    TwoLinkArmModel,
    TwoLinkArmToolModel,
)
from drake_mpfc.problems import MPFCProblem, ZeroTerminalConstraint, tool_speed_reference
from drake_mpfc.thesis.robot import PLANT_PARAMS, two_link_arm_symbolic_model
from drake_mpfc.timing import IntegratorChainTimingLaw

from .base import Result, config_errors, progress_note, with_progress
from .path_following import (
    PATH_FOLLOWING_METRICS,
    AddPathFollowingLoop,
    Mode,
    RobotLoopHandles,
    check_speed_reference,
    mpfc_controller,
    path_following_metrics,
    publish_robot_run,
    simulate_robot_loop,
)
from .robot_mpfc import ARM_VIEW

THESIS_SECTION = "5.2.2"

METRICS: dict[str, str] = {
    **PATH_FOLLOWING_METRICS,
    "tool_error_final": "distance of the tool from p(θ) at the end [m]",
    "tool_convergence_time": "first time after which the tool error stays below 1 mm [s] "
                             "(null: never)",
    "max_joint_speed": "largest |q1'|, |q2'| of the plant [rad/s]",
    "max_node_joint_speed": "largest joint speed at the applied predictions' nodes [rad/s]",
    "speed_window": "length of the window where the tool speed is compared with its "
                    "reference [s]",
    "speed_error_max": "largest relative deviation of the tool speed from its reference "
                       "in that window",
    "speed_error_mean": "mean relative deviation in that window",
}
"""The keys of this scenario's metrics.json (nested records as ``outer.inner``)."""

OPTIONAL_METRICS = frozenset({"speed_window", "speed_error_max", "speed_error_mean"})
"""Written only with a ``speed_reference``."""

SINGULARITY_MARGIN = 0.1
"""The figure keeps this distance [m] from the annulus' rims |a1 - a2| and a1 + a2."""


class Figure(enum.Enum):
    """The closed figure the tool draws."""

    CIRCLE = "circle"
    LEMNISCATE = "lemniscate"


class PredictionModel(enum.Enum):
    SYMBOLIC = "symbolic"
    """`SymbolicPlantModel`: f of (5.21) and h of (5.21g) as expressions."""
    HAND_WRITTEN = "hand_written"
    """`TwoLinkArmToolModel`: the hand-written model with the tool-tip output."""
    MULTIBODY = "multibody"
    """`MultibodyPlantModel` of the URDF's plant: Drake's dynamics, frame ``tool``'s (x, z)."""


def tool_path(figure: Figure = Figure.CIRCLE, center=(1.0, -0.6), size: float = 0.4
              ) -> FunctionPath:
    """The figure in the arm's (x, z) plane, θ in [θ0, 0], one lap ending where it starts.

    Circle: p = c + ρ (cos(θ/ρ), sin(θ/ρ)), θ0 = -2πρ (θ is the arc length). Lemniscate of
    Gerono: p = c + a (sin φ, sin φ cos φ), φ = θ/a, θ0 = -2πa (regular: p' never vanishes).
    """
    figure = Figure(figure)
    c = np.asarray(center, dtype=float)
    a = float(size)
    if not (c.shape == (2,) and np.all(np.isfinite(c)) and np.isfinite(a) and a > 0):
        raise ValueError(f"need a finite center (x, z) and size > 0, got {center}, {size}")
    if figure is Figure.CIRCLE:
        def fn(th):
            return c[0] + a * np.cos(th / a), c[1] + a * np.sin(th / a)
    else:
        def fn(th):
            s = np.sin(th / a)
            return c[0] + a * s, c[1] + a * s * np.cos(th / a)
    return FunctionPath(fn, (-2 * np.pi * a, 0.0), dim=2, name=f"tool {figure.value}")


def check_workspace(path: FunctionPath, a1: float, a2: float,
                    margin: float = SINGULARITY_MARGIN) -> None:
    """The path lies in the reachable annulus, ``margin`` inside both rims, or ValueError."""
    th = np.linspace(*path.domain, 721)
    r = np.linalg.norm(path(th), axis=1)
    lo, hi = abs(a1 - a2) + margin, a1 + a2 - margin
    k = int(np.argmax(np.maximum(lo - r, r - hi)))
    if not (lo <= r.min() and r.max() <= hi):
        raise ValueError(f"the tool path leaves the workspace away from singular arms "
                         f"({lo:.3g} m <= |p| <= {hi:.3g} m) at θ = {th[k]:.3g}: |p| = "
                         f"{r[k]:.3g} m")


def inverse_kinematics(y, elbow: float = 1.0, params=PLANT_PARAMS) -> np.ndarray:
    """q with y_ca(q) = y (5.21g) on the branch sign(q2) = elbow."""
    y = np.asarray(y, dtype=float)
    a1, a2 = params.a1, params.a2
    c2 = (y @ y - a1 ** 2 - a2 ** 2) / (2 * a1 * a2)
    if not -1.0 <= c2 <= 1.0:
        raise ValueError(f"the tool cannot reach {y.tolist()}")
    q2 = np.sign(elbow) * np.arccos(c2)
    q1 = np.arctan2(y[1], y[0]) - np.arctan2(a2 * np.sin(q2), a1 + a2 * np.cos(q2))
    return np.array([q1, q2])


def tool_model(kind: PredictionModel = PredictionModel.SYMBOLIC, params=PLANT_PARAMS):
    """The prediction model: dynamics (5.21), output y_ca (5.21g), bounds (5.22)."""
    kind = PredictionModel(kind)
    if kind is PredictionModel.HAND_WRITTEN:
        return TwoLinkArmToolModel(params)
    if kind is PredictionModel.MULTIBODY:  # the URDF's parameters (g2 = 245.25)
        plant = MultibodyPlant(0.0)
        ConfigureParser(Parser(plant)).AddModelsFromUrl(TWO_LINK_ARM_URL)
        plant.Finalize()
        return MultibodyPlantModel(plant, "tool", output_axes=(0, 2),
                                   name="two-link arm URDF, tool tip")

    def tool_position(x):  # (5.21g)
        q1, q2 = x[0], x[1]
        return [params.a1 * cos(q1) + params.a2 * cos(q1 + q2),
                params.a1 * sin(q1) + params.a2 * sin(q1 + q2)]

    model = two_link_arm_symbolic_model(TwoLinkArmModel(params), h=tool_position)
    model.name = "two-link arm, tool tip (5.21g)"
    return model


@dataclass(frozen=True)
class Config:
    """The arm of 5.2.2 with a Cartesian tool path (not in the thesis: its output is q)."""

    x0: tuple[float, float, float, float] = (-0.8952, 1.2860, 0.0, 0.0)
    """Initial (q1, q2, q1', q2') [rad, rad/s]: the tool 0.25 m off the path's start (1.4, -0.6)."""
    figure: Figure = Figure.CIRCLE
    """The closed figure the tool draws: circle or lemniscate (`Figure`)."""
    center: tuple[float, float] = (1.0, -0.6)
    """The figure's centre in the (x, z) plane [m] (shoulder at the origin, z up)."""
    size: float = 0.4
    """Circle: radius; lemniscate: half-width a [m]."""
    elbow: float = 1.0
    """The arm's branch at the end of the path (sign of q2), for the input offset ũ."""
    model: PredictionModel = PredictionModel.SYMBOLIC
    """The OCP's prediction model (`PredictionModel`); the simulated plant is the URDF's."""
    theta_dot_max: float = 0.5
    """Bound on θ' [m/s along the circle]."""
    horizon: float = 0.5
    """T_p [s]."""
    period: float = 0.01
    """δ [s]."""
    intervals: int = 25
    """OCP intervals (RK4, inputs piecewise constant per interval)."""
    q: tuple[float, ...] = (1e5, 1e5, 10.0, 10.0, 5.0)
    """Q on (e, e', θ)."""
    r: tuple[float, float, float] = (1e-6, 1e-6, 1e-4)
    """R on (u - ũ, v); ũ = g(q) at the path's end."""
    v_bound: float = 50.0
    """|v| <= v_bound on the virtual input v = θ'' [m/s²]."""
    speed_reference: float | None = None
    """Velocity assignment: the tool's speed along the figure [m/s] (θ'_ref = s / |p'(θ)|),
    penalised by ``speed_weight`` on θ' - θ'_ref (the θ entry of Q); None: the progress
    term θ, weighted by the last entry of ``q``."""
    speed_weight: float = 1e3
    """Q's θ entry with a speed reference: large enough that the torque cost (moving
    away from ũ costs) does not slow the tool down by more than a fraction of a percent."""
    speed_margin: float = 0.01
    """Back-off of the joint-speed bound at the nodes [rad/s]."""
    terminal: bool = False
    """The zero-path-error manifold e = e' = 0 at the end of the horizon; else none."""
    mode: Mode = Mode.SQP
    """Full SQP per sample or one real-time iteration (`Mode`)."""
    max_iterations: int = 50
    """SQP iterations per sample at most (a real-time iteration takes one)."""
    time_limit: float | None = None
    """Wall-time budget of each sample's SQP after the first [s] (`SQPOptions.time_limit`;
    None: none)."""
    duration: float = 7.0
    """Simulated time [s]."""
    meshcat: bool = True
    """Record the run in MeshCat and export OUT/meshcat.html."""

    def __post_init__(self):
        check_time_limit(self.time_limit)
        for name, kind in (("figure", Figure), ("model", PredictionModel), ("mode", Mode)):
            try:
                object.__setattr__(self, name, kind(getattr(self, name)))
            except ValueError:
                raise ValueError(f"{name} must be one of {[k.value for k in kind]}, "
                                 f"got {getattr(self, name)!r}") from None
        if len(self.x0) != 4 or not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0 must be 4 finite numbers, got {self.x0}")
        if np.max(np.abs(self.x0[2:])) > PLANT_PARAMS.joint_speed_limit:
            raise ValueError(f"the joint speeds of x0 {self.x0[2:]} exceed the bound "
                             f"{PLANT_PARAMS.joint_speed_limit:.4f} rad/s (1.5π)")
        if not (self.theta_dot_max > 0 and self.v_bound > 0 and self.elbow != 0):
            raise ValueError("need theta_dot_max > 0, v_bound > 0 and elbow = +1 or -1")
        check_speed_reference(self.speed_reference, "m/s")
        if not (self.duration > 0 and 0 < self.period <= self.horizon):
            raise ValueError("need duration > 0 and 0 < period <= horizon")
        check_workspace(tool_path(self.figure, self.center, self.size), PLANT_PARAMS.a1,
                        PLANT_PARAMS.a2)


def problem(config: Config) -> MPFCProblem:
    model, path = tool_model(config.model), tool_path(config.figure, config.center,
                                                      config.size)
    theta0 = path.domain[0]
    w = PLANT_PARAMS.joint_speed_limit
    speeds = np.array([0.0, 0.0, 1.0, 1.0])
    q_end = inverse_kinematics(path(0.0), config.elbow)
    return MPFCProblem(
        plant=model, path=path, timing=IntegratorChainTimingLaw(2), Q=np.diag(
            config.q if config.speed_reference is None
            else config.q[:-1] + (config.speed_weight,)),
        R=np.diag(config.r), horizon=config.horizon, intervals=config.intervals,
        u_offset=TwoLinkArmModel(PLANT_PARAMS).gravity(q_end), error_derivative=True,
        v_bounds=(-config.v_bound, config.v_bound),
        z_bounds=Box([theta0, 0.0], [0.0, config.theta_dot_max]),
        terminal=ZeroTerminalConstraint() if config.terminal else None,
        speed_reference=(None if config.speed_reference is None
                         else tool_speed_reference(path, config.speed_reference)),
        periodic_states=(0, 1),
        # the magnitudes of the bounds and of the path's domain
        state_scale=[1.0, 1.0, w, w, -theta0, config.theta_dot_max],
        input_scale=[PLANT_PARAMS.torque_limit, PLANT_PARAMS.torque_limit, config.v_bound],
        state_bounds=Box(model.state_bounds.lower + config.speed_margin * speeds,
                         model.state_bounds.upper - config.speed_margin * speeds),
        hard_state_bounds=True, hard_path_state_bounds=True)


def controller(config: Config) -> MPFC:
    return mpfc_controller(problem(config), config.period, config.mode, config.max_iterations,
                           time_limit=config.time_limit)


@config_errors
def build(config: Config, meshcat=None) -> RobotLoopHandles:
    """MultibodyPlant + SceneGraph + timing law + MPFC + loggers (+ MeshCat)."""
    builder = DiagramBuilder()
    arm = AddTwoLinkArm(builder, time_step=0.0, meshcat=meshcat)
    ctrl = controller(config)
    loop = AddPathFollowingLoop(builder, arm.plant.get_state_output_port(),
                                arm.plant.get_actuation_input_port(), ctrl,
                                [ctrl.problem.path.domain[0], 0.0], reducers={
                                    "max_node_joint_speed":
                                        lambda d: np.abs(d.x_pred[1:, 2:4]).max()})
    diagram = builder.Build()
    diagram.set_name("arm_cartesian")
    return RobotLoopHandles(diagram, arm.plant, loop, arm.visualizer, meshcat)


def tool_speed(problem: MPFCProblem, logs: dict) -> np.ndarray:
    """|y'| = |J(q) q'| along the logged run [m/s]."""
    return np.linalg.norm(problem.plant.output_rate(logs["x"], logs["u"])[0], axis=1)


def speed_metrics(problem: MPFCProblem, logs: dict, converged: float,
                  settle: float = 0.0) -> dict:
    """The tool speed against the reference from ``converged`` + ``settle`` on and before
    the last horizon of the path (where the bound θ <= θ1 brakes): the window's length,
    the largest relative deviation and the mean one."""
    theta = logs["z"][:, 0]
    reference = problem.speed_reference(theta) * np.linalg.norm(
        problem.path.derivatives(np.clip(theta, *problem.path.domain), 1)[1], axis=1)
    end = problem.path.domain[1] - problem.horizon * reference
    window = (logs["t"] >= converged + settle) & (theta <= end)
    deviation = np.abs(logs["tool_speed"] - reference) / np.maximum(reference, 1e-12)
    return {"speed_window": float(np.sum(window) * np.mean(np.diff(logs["t"]))),
            "speed_error_max": float(np.max(deviation[window])) if window.any() else np.inf,
            "speed_error_mean": float(np.mean(deviation[window])) if window.any() else np.inf}


def convergence_time(t, error, level: float = 1e-3) -> float:
    """The first time after which the error stays below ``level`` (inf if never)."""
    above = np.flatnonzero(error >= level)
    if above.size == 0:
        return float(t[0])
    return float(t[above[-1] + 1]) if above[-1] + 1 < len(t) else np.inf


def run(config: Config = Config(), out_dir=None, duration=None, progress=True,
        meshcat=None) -> Result:
    """One closed loop from ``config.x0``; with ``out_dir`` the figures, the block diagram
    and, if recorded, OUT/meshcat.html."""
    h, logs, error = simulate_robot_loop(build, config, config.x0, out_dir, duration, progress,
                                         meshcat, "arm_cartesian")
    pb = h.loop.controller.problem
    metrics = path_following_metrics("arm_cartesian", h.loop.controller, logs, error)
    logs["tool_error"] = logs["path_error"]  # |h(x) - p(θ)| [m]
    metrics["tool_error_final"] = float(logs["tool_error"][-1])
    metrics["tool_convergence_time"] = convergence_time(logs["t"], logs["tool_error"])
    metrics["max_joint_speed"] = float(np.max(np.abs(logs["x"][:, 2:])))
    logs["tool_speed"] = tool_speed(pb, logs)
    if pb.speed_reference is not None:
        metrics.update(speed_metrics(pb, logs, metrics["tool_convergence_time"]))
    metrics["max_node_joint_speed"] = float(np.max(
        h.loop.decisions.column("max_node_joint_speed"), initial=0.0))
    result = Result(metrics, logs, h.diagram)
    if out_dir is not None:
        from drake_mpfc.viz.diagram import render_diagram
        from drake_mpfc.viz.figures import arm_cartesian as draw

        render_diagram(h.diagram, f"{out_dir}/diagram.svg")
        result.figures = draw.closed_loop(pb.path, pb.plant.h, logs,
                                          PLANT_PARAMS.torque_limit, out_dir)
    if h.meshcat is not None:
        result.figures += publish_robot_run(h, logs, out_dir, "task", output_axes=(0, 2),
                                            **ARM_VIEW)
    return result


INITIAL_CONDITIONS = (
    (-0.8952, 1.2860, 0.0, 0.0),
    (-1.4, 1.9, 0.0, 0.0),
    (-0.2, 1.0, 0.0, 0.0),
    (-0.9, 1.6, 1.5, -1.5),
)
"""Starts off the path: the tool 0.1-0.7 m from p(θ0), one moving."""


def figures(out_dir, config: Config | None = None, duration=None) -> list:
    """The closed loop of ``config`` (tool-space error, θ and θ', torques against their
    bounds, the tool in its plane) and the tool paths from `INITIAL_CONDITIONS`."""
    from dataclasses import replace

    from drake_mpfc.viz.figures import arm_cartesian as draw

    config = Config() if config is None else config
    progress_note("arm_cartesian figures: the closed loop of the Config")
    result = run(config, out_dir, duration)
    runs = [run(replace(config, x0=x0, meshcat=False), None, duration).logs
            for x0 in with_progress(INITIAL_CONDITIONS, "arm_cartesian figures: start",
                                    lambda x0: str(tuple(np.round(x0, 3))))]
    progress_note("arm_cartesian figures: drawing")
    pb = problem(config)
    return result.figures + draw.initial_conditions(pb.path, pb.plant.h, runs, out_dir)
