"""The real-time iteration split into its preparation and feedback phases.

A real-time iteration (Diehl, Bock, Schlöder 2005) is one full SQP step per sample.
Everything but the measured initial state is known before the measurement arrives:
the linearisation point (the previous prediction shifted to the next sample, its first
node the state predicted there), the shooting sensitivities, the costs, the boxes and
the terminal sets. `RealTimeIteration.prepare` sets the QP up there after a sample's
input is applied; `RealTimeIteration.feedback` then only updates the initial-state
constraint dx_0 = x_0 - s_0 with the measurement and solves the QP. The feedback time
is what a measurement waits for.

A solver with more iterations (an SQP iterated to convergence) is split the same way:
its first QP is the prepared one, and the feedback goes on iterating from there. The
measured initial state then enters the merit function too: the prepared point misses
the initial-state rows by |x_0 - s_0|, a hard violation like a shooting defect, which
the first full step removes (so the line search weighs it as it weighs the others).

The QP is the solver's one `MathematicalProgram`: a preparation is valid until the
solver sets its QP up again (any other solve), which `feedback` detects (it then
linearises again, at the prepared point with the measured x_0 as its constraint).
The feedback QP of a real-time iteration may be solved to its own tolerance
(``qp_tolerance``): its step is one Newton-type step, far less accurate than the
converged solve's 1e-9.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import SolverOptions

from . import sqp as sqp_module
from .sqp import CLARABEL_DEFAULTS, OCPSolution, SQPSolver, _Solve

RTI_QP_TOLERANCE = 1e-6
"""The MPFC's default tolerance of the feedback QPs: on the robot's closed loop (N = 30,
benchmarks/robot_rti.py) 13 % fewer interior-point iterations than 1e-9, the inputs
within 2.2e-4 of the input range of those at 1e-9."""

RTI_QP_OPTIONS = {"equilibrate_max_iter": 3}
"""Clarabel settings of the feedback QPs (under the solver's ``qp_options``). Each Solve
through Drake sets Clarabel up anew, its Ruiz equilibration included (0.2 ms of 4 for
the robot, 10 passes by default); 3 passes give the same interior-point iterations and
inputs within 3e-5 of the input range on the robot's closed loop, 2-3 % less feedback
time (benchmarks/robot_rti.py)."""


@dataclass
class PreparedIteration:
    """A real-time iteration set up at a predicted point, waiting for the measured state."""

    state: _Solve
    revision: int
    """The QP's revision when it was set up (stale once the solver sets it up again)."""
    preparation_time: float
    """Wall time of the preparation [s]."""
    used: bool = False

    @property
    def predicted_state(self) -> np.ndarray:
        """The first node of the linearisation point: the state predicted at the sample."""
        return self.state.s[0]


class RealTimeIteration:
    """Preparation and feedback phases of the solves of an `SQPSolver`.

    With ``max_iterations = 1`` these are real-time iterations; with more, SQPs whose
    first QP is prepared (see the module's docstring). ``qp_tolerance`` (default: the
    solver's) and ``qp_options`` (over the solver's, and for a real-time iteration over
    `RTI_QP_OPTIONS`) set Clarabel for the feedback QPs only; the solver's other solves
    keep theirs.
    """

    def __init__(self, solver: SQPSolver, qp_tolerance: float | None = None,
                 qp_options: dict | None = None):
        opts = solver.options
        self.solver = solver
        tol = opts.qp_tolerance if qp_tolerance is None else float(qp_tolerance)
        if not tol > 0:
            raise ValueError(f"qp_tolerance must be positive, got {qp_tolerance}")
        self.qp_tolerance = tol
        rti = RTI_QP_OPTIONS if opts.max_iterations == 1 else {}
        self.qp_options = {**CLARABEL_DEFAULTS, **rti, **opts.qp_options, **(qp_options or {})}
        self._options = _clarabel_options(solver, tol, opts.qp_max_iterations, self.qp_options)

    def prepare(self, x_guess, u_guess, params=None, steps=None,
                terminal_params=None) -> PreparedIteration:
        """Set the QP up at (x_guess, u_guess); x_guess[0] is the predicted initial
        state (the measurement replaces it in `feedback`)."""
        t0 = time.perf_counter()
        x_guess = np.asarray(x_guess, dtype=float)
        st = self.solver._start(x_guess[0], x_guess, u_guess, params, None, steps,
                                terminal_params)
        st.point = self.solver._linearize(st, st.s, st.q)
        return PreparedIteration(st, self.solver.qp.revision, time.perf_counter() - t0)

    def feedback(self, prepared: PreparedIteration, x0,
                 time_limit: float | None = None) -> OCPSolution:
        """The solve from the measured state x0 on a prepared QP (``time_limit`` [s]
        from now, inf: none; default the solver's `SQPOptions.time_limit`)."""
        if prepared.used:
            raise ValueError("a prepared iteration is fed back once")
        solver, st = self.solver, prepared.state
        t0 = sqp_module._now()
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != solver.nx or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {solver.nx} finite numbers, got {x0}")
        prepared.used = True
        st.x0 = x0
        if prepared.revision == solver.qp.revision:
            solver.qp.set_initial_state(x0, st.s[0])
            miss = solver.initial_state_miss(st, st.s[0])
            J, soft, hard, viol = st.point
            st.point = (J, soft, hard + float(miss.sum()), max(viol, float(miss.max())))
        else:  # the QP was set up for another solve since: again at the prepared point
            st.point = solver._linearize(st, st.s, st.q)
        kept, solver._solver_options = solver._solver_options, self._options
        try:
            solver._run(st, t0, time_limit, linearisation=prepared.preparation_time)
        finally:
            solver._solver_options = kept
        return solver._finish(st, sqp_module._now() - t0)


def _clarabel_options(solver: SQPSolver, tol: float, max_iter: int, extra: dict):
    options = SolverOptions()
    sid = solver._solver.solver_id()
    for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(sid, key, tol)
    options.SetOption(sid, "max_iter", int(max_iter))
    for key, value in extra.items():
        options.SetOption(sid, key, value)
    return options
