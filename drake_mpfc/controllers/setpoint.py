"""Set-point NMPC (2.3): steer x' = f(x, u) to a steady state (x_s, u_s).

    min  int_0^Tp ||x - x_s||^2_Q + ||u - u_s||^2_R dt + ||x(Tp) - x_s||^2_P
    s.t. x' = f(x, u), u in U, x in X, x(Tp) in E

with E = {x_s} (zero terminal constraint), an ellipsoid {||x - x_s||_P <= c} or R^n.
"""

from __future__ import annotations

import numpy as np

from drake_mpfc.bounds import check_psd
from drake_mpfc.ocp.problem import OCP, ResidualCost, TerminalCost
from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalEquality
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver

from .base import Decision, SampledDataController, usable
from .status import SolverStatus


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


class SetPointNMPC(SampledDataController):
    """Sampled-data NMPC (2.3) for a set point; ports as in `SampledDataController`.

    Args:
        model: plant model (f, jacobians, bounds).
        x_s, u_s: the steady state; f(x_s, u_s) = 0 is checked.
        Q, R, P: stage and terminal weights (P may be None: no terminal cost).
        horizon, period, intervals: T_p, δ and the OCP grid.
        terminal: "none", "equality" or "ellipsoid" (with ``terminal_radius`` c and P).
    """

    def __init__(self, model, x_s, u_s, Q, R, horizon: float, period: float,
                 intervals: int = 20, P=None, terminal: str = "none",
                 terminal_radius: float | None = None, options: SQPOptions | None = None,
                 state_scale=None, input_scale=None):
        super().__init__(period, model.nx, model.nu)
        x_s, u_s = model.check_state(x_s, "x_s"), model.check_input(u_s, "u_s")
        defect = np.abs(model.f(x_s, u_s)).max()
        if defect > 1e-6 * (1 + np.abs(x_s).max()):
            raise ValueError(f"(x_s, u_s) is not a steady state: |f(x_s, u_s)| = {defect:.3g}")
        Q = check_psd(Q, "Q", model.nx)
        R = check_psd(R, "R", model.nu)
        if np.linalg.eigvalsh(R).min() <= 0:
            raise ValueError("R must be positive definite")
        if period > horizon:
            raise ValueError(f"period δ = {period} must not exceed the horizon T_p = {horizon}")
        tcost, sets = None, []
        if P is not None:
            P = check_psd(P, "P", model.nx)
            tcost = TerminalCost(lambda x: ((x - x_s) @ P @ (x - x_s), 2 * P @ (x - x_s), 2 * P))
        if terminal == "equality":
            sets.append(TerminalEquality(lambda x: (x - x_s, np.eye(model.nx)), model.nx))
        elif terminal == "ellipsoid":
            if P is None or terminal_radius is None:
                raise ValueError("an ellipsoidal terminal region needs P and terminal_radius")
            sets.append(TerminalEllipsoid(lambda x: (x - x_s, np.eye(model.nx)), P,
                                          terminal_radius))
        elif terminal != "none":
            raise ValueError("terminal must be 'none', 'equality' or 'ellipsoid', "
                             f"got {terminal!r}")
        self.model, self.x_s, self.u_s = model, x_s, u_s
        self.ocp = OCP(dynamics=model, horizon=horizon, intervals=intervals,
                       stage_cost=quadratic_stage_residual(Q, R, x_s, u_s),
                       input_bounds=model.input_bounds, state_bounds=model.state_bounds,
                       terminal_cost=tcost, terminal_sets=sets,
                       state_scale=state_scale, input_scale=input_scale)
        self.solver = SQPSolver(self.ocp, options)
        self.prediction_grid = (self.ocp.intervals, self.ocp.step)
        self.set_input_interval(self.ocp.step)

    def _solve(self, t, x, z, previous):
        if previous is not None:
            xg, ug = previous.shifted(t)
            xg[0] = x
        else:
            xg, ug = None, np.tile(self.u_s, (self.ocp.intervals, 1))
        sol = self.solver.solve(x, xg, ug)
        status = SolverStatus(usable(sol), False, sol.iterations, sol.kkt_residual, sol.solve_time,
                              sol.status)
        return Decision(t=t, u=sol.u[0].copy(), v=np.zeros(0), x_pred=sol.x, u_pred=sol.u,
                        step=self.ocp.step, status=status, solution=sol)

    def _fallback_input(self, t, x, z):
        return self.u_s
