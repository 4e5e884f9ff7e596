"""The active-set warm start gives the full QP's answer: the same step and multipliers of
every row as Clarabel's interior-point solve, a KKT point of the full QP (-H d the
Lagrangian's gradient), on the sparse and the condensed program, with the rows a guess
gets wrong released or fixed; and bad settings are refused."""

import numpy as np
import pytest

from drake_mpfc.ocp.active_set import HeldGuess
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver

from .test_condensing import X0, car_ocp, guess, lagrangian_gradient_is_minus_h_d
from .test_sqp_lq import lq_problem


def solved_twice(ocp, x, u, **options):
    """The QP at (x, u) solved by the interior point (which seeds the guess), the guess at
    (x, u) after it; (solver, interior-point result, guess's result)."""
    solver = SQPSolver(ocp, SQPOptions(max_iterations=1, active_set=True, **options))
    qp = solver.qp
    solver.solve(X0, x, u)
    ipm = qp.last_result
    assert ipm.is_success() and not isinstance(ipm, HeldGuess)
    return solver, ipm, qp.solve(solver._solver, solver._solver_options)


def assert_same_answer(qp, a, b, tol=1e-6):
    np.testing.assert_allclose(qp.solution(a)[: qp.w.size], qp.solution(b)[: qp.w.size],
                               atol=tol)
    for da, db in zip(qp.duals(a), qp.duals(b)):
        size = max(1.0, float(np.abs(db).max(initial=0.0)))
        np.testing.assert_allclose(da, db, atol=1e3 * tol * size)


@pytest.mark.parametrize("soft, ellipsoid, equality", [(False, True, False),
                                                    (True, False, True)])
@pytest.mark.parametrize("block", [1, 3])
def test_a_held_guess_is_the_full_qps_solution(block, soft, ellipsoid, equality):
    ocp = car_ocp(soft=soft, ellipsoid=ellipsoid, equality=equality)
    x, u = guess(ocp.intervals)
    solver, ipm, held = solved_twice(ocp, x, u, bound_screening=0.0, condensing=block)
    qp = solver.qp
    assert isinstance(held, HeldGuess) and qp.active_set.held == 1
    # Some rows fixed, some left out: the guess is not the unconstrained QP.
    active = [s for s in qp.active_set._guess[1] if isinstance(s, np.ndarray)]
    assert sum(int(np.count_nonzero(s)) for s in active) > 0
    assert_same_answer(qp, held, ipm)
    lagrangian_gradient_is_minus_h_d(qp, held)


def test_a_guess_from_a_nearby_qp_holds_or_leaves_it_to_the_interior_point():
    """The active set of one QP handed to the next (linearised elsewhere, as in an SQP):
    whatever the guess does, the answer is the interior-point solve's of the same QP."""
    ocp = car_ocp(ellipsoid=True)
    x, u = guess(ocp.intervals)
    solver = SQPSolver(ocp, SQPOptions(max_iterations=1, active_set=True,
                                       bound_screening=0.0))
    reference = SQPSolver(ocp, SQPOptions(max_iterations=1, bound_screening=0.0))
    solver.solve(X0, x, u)
    for shift in (0.02, 0.1, 0.3):
        xs, us = x + shift * np.array([0.5, -0.3, 0.2]), u * (1 + shift)
        mine, theirs = solver.solve(X0, xs, us), reference.solve(X0, xs, us)
        scale = np.concatenate([ocp.state_scale, ocp.input_scale])
        np.testing.assert_allclose(mine.x / scale[:3], theirs.x / scale[:3], atol=1e-6)
        np.testing.assert_allclose(mine.u / scale[3:], theirs.u / scale[3:], atol=1e-6)
    assert solver.qp.active_set.tried == 3


def test_rows_a_guess_gets_wrong_are_fixed_or_released():
    """The double integrator from 1 m at rest with |u| <= 3 (its first three inputs at the
    bound): a guess that leaves out an active input row must fix it (its solution
    violates it); one with an inactive input row fixed at its bound must release it (its
    multiplier pulls away from the bound). Each holds in its second round, with the full
    QP's answer."""
    ocp, *_ = lq_problem(bounds=(-3.0, 3.0))
    solver = SQPSolver(ocp, SQPOptions(max_iterations=1, active_set=True,
                                       bound_screening=0.0))
    solver.solve(np.array([1.0, 0.0]))
    qp, a = solver.qp, solver.qp.active_set
    ipm = qp.last_result
    prog, right = a._guess
    assert a._layout(prog)[0][0].binding is qp._input_box
    active = np.flatnonzero(right[0])
    assert 0 < active.size < qp.n_q
    released = [s.copy() if isinstance(s, np.ndarray) else s for s in right]
    released[0][active[-1]] = 0
    extra = [s.copy() if isinstance(s, np.ndarray) else s for s in right]
    extra[0][active[-1] + 1] = right[0][active[-1]]
    for wrong in (released, extra):
        a._guess = (prog, wrong)
        rounds, held = a.rounds, a.held
        result = qp.solve(solver._solver, solver._solver_options)
        assert (a.rounds - rounds, a.held - held) == (2, 1)
        assert_same_answer(qp, result, ipm)


def test_a_real_time_loop_with_the_guess_keeps_the_interior_points_inputs():
    """Sample by sample (a real-time iteration of the car towards the origin, its QP
    condensed and screened), the inputs with the guess are those without it."""
    ocp = car_ocp(ellipsoid=True)
    runs = [SQPSolver(ocp, SQPOptions(max_iterations=1, condensing=3, active_set=flag))
            for flag in (False, True)]
    x, u = guess(ocp.intervals)
    states = [X0.copy(), X0.copy()]
    guesses = [(x, u), (x, u)]
    for _ in range(15):
        sols = [s.solve(x0, *g) for s, x0, g in zip(runs, states, guesses)]
        np.testing.assert_allclose(sols[1].u, sols[0].u, atol=1e-5)
        states = [sol.x[1] for sol in sols]
        guesses = [(np.vstack([sol.x[1:], sol.x[-1:]]), np.vstack([sol.u[1:], sol.u[-1:]]))
                   for sol in sols]
    assert runs[1].qp.active_set.held > 0


@pytest.mark.parametrize("value", [1, "yes", None, 0.5])
def test_active_set_must_be_a_bool(value):
    with pytest.raises(ValueError, match="active_set must be true or false"):
        SQPOptions(active_set=value)
