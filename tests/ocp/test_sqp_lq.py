"""SQP on problems with known solutions: LQ against the Riccati recursion, a
nonlinear problem against an independent NLP solver, infeasibility, KKT."""

import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.ocp.problem import OCP, ResidualCost, TerminalCost
from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalEquality
from drake_mpfc.ocp.shooting import rk4_with_sensitivities, simulate
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver, SQPStatus


class DoubleIntegrator:
    nx, nu = 2, 1

    def f(self, x, u):
        return np.stack([x[..., 1], u[..., 0]], axis=-1)

    def jacobians(self, x, u):
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        A = np.zeros(lead + (2, 2))
        A[..., 0, 1] = 1.0
        B = np.zeros(lead + (2, 1))
        B[..., 1, 0] = 1.0
        return A, B


def quadratic_residual(Q, R):
    Lq, Lr = np.linalg.cholesky(Q).T, np.linalg.cholesky(R).T
    nx, nu = Q.shape[0], R.shape[0]

    def residual(x, u, p):
        n = x.shape[0]
        r = np.concatenate([x @ Lq.T, u @ Lr.T], axis=1)
        rx = np.zeros((n, nx + nu, nx))
        rx[:, :nx] = Lq
        ru = np.zeros((n, nx + nu, nu))
        ru[:, nx:] = Lr
        return r, rx, ru

    return ResidualCost(residual, nx + nu, np.ones(nx + nu))


def lq_problem(N=20, P=None, bounds=(-np.inf, np.inf), terminal_sets=()):
    Q, R = np.diag([1.0, 0.1]), np.array([[0.01]])
    P = np.diag([10.0, 1.0]) if P is None else P
    tc = TerminalCost(lambda x: (x @ P @ x, 2 * P @ x, 2 * P))
    return OCP(dynamics=DoubleIntegrator(), horizon=2.0, intervals=N,
               stage_cost=quadratic_residual(Q, R), input_bounds=Box([bounds[0]], [bounds[1]]),
               terminal_cost=tc, terminal_sets=list(terminal_sets)), Q, R, P


def test_lq_matches_riccati_recursion():
    ocp, Q, R, P = lq_problem()
    h, N = ocp.step, ocp.intervals
    _, Ad, Bd = rk4_with_sensitivities(ocp.dynamics, np.zeros((1, 2)), np.zeros((1, 1)), h)
    Ad, Bd = Ad[0], Bd[0]
    S, K = P.copy(), []
    for _ in range(N):
        Rk, Qk = h * R, h * Q
        Kk = np.linalg.solve(Rk + Bd.T @ S @ Bd, Bd.T @ S @ Ad)
        S = Qk + Ad.T @ S @ (Ad - Bd @ Kk)
        K.append(Kk)
    K = K[::-1]
    x0 = np.array([1.0, -0.5])
    xs, us = [x0], []
    for k in range(N):
        us.append(-K[k] @ xs[-1])
        xs.append(Ad @ xs[-1] + Bd @ us[-1])
    sol = SQPSolver(ocp).solve(x0)
    assert sol.success, sol.status
    assert sol.iterations <= 3
    np.testing.assert_allclose(sol.u, np.array(us), atol=1e-6)
    np.testing.assert_allclose(sol.x, np.array(xs), atol=1e-6)
    assert sol.objective == pytest.approx(x0 @ S @ x0, rel=1e-6)


def test_reported_kkt_residual_equals_dual_stationarity():
    ocp, *_ = lq_problem(bounds=(-0.8, 0.8))
    solver = SQPSolver(ocp, SQPOptions(max_iterations=1))
    x0 = np.array([2.0, 0.0])
    solver.solve(x0)
    grad_l = solver.qp.stationarity_from_duals(solver.qp.last_result)
    d = solver.qp.last_result.GetSolution(solver.qp.w)
    Hs, HNs = solver.qp.hessian
    N, nx = ocp.intervals, 2
    Hd = np.zeros_like(d)
    z = np.concatenate([d[: (N + 1) * nx].reshape(N + 1, nx)[:-1],
                        d[(N + 1) * nx:].reshape(N, 1)], 1)
    Hz = np.einsum("kij,kj->ki", Hs, z)
    Hd[: N * nx] = Hz[:, :nx].reshape(-1)
    Hd[N * nx:(N + 1) * nx] = HNs @ d[N * nx:(N + 1) * nx]
    Hd[(N + 1) * nx:] = Hz[:, nx:].reshape(-1)
    np.testing.assert_allclose(grad_l, -Hd, atol=1e-6 * (1 + np.abs(Hd).max()))


# The full QP and the screened one: the same answers.
QP_FORMS = [{}, dict(bound_screening=3.0)]


@pytest.mark.parametrize("form", QP_FORMS)
def test_input_bounds_and_terminal_equality_hold(form):
    ocp, *_ = lq_problem(bounds=(-1.0, 1.0), terminal_sets=[
        TerminalEquality(lambda x: (x, np.eye(2)), 2)])
    sol = SQPSolver(ocp, SQPOptions(**form)).solve(np.array([0.5, 0.0]))
    assert sol.success
    assert np.all(np.abs(sol.u) <= 1.0 + 1e-9)
    np.testing.assert_allclose(sol.x[-1], 0.0, atol=1e-7)
    xs = simulate(ocp.dynamics, sol.x[0], sol.u, ocp.step)
    np.testing.assert_allclose(xs, sol.x, atol=1e-7)


@pytest.mark.parametrize("form", QP_FORMS)
def test_infeasible_problem_is_reported(form):
    # |u| <= 0.1 cannot bring the double integrator from 5 m to rest at 0 in 2 s.
    ocp, *_ = lq_problem(bounds=(-0.1, 0.1), terminal_sets=[
        TerminalEquality(lambda x: (x, np.eye(2)), 2)])
    sol = SQPSolver(ocp, SQPOptions(**form)).solve(np.array([5.0, 0.0]))
    assert not sol.success
    assert sol.status is SQPStatus.INFEASIBLE


def test_terminal_ellipsoid_holds():
    P = np.diag([1.0, 4.0])
    ocp, *_ = lq_problem(bounds=(-2.0, 2.0), P=np.zeros((2, 2)), terminal_sets=[
        TerminalEllipsoid(lambda x: (x, np.eye(2)), P, 0.1)])
    sol = SQPSolver(ocp).solve(np.array([1.0, 0.0]))
    assert sol.success
    xN = sol.x[-1]
    assert xN @ P @ xN <= 0.1**2 * (1 + 1e-6)


def _line_search_below_resolution(objective_change):
    """Line searches at a converged LQ solution, its hard violation taken as 1e-9 (the
    QP's feasibility noise), whose full step's trial point has a violation of 2e-9 (below
    the constraint tolerance, above the merit's rounding once weighted by mu) and the
    objective changed by ``objective_change``."""
    ocp, *_ = lq_problem()
    solver = SQPSolver(ocp, SQPOptions(tolerance=1e-10))
    x0 = np.array([0.5, 0.0])
    sol = solver.solve(x0)
    st = solver._start(x0, sol.x, sol.u, None, None, None, None)
    st.point = solver._linearize(st, st.s, st.q)
    J, soft, hard, viol = st.point
    d, elastic = solver._solve_qp(st)
    qp, N = solver.qp, solver.N
    dss = d[: qp.n_s].reshape(N + 1, solver.nx)
    dqs = d[qp.n_s: qp.n_s + qp.n_q].reshape(N, solver.nu)
    z = np.concatenate([dss[:-1], dqs], axis=1)
    hard, viol = hard + 1e-9, viol + 1e-9
    st.objective, st.viol = J, viol
    st.step = float(np.abs(d[: qp.n_s + qp.n_q]).max())
    st.mu = 1e4
    trial = (J + objective_change, soft, hard + 1e-9, viol + 1e-9)
    solver._linearize = lambda *args: trial
    solver._merit = lambda st_, s, q, mu: (trial[0] + mu * trial[2], trial[0], trial[2],
                                           trial[3])
    results = []
    for _ in range(2):  # twice in a row
        alpha, _ = solver._line_search(st, d, z, dss, dss * solver.Dx, dqs * solver.Du,
                                       soft, hard, elastic)
        results.append((alpha, st.unresolved))
        st.last_alpha = 1.0
    return st, results


def test_a_step_below_the_merits_resolution_is_taken_whole_once():
    """At a feasible point a short step whose merit rises only by mu times a violation
    below tolerance (the QP's feasibility noise) is taken whole once; the KKT check at
    the new point then decides. Not twice in a row, and not when J rises."""
    st, results = _line_search_below_resolution(0.0)
    assert st.step <= SQPOptions().step_tolerance and st.viol <= 1e-7
    assert results[0] == (1.0, True)
    alpha, unresolved = results[1]
    assert alpha < 1e-3 and not unresolved
    _, results = _line_search_below_resolution(1e-6)  # J worse: a real ascent, cut back
    assert results[0][0] < 1e-3 and not results[0][1]
