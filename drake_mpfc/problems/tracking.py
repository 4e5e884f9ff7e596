"""The tracking problem (3.15) / (3.5) as a description, and its OCP.

State tracking (Section 3.4). With e = x - x_r(t) the error dynamics are

    e' = f~(t, e, u) = f(e + x_r(t), u) - x_r'(t)                               (3.13)

and the OCP (3.15) minimises ∫ F(τ, e, u) dτ + E over [t_k, t_k + T_p] subject to (3.13),
x_r + e in X, u in U and e(t_k + T_p) in E_{t_k+T_p}. Predicting e by (3.13) is the same
as predicting x = x_r + e by x' = f(x, u), so the OCP here predicts the plant state and
carries x_r(t_k + τ_j), u_r(t_k + τ_j) as per-node parameters; the stage cost is that of
Assumption 3.3, F = ||x - x_r||²_{Q_F} + ||u - u_r||²_{R_F}. The terminal region is the
level set L~_t = {e | eᵀ(P(t) + I)e <= π~²(t)} of (3.44) at t = t_k + T_p: a second-order
cone whose centre x_r(t_k + T_p), matrix P + I and radius π~ follow the end time of each
solve. The time-dependent end penalty E(t) of (3.45) does not depend on the inputs and is
dropped (Lemma 3.5); the state-dependent η eᵀ(P + I)e of (3.50) is an option (Lemma 3.6).

Output tracking (Section 3.3). With e = h(x) - y_r(t) the OCP (3.5) has the zero terminal
constraint h(x(t_k + T_p)) = y_r(t_k + T_p) of Corollary 3.1, which guarantees convergence
only if the system is output trackable (Definition 3.1; `drake_mpfc.design`'s
`output_trackable` checks it at a point).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import check_conditioning, check_weight, check_weight_scalar
from drake_mpfc.ocp.problem import OCP, ResidualCost, TerminalCost
from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalEquality
from drake_mpfc.plants.base import PlantModel

from .end_penalties import quadratic_tracking_end_penalty
from .plant_problem import PlantProblem
from .terminal import TimeVaryingTerminalRegion, ZeroTerminalConstraint


class Tracking(enum.Enum):
    STATE = "state"
    """e = x - x_r(t): the OCP (3.15)."""
    OUTPUT = "output"
    """e = h(x) - y_r(t): the OCP (3.5)."""


@dataclass
class TrackingProblem(PlantProblem):
    """Description of a tracking NMPC problem (data only, no solver state).

    Attributes:
        model: the plant (f, Jacobians, h, bounds).
        reference: an object with ``state(t)`` and ``input(t)`` vectorised over an array
            of times (shapes (*t.shape, nx), (*t.shape, nu)), e.g. `Reference`; for output
            tracking also ``output(t)`` (default h(state(t))).
        Q, R: Q_F (on e) and R_F (on u - u_r) of Assumption 3.3; R > 0.
        horizon, intervals, substeps, state_scale, input_scale, soft_penalty: the
            `Discretisation` (keyword-only; scales None: from the plant's bounds).
        check_model: compare the plant's Jacobians with finite differences here
            (`PlantProblem`, keyword-only); False skips it.
        tracking: state (3.15) or output (3.5) tracking.
        terminal: None, `ZeroTerminalConstraint()` (e(t_k + T_p) = 0, Corollary 3.1) or a
            `TimeVaryingTerminalRegion` (the level sets (3.44): (P(t) + I, π~(t)) read at
            t = t_k + T_p for each solve, e.g. a `LevelSetDesign`).
        end_penalty_weight: η of (3.50), η eᵀ(P + I)e with the terminal region's matrix;
            0 drops the end penalty (Lemma 3.5); η > 0 needs the terminal region.
        terminal_law: optional (t, x) -> u, the input applied when no prediction is left
            (e.g. the 2-DoF law); default u_r(t).
    """

    model: PlantModel
    reference: object
    Q: np.ndarray
    R: np.ndarray
    tracking: Tracking = Tracking.STATE
    terminal: ZeroTerminalConstraint | TimeVaryingTerminalRegion | None = None
    end_penalty_weight: float = 0.0
    terminal_law: Callable | None = None

    def __post_init__(self):
        super().__post_init__()
        m = self.model
        self.check_plant(m)
        if not isinstance(self.tracking, Tracking):
            raise TypeError(f"tracking must be a Tracking, got {self.tracking!r}")
        if not (self.terminal is None
                or isinstance(self.terminal, (ZeroTerminalConstraint, TimeVaryingTerminalRegion))):
            raise TypeError("terminal must be None, a ZeroTerminalConstraint or a "
                            f"TimeVaryingTerminalRegion, got {self.terminal!r}")
        for name in ("state", "input"):
            if not callable(getattr(self.reference, name, None)):
                raise TypeError(f"reference must have a vectorised {name}(t) method")
        self.Q = check_weight(self.Q, "Q", self.ne)
        self.R = check_weight(self.R, "R", m.nu)
        if np.linalg.eigvalsh(self.Q).min() <= 0 or np.linalg.eigvalsh(self.R).min() <= 0:
            raise ValueError("Q_F and R_F must be positive definite (Assumption 3.3)")
        check_conditioning(self.Q, "Q (Q_F)")
        check_conditioning(self.R, "R (R_F)")
        t = np.array([0.0, float(self.horizon)])
        for name, value, n in (("target", self.target(t), self.ne),
                               ("input", np.asarray(self.reference.input(t), float), m.nu)):
            if value.shape != (2, n) or not np.all(np.isfinite(value)):
                raise ValueError(f"reference {name}(t) must be finite of shape (*t.shape, {n}) "
                                 f"for an array t, got shape {value.shape}")
        self.end_penalty_weight = eta = check_weight_scalar(
            self.end_penalty_weight, "end_penalty_weight η (3.50)")
        if self.region is not None or eta > 0:
            if self.tracking is not Tracking.STATE:
                raise ValueError("the level-set terminal region and the end penalty (3.50) "
                                 "are for state tracking (3.15)")
            if self.region is None:
                raise ValueError("an end penalty (3.50) needs the terminal region: "
                                 "terminal=TimeVaryingTerminalRegion(t -> (P(t) + I, π~(t)))")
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

    @property
    def region(self) -> TimeVaryingTerminalRegion | None:
        """The time-varying terminal region, where ``terminal`` is one."""
        return self.terminal if isinstance(self.terminal, TimeVaryingTerminalRegion) else None

    def terminal_set_at(self, t: float) -> tuple[np.ndarray, float]:
        """(P(t) + I, π~(t)) checked: a symmetric positive definite matrix, a radius > 0."""
        return self.region.at(t, self.model.nx)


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


def tracking_ocp(problem: TrackingProblem) -> OCP:
    """The discretised OCP (3.15)/(3.5) of a tracking problem.

    Node parameters p_j = (x_r or y_r, u_r) at t_k + τ_j; terminal parameters
    (t_k + T_p, target at t_k + T_p): the terminal set's centre, matrix and radius and the
    end penalty (3.50) follow the end time of each solve, given to the solver.
    """
    pb, m = problem, problem.model
    ne, nx = pb.ne, m.nx

    def terminal_error(x, p):
        if pb.tracking is Tracking.STATE:
            return x - p[1:], np.eye(nx)
        return m.h(x) - p[1:], m.output_jacobian(x)

    sets = []
    if pb.region is not None:
        M, radius = pb.terminal_set_at(pb.horizon)
        sets.append(TerminalEllipsoid(terminal_error, M, radius,
                                      shape=lambda p: pb.terminal_set_at(float(p[0]))))
    elif isinstance(pb.terminal, ZeroTerminalConstraint):
        sets.append(TerminalEquality(terminal_error, ne))
    terminal_cost = None
    if pb.end_penalty_weight > 0:
        def end_penalty(x, p):  # η eᵀ(P + I)e (3.50) at the solve's end time
            M, _ = pb.terminal_set_at(float(p[0]))
            return quadratic_tracking_end_penalty(M - np.eye(nx), pb.end_penalty_weight,
                                                  p[1:]).fun(x)

        terminal_cost = TerminalCost(end_penalty)
    return OCP(dynamics=m, **pb.discretisation(m.state_bounds, m.input_bounds, m.state_names,
                                               m.input_names),
               stage_cost=tracking_residual(pb),
               input_bounds=m.input_bounds, state_bounds=m.state_bounds,
               terminal_sets=sets, terminal_cost=terminal_cost, n_params=ne + m.nu,
               n_terminal_params=1 + ne)
