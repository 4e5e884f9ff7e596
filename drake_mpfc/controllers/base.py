"""The sampled-data predictive controller: a periodic update every δ, a zero-order hold.

A predictive controller has two faces. As an object, ``solve(x, z, t, previous)``
computes one sample's `Decision` without any Diagram. As a LeafSystem it runs that
solve in a periodic unrestricted update (t_k = k δ), keeps the decision in its
abstract state and holds its inputs until the next sample, so a solve runs once per
sample, never when an output is evaluated.

A failed solve never raises inside a simulation: the controller falls back to the
previous decision's prediction shifted to the current time (then to the
subclass's terminal law) and says so in ``solver_status``. A failed solve is one that
returns an unusable solution (a typed `SQPStatus`, e.g. ``NON_FINITE`` where the model
gave NaN) or raises anything at all: an exception of the model or the solver, and also
``SystemExit``, which is how a failed check inside Drake arrives in Python. Only
``KeyboardInterrupt`` (and the generator protocol's exits) pass through.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_mpfc.bounds import check_scalar, check_vector
from drake_mpfc.ocp.shooting import rk4_over
from drake_mpfc.ocp.sqp import OCPSolution, SQPStatus

from .status import SolverStatus

_NO_DECISION = ()  # abstract values cannot hold None: the empty tuple before the first sample


def interval_index(grid, tau, step: float) -> np.ndarray:
    """Index of the interval of the node times ``grid`` holding each time tau, 0..N-1
    (a time on a node, up to 1e-9 step, belongs to the interval it starts)."""
    k = np.searchsorted(grid, np.asarray(tau) + 1e-9 * step, side="right") - 1
    return np.clip(k, 0, len(grid) - 2)


def shift_prediction(x_pred, u_pred, grid, tau, step: float, dynamics=None,
                     substeps: int = 1, bounds=None):
    """The prediction with nodes at ``grid`` read at the times ``tau`` (same origin):
    states interpolated linearly, inputs piecewise constant, the last input held beyond
    the end.

    Beyond the end the states are held too, or with ``dynamics`` (the OCP's model)
    integrated under the held input (RK4, ``substeps`` per interval of length ``step``):
    the appended tail then has no shooting defects, which a real-time iteration would
    otherwise spend its one step on (the ship's δ = 60 s appends three 20 s intervals a
    sample, benchmarks/repro/ship_rti_contraction.py). A tail whose integration is not
    finite, or leaves the state ``bounds`` (a `Box`; e.g. θ past the path's end,
    where the plan comes to rest and its held input need not hold it), stays held."""
    tau = np.asarray(tau, dtype=float)
    k = interval_index(grid, tau, step)
    w = np.clip((tau - grid[k]) / (grid[k + 1] - grid[k]), 0.0, 1.0)[:, None]
    x = (1.0 - w) * x_pred[k] + w * x_pred[k + 1]
    u = u_pred[k[:-1]]
    beyond = np.flatnonzero(tau > grid[-1] + 1e-9 * step)
    if dynamics is not None and beyond.size and beyond[0] > 0:
        tail = _integrated_tail(dynamics, x_pred[-1], grid[-1], tau, beyond, u,
                                step, substeps)
        if tail is not None and (bounds is None or not np.any(bounds.violation(tail))):
            x[beyond] = tail
    return x, u


def _integrated_tail(dynamics, x_end, t_end, tau, beyond, u, step, substeps):
    """The states at the times ``tau[beyond]`` past t_end, integrated from x_end under
    the inputs ``u`` (RK4); None where the model fails or gives a non-finite state."""
    tail, start, t0 = [], x_end, t_end
    try:
        with np.errstate(all="ignore"):
            for j in beyond:  # (at most a few nodes a shift)
                start = rk4_over(dynamics, start, u[j - 1], tau[j] - max(t0, tau[j - 1]),
                                 step, substeps)
                tail.append(start)
                t0 = tau[j]
    except (ValueError, ArithmeticError, np.linalg.LinAlgError):
        return None
    tail = np.asarray(tail, dtype=float)
    return tail if np.all(np.isfinite(tail)) else None


@dataclass(frozen=True)
class Decision:
    """One sample's decision: inputs to hold and the prediction behind them.

    ``x_pred`` (N+1, n) and ``u_pred`` (N, m) are the predicted (augmented) states and
    inputs on the OCP grid starting at ``t``: nodes at t + ``offsets`` (default
    k * ``step``); ``u`` and ``v`` are the first real and virtual inputs;
    ``solution`` is the raw OCP solution (None for a fallback).
    """

    t: float
    u: np.ndarray
    v: np.ndarray
    x_pred: np.ndarray
    u_pred: np.ndarray
    step: float
    status: SolverStatus
    solution: OCPSolution | None = None
    memory: dict = field(default_factory=dict)
    """What a controller carries from sample to sample besides the prediction."""
    offsets: np.ndarray | None = None
    """Node times relative to t, (N+1,), for a non-uniform grid."""

    @property
    def grid(self) -> np.ndarray:
        """Node times relative to t."""
        if self.offsets is not None:
            return self.offsets
        return self.step * np.arange(self.u_pred.shape[0] + 1)

    def shifted(self, t: float, offsets=None, dynamics=None, substeps: int = 1,
                bounds=None) -> tuple[np.ndarray, np.ndarray]:
        """Warm start at time t on the grid t + ``offsets`` (default: this grid's
        spacing): the prediction shifted by t - self.t.

        States are interpolated on the grid, inputs taken piecewise constant; beyond
        the horizon the last input is held and the last state too, or with ``dynamics``
        integrated under that input (`shift_prediction`; DESIGN: shift by δ, not by one
        interval, when δ is shorter than the OCP's interval).
        """
        grid = self.grid
        tau = (t - self.t) + (grid if offsets is None else np.asarray(offsets, dtype=float))
        return shift_prediction(self.x_pred, self.u_pred, grid, tau, self.step, dynamics,
                                substeps, bounds)

    def input_at(self, t: float) -> np.ndarray:
        """The predicted (real and virtual) input at time t (held after the horizon)."""
        return self.u_pred[int(interval_index(self.grid, t - self.t, self.step))]


def _one_line(err: BaseException) -> str:
    """An exception's message on one line (Drake's failure messages span several)."""
    return " ".join(str(err).split())


def usable(sol: OCPSolution | None) -> bool:
    """A solution whose first input may be applied: converged, stopped at the
    iteration or time limit (a real-time iteration) after QPs that solved, or with no merit
    decrease left at a feasible point. The SQP status, KKT residual and constraint
    violation say how good it is; only failed QPs and infeasibility are failures."""
    if sol is None:
        return False
    return sol.status in (SQPStatus.CONVERGED, SQPStatus.MAX_ITERATIONS,
                          SQPStatus.TIME_LIMIT) or (
        sol.status is SQPStatus.LINE_SEARCH_FAILED and sol.constraint_violation <= 1e-6)


class SampledDataController(LeafSystem):
    """Base of the predictive controllers.

    @system
    name: SampledDataController
    input_ports:
    - estimated_state
    - path_state (only with a timing law, nz > 0)
    output_ports:
    - control
    - virtual_input (only with a timing law)
    - predicted_trajectory (abstract Decision)
    - solver_status (abstract SolverStatus)
    @endsystem

    Subclasses implement ``_solve(t, x, z, previous) -> Decision`` and
    ``_fallback_input(t, x, z)`` (the safe terminal law, used when there is no
    previous decision to shift), and may declare more outputs.
    """

    def __init__(self, period: float, nx: int, nu: int, nz: int = 0, nv: int = 0):
        super().__init__()
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"sampling period δ must be positive, got {period}")
        self.period, self.nx, self.nu, self.nz, self.nv = float(period), nx, nu, nz, nv
        self.prediction_grid = (1, self.period)
        """(N, h) of the predictions; subclasses set their OCP's grid."""
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", nx)
        self._path_state = self.DeclareVectorInputPort("path_state", nz) if nz else None
        self._decision_index = self.DeclareAbstractState(AbstractValue.Make(_NO_DECISION))
        # t_0 by an initialisation event (so outputs hold u(t_0) from the start), then k δ.
        self.DeclareInitializationUnrestrictedUpdateEvent(self._on_sample)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, self.period, self._on_sample)
        # The zero-order hold: at t_k, after the solve, and at every input interval h
        # inside [t_k, t_k + δ) (see `set_input_interval`) the held value is latched
        # from the decision's predicted input (discrete updates follow unrestricted ones).
        self._held = self.DeclareDiscreteState(nu + nv)
        self.DeclareInitializationDiscreteUpdateEvent(self._latch)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, self.period, self._latch)
        held = {self.discrete_state_ticket(self._held)}
        self._control = self.DeclareVectorOutputPort(
            "control", nu, lambda c, o: o.SetFromVector(self._held_value(c)[:nu]), held)
        self._virtual_input = (self.DeclareVectorOutputPort(
            "virtual_input", nv, lambda c, o: o.SetFromVector(self._held_value(c)[nu:]),
            held) if nv else None)
        state = {self.abstract_state_ticket(self._decision_index)}
        self._predicted = self.DeclareAbstractOutputPort(
            "predicted_trajectory", lambda: AbstractValue.Make(_NO_DECISION),
            lambda c, o: o.set_value(self.decision(c) or _NO_DECISION), state)
        self._status = self.DeclareAbstractOutputPort(
            "solver_status", lambda: AbstractValue.Make(_NO_DECISION),
            lambda c, o: o.set_value(_NO_DECISION if self.decision(c) is None
                                     else self.decision(c).status), state)

    # ports ------------------------------------------------------------------
    def get_estimated_state_input_port(self):
        return self._estimated_state

    def get_path_state_input_port(self):
        return self._path_state

    def get_control_output_port(self):
        return self._control

    def get_virtual_input_output_port(self):
        return self._virtual_input

    def get_predicted_trajectory_output_port(self):
        return self._predicted

    def get_solver_status_output_port(self):
        return self._status

    def decision(self, context) -> Decision | None:
        """The decision held in the context (None before the first sample)."""
        d = context.get_abstract_state(int(self._decision_index)).get_value()
        return d if isinstance(d, Decision) else None

    # the object face ---------------------------------------------------------
    def solve(self, x, z=None, t: float = 0.0, previous: Decision | None = None) -> Decision:
        """One sample's decision from the measured state x (and path state z).

        Raises ValueError for malformed measurements (wrong size, not finite, outside
        what the controller is defined for) and a non-finite t; any failure of the solve
        itself (see the module's notes) is returned as a fallback decision with
        ``status.fallback`` set and the failure in ``status.message``.
        """
        x = check_vector(x, self.nx, "estimated_state")
        z = check_vector(z, self.nz, "path_state") if self.nz else np.zeros(0)
        t = check_scalar(t, "t")
        self._check_measurement(x, z)
        start = time.perf_counter()
        try:
            decision = self._solve(float(t), x, z, previous)
            # A subclass may return its own fallback (status.fallback set); keep it.
            ok = decision.status.fallback or usable(decision.solution)
            failure = None if ok else decision.status.message
        except (Exception, SystemExit) as err:  # not KeyboardInterrupt: see the module
            decision, failure = None, f"{type(err).__name__}: {_one_line(err)}"
        if failure is None:
            return decision
        return self._fall_back(float(t), x, z, previous, decision, failure,
                               time.perf_counter() - start)

    def _fall_back(self, t, x, z, previous, failed, message, elapsed) -> Decision:
        iterations = failed.status.iterations if failed is not None else 0
        kkt = failed.status.kkt_residual if failed is not None else float("nan")
        outcome = failed.status.outcome if failed is not None else None
        horizon = previous.grid[-1] if previous is not None else 0.0
        if previous is not None and t - previous.memory.get("solved_at", previous.t) < horizon:
            x_pred, u_pred = previous.shifted(t)
            status = SolverStatus(False, True, iterations, kkt, elapsed,
                                  f"{message}; shifted previous solution", outcome=outcome)
            memory = {**previous.memory, "solved_at": previous.memory.get("solved_at", previous.t)}
            return replace(previous, t=t, u=u_pred[0, : self.nu], v=u_pred[0, self.nu:],
                           x_pred=x_pred, u_pred=u_pred, status=status, solution=None,
                           memory=memory)
        # No previous prediction left to shift (none, or its horizon has run out).
        w = np.asarray(self._fallback_input(t, x, z), dtype=float)
        status = SolverStatus(False, True, iterations, kkt, elapsed, f"{message}; terminal law",
                              outcome=outcome)
        N, step = self.prediction_grid
        memory = previous.memory if previous is not None else self._initial_memory(x, z)
        return Decision(t=t, u=w[: self.nu], v=w[self.nu:],
                        x_pred=np.tile(np.r_[x, z], (N + 1, 1)), u_pred=np.tile(w, (N, 1)),
                        step=step, status=status, memory={**memory, "solved_at": -np.inf})

    # the system face -----------------------------------------------------------
    def _on_sample(self, context, state):
        x = self._estimated_state.Eval(context)
        z = self._path_state.Eval(context) if self.nz else None
        try:
            decision = self.solve(x, z, context.get_time(), self.decision(context))
        except ValueError as err:  # a NaN measurement: hold the previous inputs
            previous = self.decision(context)
            decision = self._fall_back(context.get_time(), np.nan_to_num(x),
                                       np.zeros(self.nz) if z is None else np.nan_to_num(z),
                                       previous, None, str(err), 0.0)
        state.get_mutable_abstract_state(int(self._decision_index)).set_value(decision)

    def _held_value(self, context):
        return context.get_discrete_state(self._held).get_value()

    def _latch(self, context, state):
        d = self.decision(context)
        if d is not None:
            state.get_mutable_vector(self._held).SetFromVector(d.input_at(context.get_time()))

    def set_input_interval(self, h: float):
        """Inputs piecewise constant on h < δ: apply the prediction piece by piece over
        [t_k, t_k + δ), as the sampled-data scheme assumes, not its first piece for δ."""
        if 0 < h < self.period * (1 - 1e-9):
            self.DeclarePeriodicDiscreteUpdateEvent(h, h, self._latch)

    def _warm_start(self, previous: Decision, t: float, offsets=None):
        """``previous`` shifted to t (`Decision.shifted`), the tail beyond its horizon
        integrated by the model of the subclass's OCP (``self.ocp``) where it stays
        within the OCP's state bounds."""
        o = self.ocp
        return previous.shifted(t, offsets, o.dynamics, o.substeps, o.state_bounds)

    # hooks -------------------------------------------------------------------
    def _solve(self, t, x, z, previous) -> Decision:  # pragma: no cover - abstract
        raise NotImplementedError

    def _fallback_input(self, t, x, z) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _check_measurement(self, x, z) -> None:
        """Raise ValueError where (x, z) is outside what the controller is defined for."""

    def _initial_memory(self, x, z) -> dict:
        """The memory a first decision starts with (e.g. a joint-angle branch)."""
        return {}
