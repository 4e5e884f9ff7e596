"""The OCP description refuses bad input; node constraints, polytopes and soft bounds hold."""

import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.ocp.problem import OCP, NodeConstraint, ResidualCost, StackedDynamics
from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalPolytope
from drake_mpfc.ocp.shooting import rk4_with_sensitivities
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver
from drake_mpfc.plants.car import CarModel
from drake_mpfc.testing import central_differences
from drake_mpfc.timing import IntegratorChainTimingLaw

MODEL = CarModel()


def residual(x, u, p):
    n = x.shape[0]
    r = np.concatenate([x - [0.0, 0.0, 0.0], u], axis=1)
    rx = np.zeros((n, 5, 3))
    rx[:, :3] = np.eye(3)
    ru = np.zeros((n, 5, 2))
    ru[:, 3:] = np.eye(2)
    return r, rx, ru


def make(**kw):
    args = dict(dynamics=MODEL, horizon=2.0, intervals=20,
                stage_cost=ResidualCost(residual, 5, [1.0, 1.0, 0.1, 0.01, 0.01]),
                input_bounds=MODEL.input_bounds)
    args.update(kw)
    return OCP(**args)


@pytest.mark.parametrize("kw, match", [
    (dict(horizon=0.0), "horizon"),
    (dict(intervals=0), "intervals"),
    (dict(substeps=1.5), "substeps"),
    (dict(input_bounds=Box([0.0], [1.0])), "input_bounds"),
    (dict(state_bounds=Box([0.0], [1.0])), "state_bounds"),
    (dict(state_scale=[1.0, -1.0, 1.0]), "state_scale"),
    (dict(soft_penalty=0.0), "soft_penalty"),
])
def test_bad_descriptions_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        make(**kw)


def test_bad_weights_and_bounds_are_refused():
    with pytest.raises(ValueError, match="positive semidefinite"):
        ResidualCost(residual, 5, [1.0, -1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="symmetric"):
        ResidualCost(residual, 2, [[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(ValueError, match="inverted"):
        Box([1.0, 0.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="positive definite"):
        TerminalEllipsoid(lambda x: (x, np.eye(3)), np.diag([1.0, 0.0, 1.0]), 1.0)
    with pytest.raises(ValueError, match="nodes"):
        make(constraints=[NodeConstraint(lambda x, u: None, [0.0], [1.0], nodes=(25,))])


def test_measured_state_is_checked():
    solver = SQPSolver(make())
    with pytest.raises(ValueError, match="finite"):
        solver.solve([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="3 finite"):
        solver.solve([0.0, 0.0])


def speed_constraint(x, u):
    """u1 cos x3 <= 1: the speed along x1 (nonlinear in x and u)."""
    c = (u[:, 0] * np.cos(x[:, 2]))[:, None]
    cx = np.zeros((len(x), 1, 3))
    cx[:, 0, 2] = -u[:, 0] * np.sin(x[:, 2])
    cu = np.zeros((len(x), 1, 2))
    cu[:, 0, 0] = np.cos(x[:, 2])
    return c, cx, cu


def test_nonlinear_node_constraint_and_polytope_hold_at_the_solution():
    """Drive from (-6, 1, 0.3) towards 0 with x1' <= 1 and x1(T) in [-5, -4.5]."""
    polytope = TerminalPolytope([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], [-4.5, 5.0])
    ocp = make(constraints=[NodeConstraint(speed_constraint, [-np.inf], [1.0])],
               terminal_sets=[polytope])
    sol = SQPSolver(ocp, SQPOptions(max_iterations=200)).solve([-6.0, 1.0, 0.3])
    assert sol.success, sol.status
    c = speed_constraint(sol.x[:-1], sol.u)[0]
    assert np.all(c <= 1.0 + 1e-7)
    assert np.any(c > 1.0 - 1e-4)  # the constraint is active somewhere
    assert -5.0 - 1e-7 <= sol.x[-1, 0] <= -4.5 + 1e-7
    assert sol.kkt_residual <= 1e-6


def test_soft_state_bounds_hold_with_the_newton_type_hessian():
    """A turn against a soft bound: Gauss–Newton ignores the curvature of the shooting
    constraints (the car's cos, sin of the heading) and crawls; with it, SQP converges."""
    ocp = make(state_bounds=Box([-np.inf, -0.5, -np.inf], [np.inf, np.inf, np.inf]))
    x0 = [-5.0, 1.0, -1.2]
    sol = SQPSolver(ocp, SQPOptions(max_iterations=200, hessian="exact")).solve(x0)
    assert sol.success and sol.iterations <= 30
    assert np.all(sol.x[1:, 1] >= -0.5 - 1e-7)
    crawl = SQPSolver(ocp, SQPOptions(max_iterations=30)).solve(x0)
    assert not crawl.success


def test_rk4_sensitivities_match_finite_differences():
    dyn = StackedDynamics(MODEL, IntegratorChainTimingLaw(2))
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5, 5))
    u = rng.uniform([0.0, -0.5, -1.0], [5.0, 0.5, 1.0], size=(5, 3))
    _, A, B = rk4_with_sensitivities(dyn, x, u, 0.1, substeps=3)
    def phi_x(w):
        return rk4_with_sensitivities(dyn, w, u, 0.1, 3)[0]

    def phi_u(w):
        return rk4_with_sensitivities(dyn, x, w, 0.1, 3)[0]

    np.testing.assert_allclose(A, central_differences(phi_x, x), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(B, central_differences(phi_u, u), rtol=1e-6, atol=1e-8)
