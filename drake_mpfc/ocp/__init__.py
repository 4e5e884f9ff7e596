"""The OCP core: description, discretisation, multiple shooting, terminal sets, the SQP."""

from .discretisation import Discretisation, solver_scales
from .problem import OCP, NodeConstraint, ResidualCost, StackedDynamics, TerminalCost
from .qp import QPSubproblem
from .sets import TerminalEllipsoid, TerminalEquality, TerminalPolytope, TerminalSet
from .shooting import linearize, rk4, rk4_with_sensitivities, simulate
from .sqp import CLARABEL_DEFAULTS, Hessian, OCPSolution, SQPOptions, SQPSolver, SQPStatus

__all__ = [
    "CLARABEL_DEFAULTS", "Discretisation", "Hessian", "NodeConstraint", "OCP", "OCPSolution",
    "QPSubproblem", "ResidualCost", "SQPOptions", "SQPSolver", "SQPStatus", "StackedDynamics",
    "TerminalCost", "TerminalEllipsoid", "TerminalEquality", "TerminalPolytope", "TerminalSet",
    "linearize", "rk4", "rk4_with_sensitivities", "simulate", "solver_scales",
]
