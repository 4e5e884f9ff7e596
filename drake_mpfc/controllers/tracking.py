"""Tracking NMPC (3.15) with time-varying terminal regions, and the 2-DoF controller of 3.5.5.

State tracking (Section 3.4). With e = x - x_r(t) the error dynamics are

    e' = f~(t, e, u) = f(e + x_r(t), u) - x_r'(t)                               (3.13)

and the OCP (3.15) minimises ∫ F(τ, e, u) dτ + E over [t_k, t_k + T_p] subject to (3.13),
x_r + e in X, u in U and e(t_k + T_p) in E_{t_k+T_p}. Predicting e by (3.13) is the same
as predicting x = x_r + e by x' = f(x, u), so the OCP here predicts the plant state and
carries x_r(t_k + τ_j), u_r(t_k + τ_j) as per-node parameters; the stage cost is that of
Assumption 3.3, F = ||x - x_r||²_{Q_F} + ||u - u_r||²_{R_F}. The terminal region is the
level set L~_t = {e | eᵀ(P(t) + I)e <= π~²(t)} of (3.44) at t = t_k + T_p: a second-order
cone whose centre x_r(t_k + T_p), matrix P + I and radius π~ are updated before every
solve. The time-dependent end penalty E(t) of (3.45) does not depend on the inputs and is
dropped (Lemma 3.5); the state-dependent η eᵀ(P + I)e of (3.50) is an option (Lemma 3.6).

Output tracking (Section 3.3). With e = h(x) - y_r(t) the OCP (3.5) has the zero terminal
constraint h(x(t_k + T_p)) = y_r(t_k + T_p) of Corollary 3.1, which guarantees convergence
only if the system is output trackable (Definition 3.1); `output_trackable` (from
`drake_mpfc.design.trackability`) checks that at a point and reports Example 3.1 (double
integrator, y_r = t, x = (1, 0) at t = 1) as not output trackable.

The 2-DoF comparison controller of 3.5.5 is u = clip(K(t)e + u_r(t)) with K(t) of (3.24)
(P - I, EXAMPLES.md errata), `TwoDofLaw` as a function and `TwoDofController` as a system.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_mpfc.bounds import Box, check_psd
from drake_mpfc.design.penalties import quadratic_tracking_end_penalty
from drake_mpfc.ocp.problem import OCP, ResidualCost
from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalEquality
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver
from drake_mpfc.plants.base import PlantModel

from .base import Decision, SampledDataController, usable
from .status import SolverStatus

__all__ = ["Tracking", "TerminalConstraint", "TrackingProblem", "TrackingNMPC", "TwoDofLaw",
           "TwoDofController", "tracking_residual"]


def __getattr__(name):
    # `output_trackable` lives with the other followability checks (pydrake.symbolic);
    # re-exported lazily so that importing the controllers does not load them.
    if name == "output_trackable":
        from drake_mpfc.design.trackability import output_trackable

        return output_trackable
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class Tracking(enum.Enum):
    STATE = "state"
    """e = x - x_r(t): the OCP (3.15)."""
    OUTPUT = "output"
    """e = h(x) - y_r(t): the OCP (3.5)."""


class TerminalConstraint(enum.Enum):
    LEVEL_SET = "level_set"
    """e(t_k + T_p) in L~_{t_k+T_p} (3.15e), from ``terminal_region``."""
    EQUALITY = "equality"
    """Zero terminal constraint: e(t_k + T_p) = 0 (Corollary 3.1 for outputs)."""
    NONE = "none"


TerminalRegion = Callable[[float], tuple[np.ndarray, float]]
"""t -> (M, c): the terminal region {e | eᵀ M e <= c²} at time t, e.g.
`LevelSetDesign.terminal_region` with M = P(t) + I, c = π~(t)."""


@dataclass
class TrackingProblem:
    """Description of a tracking NMPC problem (data only, no solver state).

    Attributes:
        model: the plant (f, Jacobians, h, bounds).
        reference: an object with ``state(t)`` and ``input(t)`` vectorised over an array
            of times (shapes (*t.shape, nx), (*t.shape, nu)), e.g. `Reference`; for output
            tracking also ``output(t)`` (default h(state(t))).
        Q, R: Q_F (on e) and R_F (on u - u_r) of Assumption 3.3; R > 0.
        horizon, intervals, substeps: T_p, the OCP grid, RK4 steps per interval.
        tracking: state (3.15) or output (3.5) tracking.
        terminal: the terminal constraint; LEVEL_SET needs ``terminal_region``.
        terminal_region: t -> (P(t) + I, π~(t)), read at t = t_k + T_p before each solve.
        end_penalty_weight: η of (3.50), η eᵀ(P + I)e with the terminal region's matrix;
            0 drops the end penalty (Lemma 3.5).
        terminal_law: optional (t, x) -> u, the input applied when no prediction is left
            (e.g. the 2-DoF law); default u_r(t).
        soft_penalty: weight of the exact penalty of the (soft) state constraints.
        state_scale, input_scale: scaling of x and u for the solver.
    """

    model: PlantModel
    reference: object
    Q: np.ndarray
    R: np.ndarray
    horizon: float
    intervals: int = 20
    substeps: int = 1
    tracking: Tracking = Tracking.STATE
    terminal: TerminalConstraint = TerminalConstraint.LEVEL_SET
    terminal_region: TerminalRegion | None = None
    end_penalty_weight: float = 0.0
    terminal_law: Callable | None = None
    soft_penalty: float = 1e4
    state_scale: np.ndarray | None = None
    input_scale: np.ndarray | None = None

    def __post_init__(self):
        m = self.model
        if not isinstance(self.tracking, Tracking):
            raise TypeError(f"tracking must be a Tracking, got {self.tracking!r}")
        if not isinstance(self.terminal, TerminalConstraint):
            raise TypeError(f"terminal must be a TerminalConstraint, got {self.terminal!r}")
        for name in ("state", "input"):
            if not callable(getattr(self.reference, name, None)):
                raise TypeError(f"reference must have a vectorised {name}(t) method")
        self.Q = check_psd(self.Q, "Q", self.ne)
        self.R = check_psd(self.R, "R", m.nu)
        if np.linalg.eigvalsh(self.Q).min() <= 0 or np.linalg.eigvalsh(self.R).min() <= 0:
            raise ValueError("Q_F and R_F must be positive definite (Assumption 3.3)")
        if not (np.isfinite(self.horizon) and self.horizon > 0):
            raise ValueError(f"horizon T_p must be positive, got {self.horizon}")
        t = np.array([0.0, float(self.horizon)])
        for name, value, n in (("target", self.target(t), self.ne),
                               ("input", np.asarray(self.reference.input(t), float), m.nu)):
            if value.shape != (2, n) or not np.all(np.isfinite(value)):
                raise ValueError(f"reference {name}(t) must be finite of shape (*t.shape, {n}) "
                                 f"for an array t, got shape {value.shape}")
        eta = float(self.end_penalty_weight)
        if not (np.isfinite(eta) and eta >= 0):
            raise ValueError(f"end_penalty_weight η must be >= 0 and finite (3.50), got {eta}")
        self.end_penalty_weight = eta
        needs_region = self.terminal is TerminalConstraint.LEVEL_SET or eta > 0
        if needs_region:
            if self.tracking is not Tracking.STATE:
                raise ValueError("the level-set terminal region and the end penalty (3.50) "
                                 "are for state tracking (3.15)")
            if not callable(self.terminal_region):
                raise ValueError("a level-set terminal region or an end penalty (3.50) needs "
                                 "terminal_region: t -> (P(t) + I, π~(t))")
            self.terminal_set_at(float(self.horizon))  # validates shape and radius
        if self.terminal_law is not None and not callable(self.terminal_law):
            raise TypeError("terminal_law must be callable (t, x) -> u")

    @property
    def ne(self) -> int:
        """Size of the tracking error e (nx for states, ny for outputs)."""
        return self.model.nx if self.tracking is Tracking.STATE else self.model.ny

    def target(self, t) -> np.ndarray:
        """x_r(t) (state tracking) or y_r(t) (output tracking), shape (*t.shape, ne)."""
        ref = self.reference
        if self.tracking is Tracking.STATE:
            return np.asarray(ref.state(t), dtype=float)
        if callable(getattr(ref, "output", None)):
            return np.asarray(ref.output(t), dtype=float)
        return np.asarray(self.model.h(ref.state(t)), dtype=float)

    def terminal_set_at(self, t: float) -> tuple[np.ndarray, float]:
        """(P(t) + I, π~(t)) checked: a symmetric positive definite matrix, a radius > 0."""
        M, radius = self.terminal_region(t)
        M = np.asarray(M, dtype=float)
        radius = float(np.asarray(radius, dtype=float))
        n = self.model.nx
        if M.shape != (n, n) or not np.allclose(M, M.T) or np.linalg.eigvalsh(M)[0] <= 0:
            raise ValueError(f"terminal_region({t:g}) must give a symmetric positive definite "
                             f"{n}x{n} matrix, got {M.tolist()}")
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"terminal_region({t:g}) must give a radius > 0, got {radius}")
        return M, radius


def tracking_residual(problem: TrackingProblem) -> ResidualCost:
    """F = ||e||²_Q + ||u - u_r||²_R (Assumption 3.3) with e = x - x_r or h(x) - y_r.

    The node parameters are p_j = (x_r or y_r, u_r) at t_k + j h. Gauss–Newton is exact
    for state tracking (the residual is affine).
    """
    m, ne = problem.model, problem.ne
    nu = m.nu
    W = np.zeros((ne + nu, ne + nu))
    W[:ne, :ne], W[ne:, ne:] = problem.Q, problem.R
    ru_const = np.vstack([np.zeros((ne, nu)), np.eye(nu)])
    state = problem.tracking is Tracking.STATE
    rx_state = np.vstack([np.eye(m.nx), np.zeros((nu, m.nx))])

    def residual(x, u, p):
        n = x.shape[0]
        y = x if state else m.h(x)
        r = np.concatenate([y - p[:, :ne], u - p[:, ne:]], axis=1)
        if state:
            rx = np.broadcast_to(rx_state, (n,) + rx_state.shape)
        else:
            rx = np.zeros((n, ne + nu, m.nx))
            rx[:, :ne] = m.output_jacobian(x)
        return r, rx, np.broadcast_to(ru_const, (n,) + ru_const.shape)

    return ResidualCost(residual, ne + nu, W)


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
        self._target_end = problem.target(np.array(problem.horizon))
        sets = []
        if problem.terminal is TerminalConstraint.LEVEL_SET:
            M, radius = problem.terminal_set_at(problem.horizon)
            self.terminal_set = TerminalEllipsoid(self._terminal_error, M, radius)
            sets.append(self.terminal_set)
        elif problem.terminal is TerminalConstraint.EQUALITY:
            self.terminal_set = TerminalEquality(self._terminal_error, problem.ne)
            sets.append(self.terminal_set)
        else:
            self.terminal_set = None
        self.ocp = OCP(dynamics=m, horizon=problem.horizon, intervals=problem.intervals,
                       substeps=problem.substeps, stage_cost=tracking_residual(problem),
                       input_bounds=m.input_bounds, state_bounds=m.state_bounds,
                       soft_penalty=problem.soft_penalty, terminal_sets=sets,
                       state_scale=problem.state_scale, input_scale=problem.input_scale,
                       n_params=problem.ne + m.nu)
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
    def _terminal_error(self, x):
        """e(t_k + T_p) and its Jacobian for the terminal set at the current end time."""
        pb = self.problem
        if pb.tracking is Tracking.STATE:
            return x - self._target_end, np.eye(pb.model.nx)
        return pb.model.h(x) - self._target_end, pb.model.output_jacobian(x)

    def prepare(self, t: float) -> np.ndarray:
        """Update the terminal set (centre, P + I, π~ at t + T_p) and the end penalty
        (3.50) for a solve at time t; return the node parameters (N, ne + nu)."""
        pb, t_end = self.problem, t + self.problem.horizon
        self._target_end = pb.target(np.array(t_end))
        if pb.terminal_region is not None and (
                pb.terminal is TerminalConstraint.LEVEL_SET or pb.end_penalty_weight > 0):
            M, radius = pb.terminal_set_at(t_end)
            if pb.terminal is TerminalConstraint.LEVEL_SET:
                self.terminal_set.set_shape(M, radius)
            if pb.end_penalty_weight > 0:
                self.ocp.terminal_cost = quadratic_tracking_end_penalty(
                    M - np.eye(pb.model.nx), pb.end_penalty_weight, self._target_end)
        times = t + self._node_offsets
        return np.concatenate([pb.target(times), pb.reference.input(times)], axis=1)

    def terminal_violation(self, decision: Decision) -> float:
        """How far the decision's predicted end state lies outside the terminal set of
        its end time t + T_p (0 inside): sqrt(eᵀMe) - π~ for the level set, |e|∞ for the
        equality, 0 without a terminal constraint."""
        pb = self.problem
        if pb.terminal is TerminalConstraint.NONE:
            return 0.0
        t_end = decision.t + pb.horizon
        x_end = decision.x_pred[-1]
        y_end = x_end if pb.tracking is Tracking.STATE else pb.model.h(x_end)
        e = y_end - pb.target(np.array(t_end))
        if pb.terminal is TerminalConstraint.EQUALITY:
            return float(np.max(np.abs(e)))
        M, radius = pb.terminal_set_at(t_end)
        return max(float(np.sqrt(e @ M @ e)) - radius, 0.0)

    # ------------------------------------------------------------------ the solve
    def _solve(self, t, x, z, previous):
        params = self.prepare(t)
        if previous is not None:
            xg, ug = previous.shifted(t)
            xg[0] = x
            iterations = None
        else:
            xg, ug = self._cold_start(t, x)
            iterations = max(self.first_iterations, self.solver.options.max_iterations)
        sol = self.solver.solve(x, xg, ug, params=params, max_iterations=iterations)
        relaxed = sol.status == "infeasible"
        ok = usable(sol) and not relaxed
        message = "infeasible; terminal set relaxed" if relaxed else sol.status
        status = SolverStatus(ok, relaxed, sol.iterations, sol.kkt_residual, sol.solve_time,
                              message)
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
