"""Wiring and metrics shared by the path-following scenarios (car, robot, ship).

`AddPathFollowingLoop` closes the loop of (5.17) around a plant's ports: the timing
law beside the plant, the MPFC measuring both; loggers for the plant state, the path
state, u and v, and the decisions. `collect_logs` reads them after a simulation,
`path_following_metrics` computes what every path-following run reports;
`check_prediction_model` validates a Config's choice of prediction model.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_mpfc.controllers.decision_log import DecisionLogger
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.problems import MPFCProblem
from drake_mpfc.timing import TimingLawSystem

from .base import solver_summary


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
                    hessian: str = "gauss_newton") -> MPFC:
    """The MPFC of a scenario: full SQP or real-time iteration."""
    iterations = 1 if mode is Mode.RTI else max_iterations
    return MPFC(problem, period, SQPOptions(max_iterations=iterations, hessian=hessian))


@dataclass
class PathFollowingLoopHandles:
    """What `AddPathFollowingLoop` added; loggers are read after a simulation."""

    controller: MPFC
    timing: TimingLawSystem
    state_log: object
    path_state_log: object
    control_log: object
    virtual_input_log: object
    decisions: DecisionLogger


def AddPathFollowingLoop(builder: DiagramBuilder, state_port, control_port, controller: MPFC,
                         z0, log_period: float | None = None) -> PathFollowingLoopHandles:
    """Add the timing law, the controller and loggers to ``builder`` and close the loop.

    ``state_port`` is the plant's state output (the controller's measurement),
    ``control_port`` its control input; ``z0`` the timing law's initial path state. Adds
    the systems "mpfc", "timing_law" and "decision_log" (the controller's decision at
    every sample) and loggers "state_log", "path_state_log", "control_log" and "v_log"
    of x, z, u and v every ``log_period`` seconds (default: the controller's period).
    """
    controller = builder.AddNamedSystem("mpfc", controller)
    timing = builder.AddNamedSystem("timing_law",
                                    TimingLawSystem(controller.problem.timing, z0))
    builder.Connect(state_port, controller.get_estimated_state_input_port())
    builder.Connect(timing.get_z_output_port(), controller.get_path_state_input_port())
    builder.Connect(controller.get_control_output_port(), control_port)
    builder.Connect(controller.get_virtual_input_output_port(), timing.get_v_input_port())
    decisions = builder.AddNamedSystem("decision_log", DecisionLogger(controller.period))
    builder.Connect(controller.get_predicted_trajectory_output_port(),
                    decisions.get_decision_input_port())
    log_period = controller.period if log_period is None else log_period
    logs = [LogVectorOutput(port, builder, log_period) for port in (
        state_port, timing.get_z_output_port(), controller.get_control_output_port(),
        controller.get_virtual_input_output_port())]
    for log, name in zip(logs, ("state_log", "path_state_log", "control_log", "v_log")):
        log.set_name(name)
    return PathFollowingLoopHandles(controller, timing, *logs, decisions)


def collect_logs(handles: PathFollowingLoopHandles, context) -> dict[str, np.ndarray]:
    """Time series of the loop (time along axis 0) and the per-sample decisions."""
    def read(log):
        data = log.FindLog(context)
        return data.sample_times(), data.data().T

    t, x = read(handles.state_log)
    _, z = read(handles.path_state_log)
    _, u = read(handles.control_log)
    _, v = read(handles.virtual_input_log)
    ds = handles.decisions.decisions
    return {
        "t": t, "x": x, "z": z, "u": u, "v": v,
        "sample_t": np.array([d.t for d in ds]),
        "sample_u": np.array([d.u for d in ds]),
        "sample_v": np.array([d.v for d in ds]),
        "sample_z": np.array([d.x_pred[0, handles.controller.nx:] for d in ds]),
        "sample_x": np.array([d.x_pred[0, :handles.controller.nx] for d in ds]),
        "solve_ms": np.array([1e3 * d.status.solve_time for d in ds]),
        "preparation_ms": np.array([1e3 * d.status.preparation_time for d in ds]),
        "iterations": np.array([d.status.iterations for d in ds]),
        "kkt": np.array([d.status.kkt_residual for d in ds]),
        "objective": np.array([d.solution.objective if d.solution else np.nan for d in ds]),
        "success": np.array([d.status.success for d in ds]),
        "converged": np.array([d.status.converged for d in ds]),
        "fallback": np.array([d.status.fallback for d in ds]),
        "branch_offset": (ds[0].memory.get("offset", np.zeros(handles.controller.nx))
                          if ds else np.zeros(handles.controller.nx)),
    }


def path_following_metrics(name: str, controller: MPFC, logs: dict,
                           end_tolerance: float = 0.01) -> dict:
    """The metrics every path-following run reports (see the CLI's metrics.json).

    The path error is measured on the branch of the angles the controller chose.
    """
    pb = controller.problem
    th = logs["z"][:, 0]
    y = pb.plant.h(logs["x"] + logs["branch_offset"])
    e = np.linalg.norm(y - pb.path(np.clip(th, *pb.path.domain)), axis=1)
    theta_dot = pb.timing.f(logs["z"], logs["v"])[:, 0]
    reached = np.flatnonzero(th >= pb.path.domain[1] - end_tolerance)
    u, v = logs["sample_u"], logs["sample_v"][:, 0]
    input_violation = max(
        float(np.max(pb.plant.input_bounds.violation(u), initial=0.0)),
        float(np.max(np.maximum(pb.v_bounds[0] - v, v - pb.v_bounds[1]), initial=0.0)))
    preparation = logs.get("preparation_ms", np.zeros(len(logs["solve_ms"])))
    statuses = [{"success": bool(s), "converged": bool(c), "fallback": bool(f),
                 "solve_time": 1e-3 * ms, "iterations": int(i), "preparation_time": 1e-3 * pm}
                for s, c, f, ms, i, pm in zip(logs["success"], logs["converged"],
                                              logs["fallback"], logs["solve_ms"],
                                              logs["iterations"], preparation)]
    return {
        "scenario": name,
        "sim_time": float(logs["t"][-1]),
        "final_path_error": float(e[-1]),
        "theta_final": float(th[-1]),
        "path_end_time": float(logs["t"][reached[0]]) if reached.size else None,
        "min_theta_dot": float(np.min(theta_dot)),
        "max_input_violation": input_violation,
        "max_state_violation": float(np.max(pb.plant.state_bounds.violation(logs["x"]),
                                            initial=0.0)),
        "solver": solver_summary(statuses),
    }
