"""The SQP against an independent NLP solver (CasADi + Ipopt) on the same
discretisation: a pendulum swing-up with input bounds and soft state bounds; and the
solve's wall-time budget (`SQPOptions.time_limit`) on the same OCP."""

import numpy as np
import pytest

import drake_mpfc.ocp.sqp as sqp_module
from drake_mpfc.bounds import Box
from drake_mpfc.ocp.problem import OCP, ResidualCost, TerminalCost
from drake_mpfc.ocp.rti import RealTimeIteration
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver, SQPStatus

casadi = pytest.importorskip("casadi")

TARGET = np.array([np.pi, 0.0])
W = np.array([1.0, 0.1, 0.5])  # weights on (phi - pi, omega, u)
U_MAX, OMEGA_MAX = 0.6, 2.0


class Pendulum:
    nx, nu = 2, 1

    def f(self, x, u):
        return np.stack([x[..., 1], -np.sin(x[..., 0]) - 0.1 * x[..., 1] + u[..., 0]], -1)

    def jacobians(self, x, u):
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        A = np.zeros(lead + (2, 2))
        A[..., 0, 1] = 1.0
        A[..., 1, 0] = -np.cos(x[..., 0])
        A[..., 1, 1] = -0.1
        B = np.zeros(lead + (2, 1))
        B[..., 1, 0] = 1.0
        return A, B


def residual(x, u, p):
    n = x.shape[0]
    r = np.concatenate([x - TARGET, u], axis=1)
    rx = np.zeros((n, 3, 2))
    rx[:, 0, 0] = rx[:, 1, 1] = 1.0
    ru = np.zeros((n, 3, 1))
    ru[:, 2, 0] = 1.0
    return r, rx, ru


def make_ocp(N=40, T=8.0):
    return OCP(dynamics=Pendulum(), horizon=T, intervals=N,
               stage_cost=ResidualCost(residual, 3, W),
               input_bounds=Box([-U_MAX], [U_MAX]),
               state_bounds=Box([-np.inf, -OMEGA_MAX], [np.inf, OMEGA_MAX]),
               soft_state_bounds=False,
               terminal_cost=TerminalCost(lambda x: (
                   10 * (x - TARGET) @ (x - TARGET), 20 * (x - TARGET), 20 * np.eye(2))))


def ipopt_solution(ocp, x0, u_guess):
    N, h = ocp.intervals, ocp.step
    opti = casadi.Opti()
    X = opti.variable(2, N + 1)
    U = opti.variable(1, N)

    def f(x, u):
        return casadi.vertcat(x[1], -casadi.sin(x[0]) - 0.1 * x[1] + u)

    J = 0
    for k in range(N):
        xk, uk = X[:, k], U[:, k]
        k1 = f(xk, uk)
        k2 = f(xk + h / 2 * k1, uk)
        k3 = f(xk + h / 2 * k2, uk)
        k4 = f(xk + h * k3, uk)
        opti.subject_to(X[:, k + 1] == xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        J += h * (W[0] * (xk[0] - np.pi) ** 2 + W[1] * xk[1] ** 2 + W[2] * uk**2)
        opti.subject_to(opti.bounded(-U_MAX, uk, U_MAX))
        opti.subject_to(opti.bounded(-OMEGA_MAX, X[1, k + 1], OMEGA_MAX))
    e = X[:, N] - TARGET
    J += 10 * casadi.dot(e, e)
    opti.subject_to(X[:, 0] == x0)
    opti.minimize(J)
    opti.set_initial(U, u_guess.T)
    opti.set_initial(X, np.tile(x0, (N + 1, 1)).T)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "tol": 1e-10, "sb": "yes"})
    sol = opti.solve()
    return float(sol.value(J)), np.atleast_2d(sol.value(U)).T


def test_sqp_reaches_ipopt_optimum():
    ocp = make_ocp()
    x0 = np.array([0.0, 0.0])
    u_guess = np.full((ocp.intervals, 1), 0.3)
    sol = SQPSolver(ocp, SQPOptions(max_iterations=200, tolerance=1e-8)).solve(
        x0, u_guess=u_guess)
    assert sol.success, sol.status
    J_ref, u_ref = ipopt_solution(ocp, x0, u_guess)
    assert abs(sol.objective - J_ref) <= 1e-6 * abs(J_ref)
    np.testing.assert_allclose(sol.u, u_ref, atol=1e-4)
    assert sol.kkt_residual <= 1e-7
    assert np.all(np.abs(sol.u) <= U_MAX + 1e-9)
    assert np.all(np.abs(sol.x[1:, 1]) <= OMEGA_MAX + 1e-7)


def test_real_time_iteration_improves_merit():
    ocp = make_ocp()
    solver = SQPSolver(ocp)
    x0 = np.array([0.0, 0.0])
    first = solver.solve(x0, max_iterations=1)
    assert first.iterations == 1 and not first.success
    second = solver.solve(x0, first.x, first.u, max_iterations=1)
    assert second.objective < first.objective


def test_real_time_iteration_takes_the_full_step_of_its_linearisation_point():
    """One iteration: the full QP step (real-time iteration), reported at its
    linearisation point; with the line search it reports the point it returns."""
    ocp = make_ocp()
    x0 = np.array([0.0, 0.0])
    u_guess = np.full((ocp.intervals, 1), 0.3)
    full = SQPSolver(ocp).solve(x0, u_guess=u_guess, max_iterations=1)
    assert full.history[0]["alpha"] == 1.0
    assert full.objective == pytest.approx(full.history[0]["objective"], rel=1e-14)
    searched = SQPSolver(ocp, SQPOptions(real_time_full_step=False)).solve(
        x0, u_guess=u_guess, max_iterations=1)
    at_returned = SQPSolver(ocp).solve(x0, searched.x, searched.u, max_iterations=1)
    assert searched.objective == pytest.approx(at_returned.history[0]["objective"], rel=1e-12)
    if searched.history[0]["alpha"] == 1.0:  # the same QP, so the same full step
        np.testing.assert_allclose(searched.x, full.x, rtol=1e-12, atol=1e-12)


def test_convergence_certified_with_the_last_multipliers():
    """After a full small step the SQP checks the KKT conditions at the new point with
    the last QP's multipliers and, when they hold, returns it without another QP. The
    certificate is recomputed here from the program itself (every cost's gradient and
    every constraint's A^T lambda, `stationarity_from_duals`) at the returned point."""
    ocp = make_ocp()
    x0 = np.array([0.0, 0.0])
    u_guess = np.full((ocp.intervals, 1), 0.3)
    tol = 1e-8
    solver = SQPSolver(ocp, SQPOptions(max_iterations=200, tolerance=tol))
    sol = solver.solve(x0, u_guess=u_guess)
    assert sol.success, sol.status
    # every QP solved was a step: the last one led to the returned point
    assert len(sol.history) == sol.iterations and sol.history[-1]["alpha"] == 1.0
    solver.set_up_at(x0, sol.x, sol.u)  # the QP data at the returned point
    grad = solver.qp.stationarity_from_duals(solver.qp.last_result)[: solver.qp.w.size]
    gs, gN = solver.qp.gradient
    gnorm = max(np.abs(gs).max(), np.abs(gN).max(), 1.0)
    assert np.abs(grad).max() / gnorm == pytest.approx(sol.stationarity, rel=1e-6, abs=1e-14)
    assert sol.stationarity <= tol and sol.kkt_residual <= tol
    # and the point is the optimum: Ipopt's objective (to its bound relaxation of 1e-8,
    # as in test_sqp_reaches_ipopt_optimum), and one more QP barely moves it
    J_ref, _ = ipopt_solution(ocp, x0, u_guess)
    assert abs(sol.objective - J_ref) <= 1e-6 * abs(J_ref)
    again = SQPSolver(ocp).solve(x0, sol.x, sol.u, max_iterations=1)
    assert again.step_norm <= 1e-4


# ------------------------------------------------------------------ the time limit
class QPClock:
    """A clock that stands still except in the QPs: each costs one second."""

    def __init__(self, monkeypatch):
        self.now = 0.0
        monkeypatch.setattr(sqp_module, "_now", lambda: self.now)
        run_qp = SQPSolver._run_qp

        def timed(solver, st):
            self.now += 1.0
            return run_qp(solver, st)

        monkeypatch.setattr(SQPSolver, "_run_qp", timed)


@pytest.mark.parametrize("budget, iterations", [(0.5, 1), (2.5, 2), (3.5, 3)])
def test_time_limit_stops_before_an_iteration_that_would_not_fit(monkeypatch, budget,
                                                                  iterations):
    """An iteration (one QP, 1 s on this clock) starts only while the time spent plus the
    longest iteration so far fits the budget; the first always runs. The returned point
    is the last iterate, with its objective there, as at the iteration limit."""
    ocp = make_ocp()
    x0, u_guess = np.array([0.0, 0.0]), np.full((ocp.intervals, 1), 0.3)
    unlimited = SQPSolver(ocp, SQPOptions(max_iterations=200)).solve(x0, u_guess=u_guess)
    assert unlimited.converged and unlimited.iterations > 3
    QPClock(monkeypatch)
    solver = SQPSolver(ocp, SQPOptions(max_iterations=200, time_limit=budget))
    sol = solver.solve(x0, u_guess=u_guess)
    assert sol.status is SQPStatus.TIME_LIMIT and sol.iterations == iterations
    assert "time_limit" in sol.message and not sol.converged
    # the iterates of an SQP capped at as many iterations (line search kept throughout)
    capped = SQPSolver(ocp, SQPOptions(max_iterations=iterations, real_time_full_step=False)
                       ).solve(x0, u_guess=u_guess)
    np.testing.assert_array_equal(sol.u, capped.u)
    assert sol.objective == pytest.approx(capped.objective, rel=1e-14)
    at_returned = SQPSolver(ocp).solve(x0, sol.x, sol.u, max_iterations=1)
    assert sol.objective == pytest.approx(at_returned.history[0]["objective"], rel=1e-12)
    # per solve: inf lifts the budget, a number replaces it
    assert solver.solve(x0, u_guess=u_guess, time_limit=np.inf).converged
    assert solver.solve(x0, u_guess=u_guess, time_limit=1.5).iterations == 1


def test_time_limit_of_a_prepared_solve_counts_from_the_measurement(monkeypatch):
    """A prepared SQP (`RealTimeIteration` with more than one iteration): the
    preparation's QP set-up is outside the budget, the feedback's QPs inside, and the
    estimate of the next iteration counts the linearisation the first one had prepared."""
    ocp = make_ocp()
    x0, u_guess = np.array([0.0, 0.0]), np.full((ocp.intervals, 1), 0.3)
    QPClock(monkeypatch)
    solver = SQPSolver(ocp, SQPOptions(max_iterations=200, time_limit=1.5))
    phases = RealTimeIteration(solver)
    prepared = phases.prepare(np.tile(x0, (ocp.intervals + 1, 1)), u_guess)
    sol = phases.feedback(prepared, x0)
    assert sol.status is SQPStatus.TIME_LIMIT and sol.iterations == 1
    prepared = phases.prepare(sol.x, sol.u)
    assert phases.feedback(prepared, x0, time_limit=np.inf).converged
    # the later iterations linearise inside: the first one's estimate includes the
    # preparation's linearisation (here 1 s): 1 s spent + 2 s > 2.5 s, without it 1 + 1
    iterations = []
    for preparation in (0.0, 1.0):
        prepared = phases.prepare(np.tile(x0, (ocp.intervals + 1, 1)), u_guess)
        prepared.preparation_time = preparation
        iterations.append(phases.feedback(prepared, x0, time_limit=2.5).iterations)
    assert iterations == [2, 1]


def test_a_budget_below_one_iteration_still_takes_one_step():
    """On the real clock: 1 ns holds no iteration, and the solve makes exactly one (its
    QP solved, the line search's step taken), reported as stopped by its time limit."""
    ocp = make_ocp()
    x0, u_guess = np.array([0.0, 0.0]), np.full((ocp.intervals, 1), 0.3)
    sol = SQPSolver(ocp, SQPOptions(time_limit=1e-9)).solve(x0, u_guess=u_guess)
    assert sol.status is SQPStatus.TIME_LIMIT and sol.iterations == 1
    assert len(sol.history) == 1 and sol.history[0]["alpha"] > 0
    start = SQPSolver(ocp).solve(x0, u_guess=u_guess, max_iterations=1)
    assert sol.objective < start.history[0]["objective"]


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, "1 ms", True, [0.01]])
def test_time_limit_must_be_a_positive_number_of_seconds(bad):
    with pytest.raises(ValueError, match="time_limit"):
        SQPOptions(time_limit=bad)
    ocp = make_ocp()
    with pytest.raises(ValueError, match="time_limit"):
        SQPSolver(ocp).solve(np.zeros(2), time_limit=bad)
    assert SQPOptions(time_limit=np.inf).time_limit == np.inf
    assert SQPOptions(time_limit=np.float32(0.01)).time_limit == pytest.approx(0.01)
