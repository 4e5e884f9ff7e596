"""Tracking NMPC (3.15) with time-varying terminal regions, and the 2-DoF controller of 3.5.5.

`TrackingNMPC` solves a `drake_mpfc.problems.TrackingProblem` every δ: the OCP (3.15) of
state tracking (or (3.5) of output tracking) with the terminal region of the solve's end
time t_k + T_p.

The 2-DoF comparison controller of 3.5.5 is u = clip(K(t)e + u_r(t)) with K(t) of (3.24)
(P - I, docs/thesis_examples.md, erratum ER1), `TwoDofLaw` as a function and
`TwoDofController` as a system.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_mpfc.bounds import Box
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver, SQPStatus
from drake_mpfc.problems.tracking import Tracking, TrackingProblem, tracking_ocp

from .base import Decision, SampledDataController
from .status import SolverStatus


class TrackingNMPC(SampledDataController):
    """Sampled-data tracking NMPC (3.15) (or (3.5) for outputs) of a `TrackingProblem`.

    @system
    name: TrackingNMPC
    input_ports:
    - estimated_state
    output_ports:
    - control
    - reference
    - predicted_trajectory
    - solver_status
    @endsystem

    ``reference`` is x_r(t) (y_r(t) for output tracking) at the context's time. Every
    sample t_k = k δ solves the OCP warm-started from the previous prediction shifted by δ
    (the first from a guess that blends the measured error into the reference over T_p)
    and holds the first input until t_k + δ. Input constraints are hard, state constraints
    soft (exact penalty), the terminal constraint hard (an elastic slack is driven to zero;
    a prediction is accepted only if the set holds). If the terminal set is out of reach
    the least-violation solution is applied and flagged as a fallback.
    """

    def __init__(self, problem: TrackingProblem, period: float,
                 options: SQPOptions | None = None, first_iterations: int = 100):
        m = problem.model
        super().__init__(period, m.nx, m.nu)
        if period > problem.horizon:
            raise ValueError(f"period δ = {period} exceeds the horizon T_p = {problem.horizon}")
        self.problem = problem
        self.ocp = tracking_ocp(problem)
        self.solver = SQPSolver(self.ocp, options)
        self.prediction_grid = (self.ocp.intervals, self.ocp.step)
        self.set_input_interval(self.ocp.step)
        self.first_iterations = int(first_iterations)
        self._node_offsets = self.ocp.times[:-1]
        self._reference = self.DeclareVectorOutputPort(
            "reference", problem.ne,
            lambda c, o: o.SetFromVector(problem.target(np.array(c.get_time()))),
            {self.time_ticket()})

    def get_reference_output_port(self):
        return self._reference

    # ------------------------------------------------------------------ the OCP's data
    def parameters(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The data of a solve at time t: node parameters (N, ne + nu) = (target, u_r) at
        the nodes, terminal parameters (t + T_p, target(t + T_p)) for the terminal set
        and the end penalty (3.50)."""
        pb, t_end = self.problem, t + self.problem.horizon
        times = t + self._node_offsets
        nodes = np.concatenate([pb.target(times), pb.reference.input(times)], axis=1)
        return nodes, np.r_[t_end, pb.target(np.array(t_end))]

    def terminal_violation(self, decision: Decision) -> float:
        """How far the decision's predicted end state lies outside the terminal set of
        its end time t + T_p (0 inside): sqrt(eᵀMe) - π~ for the level set, |e|∞ for the
        equality, 0 without a terminal constraint."""
        pb = self.problem
        if pb.terminal is None:
            return 0.0
        t_end = decision.t + pb.horizon
        x_end = decision.x_pred[-1]
        y_end = x_end if pb.tracking is Tracking.STATE else pb.model.h(x_end)
        e = y_end - pb.target(np.array(t_end))
        if pb.region is None:
            return float(np.max(np.abs(e)))
        M, radius = pb.terminal_set_at(t_end)
        return max(float(np.sqrt(e @ M @ e)) - radius, 0.0)

    # ------------------------------------------------------------------ the solve
    def _solve(self, t, x, z, previous):
        params, p_end = self.parameters(t)
        if previous is not None:
            xg, ug = self._warm_start(previous, t)
            xg[0] = x
            iterations = time_limit = None
        else:
            xg, ug = self._cold_start(t, x)
            iterations = max(self.first_iterations, self.solver.options.max_iterations)
            time_limit = np.inf  # the converged start
        sol = self.solver.solve(x, xg, ug, params=params, max_iterations=iterations,
                                terminal_params=p_end, time_limit=time_limit)
        # The terminal set out of reach: the least-violation solution, flagged.
        relaxed = sol.status is SQPStatus.INFEASIBLE
        status = SolverStatus.of(sol, fallback=relaxed, message=(
            "infeasible; terminal set relaxed" if relaxed else None))
        return Decision(t=t, u=sol.u[0].copy(), v=np.zeros(0), x_pred=sol.x, u_pred=sol.u,
                        step=self.ocp.step, status=status, solution=sol)

    def _cold_start(self, t, x):
        """x_r + (1 - τ/T_p) e(t_k) on the grid and u_r: a guess that ends on the reference."""
        pb = self.problem
        tau = self.ocp.times
        x_r = np.asarray(pb.reference.state(t + tau), dtype=float)
        xg = x_r + (1.0 - tau / pb.horizon)[:, None] * (x - x_r[0])
        ug = pb.model.input_bounds.clip(np.asarray(pb.reference.input(t + tau[:-1]), float))
        return xg, ug

    def _fallback_input(self, t, x, z):
        pb = self.problem
        u = (pb.terminal_law(t, x) if pb.terminal_law is not None
             else pb.reference.input(np.array(t)))
        return pb.model.input_bounds.clip(np.asarray(u, dtype=float).reshape(-1))


class TwoDofLaw:
    """u = clip(K(t)(x - x_r(t)) + u_r(t)) of Section 3.5.5: feedforward u_r plus the LTV
    feedback K(t) of (3.24), clipped to the input box.

    ``gain(t)`` -> K(t) (nu, nx), e.g. `RiccatiDesign.K_at`; ``reference`` has state(t),
    input(t). Callable as law(t, x) for one time and state.
    """

    def __init__(self, reference, gain: Callable, input_bounds: Box):
        if not callable(gain):
            raise TypeError("gain must be callable t -> K(t)")
        for name in ("state", "input"):
            if not callable(getattr(reference, name, None)):
                raise TypeError(f"reference must have a {name}(t) method")
        if not isinstance(input_bounds, Box):
            raise TypeError(f"input_bounds must be a Box, got {type(input_bounds).__name__}")
        x_r = np.asarray(reference.state(np.array(0.0)), dtype=float).reshape(-1)
        u_r = np.asarray(reference.input(np.array(0.0)), dtype=float).reshape(-1)
        K = np.asarray(gain(0.0), dtype=float)
        if K.shape != (u_r.size, x_r.size) or u_r.size != input_bounds.size:
            raise ValueError(f"K(t) must have shape ({u_r.size}, {x_r.size}) and the input box "
                             f"{u_r.size} entries, got {K.shape} and {input_bounds.size}")
        self.reference, self.gain, self.input_bounds = reference, gain, input_bounds
        self.nx, self.nu = x_r.size, u_r.size

    def __call__(self, t: float, x) -> np.ndarray:
        t = np.array(float(t))
        ref = self.reference
        if callable(getattr(ref, "state_and_input", None)):  # one inversion for both
            x_r, u_r = ref.state_and_input(t)
        else:
            x_r, u_r = ref.state(t), ref.input(t)
        e = np.asarray(x, dtype=float).reshape(-1) - np.asarray(x_r)
        u = np.asarray(self.gain(float(t)), dtype=float) @ e + np.asarray(u_r)
        return self.input_bounds.clip(u.reshape(-1))


class TwoDofController(LeafSystem):
    """The 2-DoF controller u = clip(K(t)e + u_r(t)), e = x - x_r(t), as a Drake system.

    @system
    name: TwoDofController
    input_ports:
    - estimated_state
    output_ports:
    - control
    @endsystem

    With ``period=None`` (default, as in 3.5.5) the feedback is continuous in time: the
    output is evaluated from the current state and time (direct feedthrough). With a
    period δ it is sampled at t_k = k δ and held (zero-order hold) in a discrete state.
    """

    def __init__(self, law: TwoDofLaw, period: float | None = None):
        super().__init__()
        if not isinstance(law, TwoDofLaw):
            raise TypeError(f"law must be a TwoDofLaw, got {type(law).__name__}")
        self.law, self.period = law, None if period is None else float(period)
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", law.nx)
        if self.period is None:
            self._control = self.DeclareVectorOutputPort(
                "control", law.nu, self._calc_continuous,
                {self.time_ticket(), self._estimated_state.ticket()})
            return
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"period δ must be positive, got {period}")
        self._held = self.DeclareDiscreteState(BasicVector(np.zeros(law.nu)))
        self.DeclareInitializationDiscreteUpdateEvent(self._sample)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, self.period, self._sample)
        self._control = self.DeclareStateOutputPort("control", self._held)

    def get_estimated_state_input_port(self):
        return self._estimated_state

    def get_control_output_port(self):
        return self._control

    def _calc_continuous(self, context, output):
        output.SetFromVector(self.law(context.get_time(), self._estimated_state.Eval(context)))

    def _sample(self, context, state):
        u = self.law(context.get_time(), self._estimated_state.Eval(context))
        state.get_mutable_vector(int(self._held)).SetFromVector(u)
