"""Loggers of any closed path-following loop: one call adds them, one call reads them.

`LogLoop(builder, mpfc)` adds to a `DiagramBuilder` in which an `MPFC` is (or will be)
wired the `VectorLogSink`s of the plant state x, the path state z = (θ, θ', ...), the
control u and the virtual input v, and a `DecisionLogger` of the controller's decisions.
After a simulation `LoopLog.logs(simulator)` returns them as plain arrays (time along
axis 0), with the output y = h(x), the reference p(θ(t)) and the path error
|e| = |h(x) - p(θ)| of (5.19) on the same time grid: the arrays `drake_mpfc.viz`
draws and a scenario's logs.npz stores.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.primitives import LogVectorOutput

from .decision_log import DecisionLogger
from .mpfc import MPFC


@dataclass
class LoopLog:
    """What `LogLoop` added; ``logs(simulator or root context)`` reads it."""

    controller: MPFC
    state_log: object
    path_state_log: object
    control_log: object
    virtual_input_log: object
    decisions: DecisionLogger

    def logs(self, context) -> dict[str, np.ndarray]:
        """The run's signals (keys as in a scenario's logs.npz).

        ``t``, ``x``, ``z``, ``u``, ``v`` every log period; ``y`` = h(x) with the
        periodic states on the path's 2π-branch (``branch_offset``), ``reference``
        p(θ(t)) (θ clipped to the path's domain) and ``path_error`` |y - p(θ)| at the
        same times; per sample (``sample_t``) the decision: ``sample_u``, ``sample_v``,
        the measured ``sample_x``, ``sample_z``, ``solve_ms`` (a real-time iteration's
        feedback phase), ``preparation_ms``, ``iterations``, ``kkt``, ``objective``,
        ``soft_violation``, ``success``, ``converged``, ``fallback``. ``context`` is the
        root diagram's context or a `Simulator` of it.
        """
        if hasattr(context, "get_context"):
            context = context.get_context()

        def read(log):
            data = log.FindLog(context)
            return data.sample_times(), data.data().T

        t, x = read(self.state_log)
        _, z = read(self.path_state_log)
        _, u = read(self.control_log)
        _, v = read(self.virtual_input_log)
        log, nx = self.decisions, self.controller.nx
        pb = self.controller.problem
        offset = log.first_memory.get("offset", np.zeros(nx))
        x0 = log.column("x0").reshape(len(log), -1)
        y = pb.plant.h(x + offset)
        reference = pb.path(np.clip(z[:, 0], *pb.path.domain))
        return {
            "t": t, "x": x, "z": z, "u": u, "v": v,
            "y": y, "reference": reference,
            "path_error": np.linalg.norm(y - reference, axis=1),
            "sample_t": log.column("t"),
            "sample_u": log.column("u"),
            "sample_v": log.column("v"),
            "sample_z": x0[:, nx:],
            "sample_x": x0[:, :nx],
            "solve_ms": 1e3 * log.column("solve_time"),
            "preparation_ms": 1e3 * log.column("preparation_time"),
            "iterations": log.column("iterations"),
            "kkt": log.column("kkt"),
            "objective": log.column("objective"),
            "soft_violation": log.column("soft_violation"),
            "success": log.column("success"),
            "converged": log.column("converged"),
            "fallback": log.column("fallback"),
            "time_limited": log.column("time_limited"),
            "branch_offset": offset,
        }


def _source(builder, port):
    """The output port wired to the input ``port`` in ``builder`` (ValueError if none)."""
    for (system, index), (source, out) in builder.connection_map().items():
        if system is port.get_system() and index == port.get_index():
            return source.get_output_port(out)
    raise ValueError(f"the controller's input {port.get_name()!r} is not connected yet: "
                     f"wire the loop first or pass the port to log")


def _output_port(thing, getter: str):
    """An output port as given, or ``thing.<getter>()`` of a system."""
    if thing is None or hasattr(thing, "get_data_type"):
        return thing
    if not hasattr(thing, getter):
        raise TypeError(f"expected an output port or a system with {getter}(), got "
                        f"{type(thing).__name__}")
    return getattr(thing, getter)()


def LogLoop(builder, controller: MPFC, state=None, path_state=None,
            log_period: float | None = None, predictions: bool = False,
            reducers=None) -> LoopLog:
    """Add the loggers of a closed loop around ``controller`` (an `MPFC` in ``builder``).

    ``state``: the plant's state output port, or the plant (its ``get_state_output_port()``;
    a `MultibodyPlant` gives (q, v)); default: what feeds the controller's
    ``estimated_state``. ``path_state``: the timing law's z output port, or the
    `TimingLawSystem`; default: what feeds ``path_state``. The defaults need the loop
    wired before this call; the state logged is then the measurement (pass the plant
    where a noise sits between the two). Adds the loggers "state_log", "path_state_log",
    "control_log" and "v_log" (every ``log_period`` seconds, default the controller's
    period δ) and "decision_log" (every sample; ``predictions`` and ``reducers`` as for
    `DecisionLogger`).
    """
    if not isinstance(controller, MPFC):
        raise TypeError(f"LogLoop logs an MPFC, got {type(controller).__name__}")
    state = _output_port(state, "get_state_output_port")
    path_state = _output_port(path_state, "get_z_output_port")
    if state is None:
        state = _source(builder, controller.get_estimated_state_input_port())
    if path_state is None:
        path_state = _source(builder, controller.get_path_state_input_port())
    if state.size() != controller.nx:
        raise ValueError(f"the state port {state.get_name()!r} has {state.size()} entries; "
                         f"the controller measures {controller.nx}")
    if path_state.size() != controller.nz:
        raise ValueError(f"the path-state port {path_state.get_name()!r} has "
                         f"{path_state.size()} entries; the timing law has {controller.nz}")
    decisions = builder.AddNamedSystem("decision_log", DecisionLogger(
        controller.period, predictions=predictions, reducers=reducers))
    builder.Connect(controller.get_predicted_trajectory_output_port(),
                    decisions.get_decision_input_port())
    period = controller.period if log_period is None else float(log_period)
    logs = [LogVectorOutput(port, builder, period) for port in (
        state, path_state, controller.get_control_output_port(),
        controller.get_virtual_input_output_port())]
    for log, name in zip(logs, ("state_log", "path_state_log", "control_log", "v_log")):
        log.set_name(name)
    return LoopLog(controller, *logs, decisions)
