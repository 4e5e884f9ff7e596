"""Output MPFC (5.19) with a nonlinear output y = h(x): the residual's exact derivatives,
the terminal options, and a converged solve's KKT conditions.

The arm with its tool-tip output (5.21g) along a circle: e = h(q) - p(θ) and
e' = J(q) q' - p'(θ) θ' are nonlinear in q.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.symbolic import Variable, cos, sin

from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.problems import MPFCProblem, ZeroTerminalConstraint
from drake_mpfc.problems.mpfc import PathErrorResidual, mpfc_ocp
from drake_mpfc.scenarios import arm_cartesian as arm
from drake_mpfc.timing import IntegratorChainTimingLaw


@pytest.fixture(scope="module", params=list(arm.PredictionModel))
def problem(request):
    return arm.problem(arm.Config(model=request.param))


def random_points(pb, n=6, seed=3):
    rng = np.random.default_rng(seed)
    xa = np.c_[rng.normal(size=(n, 2)), rng.normal(size=(n, 2)),
               rng.uniform(*pb.path.domain, size=(n, 1)), rng.uniform(0, 0.5, size=(n, 1))]
    ua = np.c_[rng.normal(scale=500.0, size=(n, 2)), rng.normal(size=(n, 1))]
    return xa, ua


def test_the_output_is_nonlinear_and_the_residual_takes_the_general_path(problem):
    assert problem.output_constant_jacobian is None
    assert PathErrorResidual(problem).C is None


def test_residual_jacobians_equal_finite_differences(problem):
    res = PathErrorResidual(problem)
    xa, ua = random_points(problem)
    r, rx, ru = res(xa, ua, None)
    np.testing.assert_allclose(r, res.value(xa, ua, None), atol=1e-12)
    eps = 1e-6
    for j in range(xa.shape[1]):
        d = np.zeros_like(xa)
        d[:, j] = eps
        fd = (res.value(xa + d, ua, None) - res.value(xa - d, ua, None)) / (2 * eps)
        np.testing.assert_allclose(rx[:, :, j], fd, rtol=1e-6, atol=1e-5)
    for j in range(ua.shape[1]):
        d = np.zeros_like(ua)
        d[:, j] = eps
        fd = (res.value(xa, ua + d, None) - res.value(xa, ua - d, None)) / (2 * eps)
        np.testing.assert_allclose(ru[:, :, j], fd, rtol=1e-6, atol=1e-5)


def test_residual_curvature_equals_the_derivative_of_the_weighted_jacobian(problem):
    """sum_i lam_i Hess(r_i) = d/dw (lam^T dr/dw): the second-order terms of h and y'."""
    res = PathErrorResidual(problem)
    xa, ua = random_points(problem, n=4)
    lam = np.random.default_rng(5).normal(size=(4, res.size))
    Hxx, Hxu, Huu = res.curvature(xa, ua, None, lam)
    nx = xa.shape[1]
    w = np.c_[xa, ua]

    def gradient(wp):
        _, rx, ru = res(wp[:, :nx], wp[:, nx:], None)
        return np.einsum("ni,nij->nj", lam, np.concatenate([rx, ru], axis=2))

    eps = 1e-5
    H = np.zeros((4, w.shape[1], w.shape[1]))
    for j in range(w.shape[1]):
        d = np.zeros_like(w)
        d[:, j] = eps * (1 + np.abs(w[:, j]))
        H[:, :, j] = (gradient(w + d) - gradient(w - d)) / (2 * d[:, j:j + 1])
    scale = 1 + np.abs(H).max()
    np.testing.assert_allclose(Hxx, H[:, :nx, :nx], atol=1e-5 * scale)
    np.testing.assert_allclose(Hxu, H[:, :nx, nx:], atol=1e-5 * scale)
    np.testing.assert_allclose(Huu, H[:, nx:, nx:], atol=1e-5 * scale)


def test_a_converged_solve_satisfies_its_kkt_conditions():
    pb = arm.problem(arm.Config())
    ocp, _ = mpfc_ocp(pb)
    solver = SQPSolver(ocp, SQPOptions(max_iterations=100))
    q0 = arm.inverse_kinematics(pb.path(pb.path.domain[0]) + [0.1, 0.1])
    x0 = np.r_[q0, 0.0, 0.0, pb.path.domain[0], 0.0]
    sol = solver.solve(x0)
    assert sol.converged and sol.success
    assert sol.kkt_residual < 1e-6
    theta_dot = sol.x[:, 5]
    assert theta_dot.min() >= -1e-9
    assert np.abs(sol.u[:, :2]).max() <= 4000.0 + 1e-6


def unicycle(h_of):
    """A kinematic unicycle x = (px, py, ψ), u = (speed, turn rate)."""
    px, py, psi = Variable("px"), Variable("py"), Variable("psi")
    s, w = Variable("s"), Variable("w")
    f = [s * cos(psi), s * sin(psi), w]
    return SymbolicPlantModel([px, py, psi], [s, w], f, h_of(px, py, psi),
                              input_bounds=([0.0, -1.0], [1.0, 1.0]))


def unicycle_problem(model, **kwargs):
    from drake_mpfc.paths import SplinePath

    path = SplinePath(np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0], [3.0, 0.5]]))
    return MPFCProblem(plant=model, path=path, timing=IntegratorChainTimingLaw(2),
                       Q=np.diag([1e3, 1e3, 1.0, 1.0, 1.0]), R=np.diag([0.1, 0.1, 0.01]),
                       horizon=1.0, intervals=10, error_derivative=True, **kwargs)


def test_a_zero_terminal_rate_needs_an_output_of_relative_degree_two():
    """The unicycle's y' = (s cos ψ, s sin ψ) depends on the input s: e'(T_p) = 0 cannot be
    imposed at the terminal state; e(T_p) = 0 alone, or no terminal set, is accepted."""
    for h in (lambda px, py, psi: [px, py],  # linear
              lambda px, py, psi: [px + 0.1 * cos(psi), py + 0.1 * sin(psi)]):  # a point ahead
        model = unicycle(h)
        with pytest.raises(ValueError, match="relative degree >= 2"):
            unicycle_problem(model, terminal=ZeroTerminalConstraint())
        unicycle_problem(model, terminal=None)


def test_the_ellipsoidal_region_is_refused_for_a_nonlinear_output():
    from drake_mpfc.problems import EllipsoidTerminalRegion

    model = unicycle(lambda px, py, psi: [px + 0.1 * cos(psi), py + 0.1 * sin(psi)])
    region = EllipsoidTerminalRegion(np.eye(4), 1.0)
    with pytest.raises(ValueError, match="needs a linear output"):
        unicycle_problem(model, terminal=region)


def test_a_periodic_state_must_leave_a_nonlinear_output_unchanged():
    model = unicycle(lambda px, py, psi: [px + 0.1 * psi * psi, py])
    with pytest.raises(ValueError, match="2π-periodic"):
        unicycle_problem(model, periodic_states=(2,))
    unicycle_problem(unicycle(lambda px, py, psi: [px + 0.1 * cos(psi), py]),
                     periodic_states=(2,))
