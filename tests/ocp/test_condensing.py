"""Partial condensing and bound screening give the full QP's answer: the same step, the
same multipliers of every row (those of the eliminated continuity rows recovered), the
same SQP iterates; and bad settings are refused."""

import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.ocp.problem import OCP, NodeConstraint, ResidualCost, TerminalCost
from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalEquality, TerminalPolytope
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver
from drake_mpfc.plants.car import CarModel

MODEL = CarModel()
X0 = np.array([-6.0, 1.0, 0.3])


def residual(x, u, p):
    n = x.shape[0]
    r = np.concatenate([x, u], axis=1)
    rx = np.zeros((n, 5, 3))
    rx[:, :3] = np.eye(3)
    ru = np.zeros((n, 5, 2))
    ru[:, 3:] = np.eye(2)
    return r, rx, ru


def lateral_speed(x, u):
    """u1 sin x3, the speed across x1 (nonlinear in x and u), and its Jacobians."""
    c = (u[:, 0] * np.sin(x[:, 2]))[:, None]
    cx = np.zeros((len(x), 1, 3))
    cx[:, 0, 2] = u[:, 0] * np.cos(x[:, 2])
    cu = np.zeros((len(x), 1, 2))
    cu[:, 0, 0] = np.sin(x[:, 2])
    return c, cx, cu


def car_ocp(N=20, soft=False, ellipsoid=False, equality=False):
    """The car towards the origin with every kind of row: input box, state bounds (hard
    or soft), a nonlinear node constraint, a terminal polytope and (optionally) a
    terminal ellipsoid or a terminal equality on the heading."""
    sets = [TerminalPolytope([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], [-4.5, 5.0])]
    if equality:
        sets.append(TerminalEquality(lambda x: (x[2:] - 0.1, np.eye(3)[2:]), 1))
    if ellipsoid:
        center = np.array([-4.75, 0.0, 0.0])
        sets.append(TerminalEllipsoid(lambda x: (x - center, np.eye(3)),
                                      np.diag([1.0, 4.0, 1.0]), 2.0))
    return OCP(dynamics=MODEL, horizon=2.0, intervals=N,
               stage_cost=ResidualCost(residual, 5, [1.0, 1.0, 0.1, 0.01, 0.01]),
               terminal_cost=TerminalCost(lambda x: (x @ x, 2 * x, 2 * np.eye(3))),
               input_bounds=MODEL.input_bounds,
               state_bounds=Box([-np.inf, -0.2, -0.35], [np.inf, 1.2, 0.35]),
               soft_state_bounds=soft,
               constraints=[NodeConstraint(lateral_speed, [-0.25], [0.25])],
               terminal_sets=sets)


def guess(N):
    """A guess off the dynamics (non-zero defects), inside the bounds."""
    t = np.linspace(0.0, 1.0, N + 1)[:, None]
    x = X0 + t * (np.array([1.5, -0.8, -0.5]) + 0.1 * np.sin(7 * t))
    u = np.tile([0.8, 0.05], (N, 1))
    return x, u


def one_qp(ocp, **options):
    solver = SQPSolver(ocp, SQPOptions(max_iterations=1, **options))
    x, u = guess(ocp.intervals)
    sol = solver.solve(X0, x, u)
    qp = solver.qp
    assert qp.last_result.is_success()
    return sol, qp.duals(qp.last_result), qp


@pytest.mark.parametrize("soft, ellipsoid, equality", [(False, True, False),
                                                    (True, False, True)])
@pytest.mark.parametrize("block", [2, 3, 7])
def test_condensed_qp_has_the_full_qps_step_and_multipliers(block, soft, ellipsoid,
                                                            equality):
    ocp = car_ocp(soft=soft, ellipsoid=ellipsoid, equality=equality)
    full, full_duals, qp = one_qp(ocp, bound_screening=0.0)
    cond, cond_duals, cqp = one_qp(ocp, bound_screening=0.0, condensing=block)
    assert cqp.condensed.prog.num_vars() < qp.prog.num_vars()
    scale = np.concatenate([ocp.state_scale, ocp.input_scale])
    assert np.allclose(cond.x / scale[:3], full.x / scale[:3], atol=1e-6)
    assert np.allclose(cond.u / scale[3:], full.u / scale[3:], atol=1e-6)
    assert len(cond_duals) == len(full_duals)
    for a, b in zip(cond_duals, full_duals):
        size = max(1.0, float(np.abs(b).max(initial=0.0)))
        assert np.allclose(a, b, atol=1e-5 * size), (a, b)
    # Among them the continuity multipliers of the eliminated rows: not all zero.
    assert np.abs(full_duals[0]).max() > 1e-3


def test_a_longer_solve_keeps_the_sparse_qp():
    """Condensing is for one-iteration solves: an SQP with it set hands Clarabel the
    sparse QP (the same iterates as without, the condensed program never set up), and
    a real-time iteration after it the condensed one again."""
    ocp = car_ocp(soft=True)
    x, u = guess(ocp.intervals)
    opts = dict(max_iterations=100, hessian="exact", bound_screening=0.0)
    full = SQPSolver(ocp, SQPOptions(**opts)).solve(X0, x, u)
    solver = SQPSolver(ocp, SQPOptions(condensing=4, **opts))
    cond = solver.solve(X0, x, u)
    assert full.success and cond.success and cond.iterations == full.iterations
    np.testing.assert_array_equal(cond.u, full.u)
    assert solver.qp.condensed.lifted == 0
    solver.solve(X0, cond.x, cond.u, max_iterations=1)
    assert solver.qp.condensed.lifted == 1


def test_screened_rows_a_solution_reaches_are_put_back():
    """Screening with a radius far below the steps: the next QPs leave out rows their
    solutions then violate; those are solved again with the rows back, and the SQP ends
    where the unscreened one does, with every bound held."""
    ocp = car_ocp()
    x, u = guess(ocp.intervals)
    plain = SQPSolver(ocp, SQPOptions(max_iterations=100, bound_screening=0.0))
    tight = SQPSolver(ocp, SQPOptions(max_iterations=100, bound_screening=1e-6,
                                      bound_screening_floor=1e-9))
    a, b = plain.solve(X0, x, u), tight.solve(X0, x, u)
    assert a.success and b.success
    assert tight.qp.resolves > 0 and plain.qp.resolves == 0
    assert abs(a.objective - b.objective) <= 1e-7 * max(1.0, abs(a.objective))
    assert np.allclose(a.u, b.u, atol=1e-6)
    box = ocp.input_bounds
    assert np.all(b.u >= box.lower - 1e-9) and np.all(b.u <= box.upper + 1e-9)
    assert np.all(b.x[1:, 1:] >= np.array([-0.2, -0.35]) - 1e-7)
    assert np.all(b.x[1:, 1:] <= np.array([1.2, 0.35]) + 1e-7)


def test_screening_is_on_by_default_in_a_real_time_iteration_only():
    """A real-time iteration leaves far rows out from its second QP on (the first has no
    step to measure the radius by); a longer solve keeps every row unless told."""
    ocp = car_ocp()
    x, u = guess(ocp.intervals)
    rti = SQPSolver(ocp, SQPOptions(max_iterations=1))
    first = rti.solve(X0, x, u)
    assert rti.qp.screened_rows == 0
    rti.solve(X0, first.x, first.u)
    assert rti.qp.screened_rows > 0
    sqp = SQPSolver(ocp, SQPOptions(max_iterations=3))
    sqp.solve(X0, x, u)
    assert sqp.options.bound_screening == 0.0 and sqp.qp.screened_rows == 0
    told = SQPSolver(ocp, SQPOptions(max_iterations=3, bound_screening=3.0))
    told.solve(X0, x, u)
    assert told.qp.screened_rows > 0


def test_a_suspended_screening_keeps_every_row_until_resumed():
    """The line search's fallback: after a failed line search the solve goes on with the
    full QP (`QPSubproblem.suspend_screening`), and the next solve screens again."""
    ocp = car_ocp()
    x, u = guess(ocp.intervals)
    solver = SQPSolver(ocp, SQPOptions(max_iterations=2, bound_screening=3.0))
    solver.solve(X0, x, u)
    assert solver.qp.screened_rows > 0
    assert solver.qp.suspend_screening() and not solver.qp.suspend_screening()
    solver.solve(X0, x, u, max_iterations=1)  # resumed at the start, no radius yet
    assert solver.qp.screened_rows == 0 and not solver.qp.screening_suspended
    plain = SQPSolver(ocp, SQPOptions(max_iterations=2, bound_screening=0.0))
    assert not plain.qp.suspend_screening()


@pytest.mark.parametrize("kw", [
    dict(condensing=0), dict(condensing=2.5), dict(condensing=-3),
    dict(bound_screening=-1.0), dict(bound_screening=np.nan),
    dict(bound_screening_floor=0.0), dict(bound_screening_floor=np.inf),
])
def test_bad_condensing_and_screening_settings_are_refused(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        SQPOptions(**kw)


def test_a_block_longer_than_the_horizon_condenses_it_whole():
    ocp = car_ocp(N=6)
    full, full_duals, _ = one_qp(ocp, bound_screening=0.0)
    cond, cond_duals, cqp = one_qp(ocp, bound_screening=0.0, condensing=50)
    assert cqp.condensed.starts.tolist() == [0]
    assert np.allclose(cond.u, full.u, atol=1e-6)
    assert np.allclose(cond_duals[0], full_duals[0], atol=1e-5 * max(
        1.0, np.abs(full_duals[0]).max()))


@pytest.mark.parametrize("block", [1, 3])
def test_lagrangian_gradient_of_the_lifted_solution_is_minus_h_d(block):
    """At the QP's solution grad J - Σ A_iᵀ λ_i = -H d over the full QP's variables (the
    stage blocks (ds_k, dq_k) and ds_N), with the lifted step and multipliers."""
    ocp = car_ocp(soft=True)
    _, _, qp = one_qp(ocp, bound_screening=0.0, condensing=block)
    lagrangian_gradient_is_minus_h_d(qp, qp.last_result)


def lagrangian_gradient_is_minus_h_d(qp, result):
    """Assert grad J - Σ A_iᵀ λ_i = -H d at a QP's solution (``result``: the step and
    multipliers, lifted where condensed) over the stage blocks and ds_N."""
    grad = qp.stationarity_from_duals(result)
    d = qp.solution(result)
    (Hs, HN), N, nx = qp.hessian, qp.N, qp.nx
    ds = d[: qp.n_s].reshape(N + 1, nx)
    dq = d[qp.n_s: qp.n_s + qp.n_q].reshape(N, qp.nu)
    Hz = np.einsum("kij,kj->ki", Hs, np.concatenate([ds[:-1], dq], axis=1))
    Hd = np.concatenate([Hz[:, :nx].reshape(-1), HN @ ds[-1], Hz[:, nx:].reshape(-1)])
    tol = 1e-6 * (1 + np.abs(Hd).max())
    np.testing.assert_allclose(grad[: qp.n_s + qp.n_q], -Hd, atol=tol)
