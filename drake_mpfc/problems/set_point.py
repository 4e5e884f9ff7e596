"""The set-point problem (2.3) as a description: steer x' = f(x, u) to (x_s, u_s).

    min  int_0^Tp ||x - x_s||^2_Q + ||u - u_s||^2_R dt + ||x(Tp) - x_s||^2_P
    s.t. x' = f(x, u), u in U, x in X, x(Tp) in E

with E = {x_s} (`ZeroTerminalConstraint`), an ellipsoid {||x - x_s||_P <= c}
(`EllipsoidTerminalRegion`) or R^n (None).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import check_conditioning, check_weight
from drake_mpfc.ocp.problem import OCP, ResidualCost, TerminalCost
from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalEquality
from drake_mpfc.plants.base import PlantModel

from .plant_problem import PlantProblem
from .terminal import EllipsoidTerminalRegion, ZeroTerminalConstraint


def quadratic_stage_residual(Q, R, x_ref, u_ref) -> ResidualCost:
    """||x - x_ref||^2_Q + ||u - u_ref||^2_R as a weighted residual (Gauss–Newton exact)."""
    nx, nu = len(x_ref), len(u_ref)
    W = np.zeros((nx + nu, nx + nu))
    W[:nx, :nx], W[nx:, nx:] = Q, R
    Ix = np.vstack([np.eye(nx), np.zeros((nu, nx))])
    Iu = np.vstack([np.zeros((nx, nu)), np.eye(nu)])

    def residual(x, u, p):
        n = x.shape[0]
        r = np.concatenate([x - x_ref, u - u_ref], axis=1)
        return r, np.broadcast_to(Ix, (n,) + Ix.shape), np.broadcast_to(Iu, (n,) + Iu.shape)

    return ResidualCost(residual, nx + nu, W)


@dataclass
class SetPointProblem(PlantProblem):
    """Description of a set-point NMPC problem (2.3) (data only, no solver state).

    Attributes:
        model: plant model (f, jacobians, bounds).
        x_s, u_s: the steady state; f(x_s, u_s) = 0 is checked.
        Q, R: stage weights (R > 0); P: terminal weight (None: no terminal cost).
        terminal: None, `ZeroTerminalConstraint()` or an `EllipsoidTerminalRegion` in
            x - x_s.
        horizon, intervals, ...: the `Discretisation` (keyword-only; scales None: from
            the plant's bounds).
        check_model: compare the plant's Jacobians with finite differences here
            (`PlantProblem`, keyword-only); False skips it.
    """

    model: PlantModel
    x_s: np.ndarray
    u_s: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray | None = None
    terminal: ZeroTerminalConstraint | EllipsoidTerminalRegion | None = None

    def __post_init__(self):
        super().__post_init__()
        m = self.model
        self.check_plant(m)
        self.x_s, self.u_s = m.check_state(self.x_s, "x_s"), m.check_input(self.u_s, "u_s")
        defect = np.abs(m.f(self.x_s, self.u_s)).max()
        if defect > 1e-6 * (1 + np.abs(self.x_s).max()):
            raise ValueError(f"(x_s, u_s) is not a steady state: |f(x_s, u_s)| = {defect:.3g}")
        self.Q = check_weight(self.Q, "Q", m.nx)
        self.R = check_weight(self.R, "R", m.nu)
        if np.linalg.eigvalsh(self.R).min() <= 0:
            raise ValueError("R must be positive definite")
        check_conditioning(self.R, "R")
        if self.P is not None:
            self.P = check_weight(self.P, "P", m.nx)
        if not (self.terminal is None
                or isinstance(self.terminal, (ZeroTerminalConstraint, EllipsoidTerminalRegion))):
            raise TypeError("terminal must be None, a ZeroTerminalConstraint or an "
                            f"EllipsoidTerminalRegion, got {self.terminal!r}")
        if (isinstance(self.terminal, EllipsoidTerminalRegion)
                and self.terminal.P.shape != (m.nx, m.nx)):
            raise ValueError(f"the terminal ellipsoid must be {m.nx}x{m.nx}")


def set_point_ocp(pb: SetPointProblem) -> OCP:
    """The discretised OCP (2.3) of a set-point problem."""
    m, x_s = pb.model, pb.x_s
    tcost, sets = None, []
    if pb.P is not None:
        P = pb.P
        tcost = TerminalCost(lambda x: ((x - x_s) @ P @ (x - x_s), 2 * P @ (x - x_s), 2 * P))

    def error(x):
        return x - x_s, np.eye(m.nx)

    if isinstance(pb.terminal, ZeroTerminalConstraint):
        sets.append(TerminalEquality(error, m.nx))
    elif isinstance(pb.terminal, EllipsoidTerminalRegion):
        sets.append(TerminalEllipsoid(error, pb.terminal.P, pb.terminal.radius))
    return OCP(dynamics=m, **pb.discretisation(m.state_bounds, m.input_bounds, m.state_names,
                                               m.input_names),
               stage_cost=quadratic_stage_residual(pb.Q, pb.R, x_s, pb.u_s),
               input_bounds=m.input_bounds, state_bounds=m.state_bounds,
               terminal_cost=tcost, terminal_sets=sets)
