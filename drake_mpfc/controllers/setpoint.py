"""Set-point NMPC (2.3): a `SetPointProblem` solved every δ, as a Drake system."""

from __future__ import annotations

import numpy as np

from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver
from drake_mpfc.problems.set_point import SetPointProblem, set_point_ocp

from .base import Decision, SampledDataController
from .status import SolverStatus


class SetPointNMPC(SampledDataController):
    """Sampled-data NMPC (2.3) of a `SetPointProblem`; ports as in `SampledDataController`."""

    def __init__(self, problem: SetPointProblem, period: float,
                 options: SQPOptions | None = None):
        super().__init__(period, problem.model.nx, problem.model.nu)
        if period > problem.horizon:
            raise ValueError(f"period δ = {period} must not exceed the horizon "
                             f"T_p = {problem.horizon}")
        self.problem = problem
        self.ocp = set_point_ocp(problem)
        self.solver = SQPSolver(self.ocp, options)
        self.prediction_grid = (self.ocp.intervals, self.ocp.step)
        self.set_input_interval(self.ocp.step)

    def _solve(self, t, x, z, previous):
        if previous is not None:
            xg, ug = self._warm_start(previous, t)
            xg[0] = x
            time_limit = None
        else:
            xg, ug = None, np.tile(self.problem.u_s, (self.ocp.intervals, 1))
            time_limit = np.inf  # the first sample's solve is not limited
        sol = self.solver.solve(x, xg, ug, time_limit=time_limit)
        return Decision(t=t, u=sol.u[0].copy(), v=np.zeros(0), x_pred=sol.x, u_pred=sol.u,
                        step=self.ocp.step, status=SolverStatus.of(sol), solution=sol)

    def _fallback_input(self, t, x, z):
        return self.problem.u_s
