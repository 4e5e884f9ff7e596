"""The settings and outcomes of the SQP (`drake_mpfc.ocp.sqp`): `SQPOptions`, `Hessian`,
`SQPStatus`."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from drake_mpfc.bounds import check_flag

CLARABEL_DEFAULTS = {"iterative_refinement_reltol": 1e-10, "iterative_refinement_abstol": 1e-10}
"""Clarabel's iterative refinement of the KKT solves stops at 1e-10 instead of 1e-13 and
1e-12: enough for QPs solved to 1e-9, and 6 % less time per QP for the robot."""


class SQPStatus(enum.Enum):
    """How a solve ended."""

    CONVERGED = "converged"
    """The KKT conditions hold to the tolerances at the returned point."""
    MAX_ITERATIONS = "max_iterations"
    """The iteration limit was reached (every real-time iteration ends so): the point is
    the last iterate, its QPs solved; the KKT residual says how far from optimal it is."""
    INFEASIBLE = "infeasible"
    """A stationary point of the elastic problem with a terminal set violated: the
    least-violation solution (far from the path, the terminal set out of reach)."""
    LINE_SEARCH_FAILED = "line_search_failed"
    """No decrease of the merit function along the QP step (within rounding)."""
    TIME_LIMIT = "time_limit"
    """The solve's wall-time budget (`SQPOptions.time_limit`) would not have held another
    iteration: the point is the last iterate, its QPs solved, as at the iteration limit."""
    QP_INFEASIBLE = "qp_infeasible"
    """A QP had inconsistent hard constraints (e.g. a state bound out of reach)."""
    QP_FAILED = "qp_failed"
    """Clarabel failed on a QP (the message names its code)."""
    NON_FINITE = "non_finite"
    """The model gave a non-finite value (NaN or inf) in the linearisation or the cost at
    an iterate: no QP could be set up there (the message names what was not finite)."""


class Hessian(enum.Enum):
    """The Hessian of the QP subproblems."""

    GAUSS_NEWTON = "gauss_newton"
    """J^T W J plus the residuals' curvature (the default: cheapest, and the fewest
    iterations in the MPFC closed loops measured)."""
    EXACT = "exact"
    """Also the curvature of the shooting and node constraints with the last QP's
    multipliers (central differences of the exact sensitivities, all nodes at once), for
    problems whose constraint curvature matters (see tests/ocp/test_ocp_description.py)."""


def check_condensing(condensing) -> int:
    """``condensing`` if it is a positive integer (intervals per block), else a ValueError."""
    if isinstance(condensing, bool) or int(condensing) != condensing or condensing < 1:
        raise ValueError(f"condensing must be a positive integer (intervals per block), "
                         f"got {condensing!r}")
    return int(condensing)


def check_screening(screening, floor) -> None:
    """A ValueError unless the bound screening's factor is finite and >= 0 and its floor
    finite and > 0 (`SQPOptions.bound_screening`)."""
    if not (np.isfinite(floor) and floor > 0):
        raise ValueError(f"bound_screening_floor must be finite and > 0, got {floor}")
    if not (np.isfinite(screening) and screening >= 0):
        raise ValueError(f"bound_screening must be finite and >= 0, got {screening}")


def check_time_limit(time_limit) -> float | None:
    """``time_limit`` [s] as a float if it is positive (inf: none), None if None, else a
    ValueError (`SQPOptions.time_limit`)."""
    if time_limit is None:
        return None
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float, np.number)):
        raise ValueError(f"time_limit must be a number of seconds or None, got {time_limit!r}")
    if not time_limit > 0:  # (NaN too)
        raise ValueError(f"time_limit must be positive [s], got {time_limit}")
    return float(time_limit)


REAL_TIME_SCREENING = 3.0
"""The default `SQPOptions.bound_screening` of a real-time iteration."""


@dataclass
class SQPOptions:
    """Settings of the SQP (all tolerances in the scaled variables)."""

    max_iterations: int = 100
    """Iteration limit; 1 gives a real-time iteration."""
    tolerance: float = 1e-6
    """Relative stationarity ||grad L||_inf / max(1, ||grad J||_inf) for convergence."""
    constraint_tolerance: float = 1e-7
    """Largest constraint violation (scaled) for convergence."""
    step_tolerance: float = 1e-4
    """Largest step (scaled) for convergence."""
    line_search: bool = True
    real_time_full_step: bool = True
    """A real-time iteration (one iteration) takes the full step, as the real-time
    iteration scheme does (Diehl, Bock, Schlöder 2005), and reports the objective and
    violation of its linearisation point; longer solves keep the line search."""
    armijo: float = 1e-4
    backtrack: float = 0.5
    min_step_length: float = 1e-6
    regularization: float = 1e-9
    """Added to the scaled Hessian's diagonal, keeps every QP strictly convex."""
    retry_regularization: float = 1e-6
    """After a QP that Clarabel fails on numerically (not an infeasible one), or a line
    search without decrease, the solve goes on with this added to the scaled Hessian's
    diagonal (the failed QP solved once more; 0: no retry): a proximal term on the step,
    which vanishes at a solution, conditions the KKT system (e.g. a terminal equality next
    to active hard bounds)."""
    bound_screening: float | None = None
    """Rows of the input and state boxes whose bound is further from the linearisation
    point than this multiple of the last step (per component; at least
    ``bound_screening_floor``, scaled) are left out of the QP handed to Clarabel, and put
    back where a solution reaches them: the full QP's answer with fewer rows (see
    `drake_mpfc.ocp.qp`). 0 keeps every row; None: 3 for a real-time iteration
    (``max_iterations`` 1), 0 for longer solves, whose line search near a solution can
    turn on the QP's inexactness (which the rows change): arm_cartesian's converged SQP
    had two samples end in a failed line search with it."""
    bound_screening_floor: float = 0.1
    condensing: int = 1
    """Partial condensing of a real-time iteration's QP (a one-iteration solve): the states
    inside blocks of this many intervals are eliminated from the program Clarabel solves
    (`drake_mpfc.ocp.condensing`); 1 solves the sparse QP as it is. The same QP, a smaller
    KKT system: with bound screening the robot's and the UR5's feedback is faster in
    blocks of 3, the CSTR's is not (the extra coefficient updates outweigh Clarabel's
    saving). Longer solves (an SQP, a real-time MPFC's converged first sample) keep the
    sparse QP: condensing squares the conditioning, and on the ship's N = 100, whose QP
    is flat in its inputs, a condensed SQP took 11-32 iterations a sample against 5-6
    and wandered along the valley to the iteration limit once. For the same reason the
    ship's N = 100 real-time QP solved to 1e-6 moves the inputs by up to 6e-2 of their
    range (1e-2 for the sparse QP from 1e-6 to 1e-9)."""
    active_set: bool = False
    """Each QP first solved on the active set of the QP before (its active rows fixed as
    equalities, the others and an inactive cone left out) and checked against the full QP's
    KKT conditions; where the guess does not hold within two rounds, Clarabel's
    interior-point solve of the full QP (`drake_mpfc.ocp.active_set`). The same QP
    solutions, fewer interior-point iterations; it pays where the active set changes
    little and the rows left out are many that bound screening keeps (linear rows, soft
    bounds): the car's real-time iteration took 0.87 of the feedback time at the median,
    2.3 times as long at the p99 (the failed guesses); the robot's converged SQP 0.76 over
    its whole path and 0.89 in its transient, its real-time iteration 1.11
    (`benchmarks/car_mpfc.py`, `benchmarks/robot_mpfc.py`, `benchmarks/robot_rti.py`)."""
    time_limit: float | None = None
    """Wall-time budget of a solve [s] (None: none), for an SQP that must answer within
    its sample: before each iteration after the first, the solve stops with
    `SQPStatus.TIME_LIMIT` if the time spent plus its longest iteration so far exceeds the
    budget, and returns its last iterate (at least one QP step, as a real-time
    iteration). A prepared solve (`drake_mpfc.ocp.rti`) counts from the measurement, its
    first iteration's estimate with the preparation's linearisation, which the later
    iterations make inside. The controllers' converged first sample
    (``first_iterations``) is not limited. Clarabel's own Solve is not interrupted: the
    budget bounds the number of iterations, and a budget below one iteration's time
    gives a real-time iteration with the SQP's line search."""
    qp_tolerance: float = 1e-9
    qp_max_iterations: int = 200
    qp_options: dict = field(default_factory=dict)
    """Further Clarabel settings by name (e.g. {"iterative_refinement_max_iter": 2}); they
    override ``CLARABEL_DEFAULTS``."""
    hessian: Hessian = Hessian.GAUSS_NEWTON
    """A `Hessian` (or its value, "gauss_newton" or "exact")."""
    elastic_penalty: float = 1e3
    """Initial weight of the terminal sets' elastic slacks; grows x10 while they are used."""
    elastic_penalty_max: float = 1e9

    def __post_init__(self):
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ValueError("max_iterations must be a positive integer")
        for name in ("tolerance", "constraint_tolerance", "step_tolerance", "qp_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if not isinstance(self.hessian, Hessian):
            try:
                self.hessian = Hessian(self.hessian)
            except ValueError:
                raise ValueError(f"hessian must be one of {[h.value for h in Hessian]}, "
                                 f"got {self.hessian!r}") from None
        if not 0 < self.backtrack < 1 or not 0 < self.armijo < 0.5:
            raise ValueError("need 0 < backtrack < 1 and 0 < armijo < 0.5")
        check_condensing(self.condensing)
        check_flag(self.active_set, "active_set")
        self.time_limit = check_time_limit(self.time_limit)
        if self.bound_screening is None:
            self.bound_screening = REAL_TIME_SCREENING if self.max_iterations == 1 else 0.0
        check_screening(self.bound_screening, self.bound_screening_floor)
        for name in ("regularization", "retry_regularization"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(self, name)}")
