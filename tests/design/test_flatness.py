"""Flat parametrisations, the projection (4.55)/(4.56), Definition 4.4, (4.60) and the OCP (4.57).

Checks against the theory: Φ, Ψ reproduce the dynamics exactly along output trajectories;
the steady states are the model's; Jacobians match finite differences; minimum times match
closed forms (bang-bang chains), a phase-plane computation (car), Drake's Toppra (robot) and
Ipopt on the same discretisation (Van de Vusse); bad paths are reported where they fail.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

from drake_mpfc.bounds import Box
from drake_mpfc.design.consistency import (
    PathConsistencyError,
    input_scaling,
    steady_state_consistency,
)
from drake_mpfc.design.flat_systems import FlatSystem, ImplicitEquation, output_derivatives
from drake_mpfc.design.minimum_time import MinimumTimeFeedforward, chain_flow
from drake_mpfc.design.path_projection import PathProjection, PathValidityError
from drake_mpfc.jets import Jet
from drake_mpfc.paths import FunctionPath
from drake_mpfc.plants.base import PlantModel
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.plants.van_de_vusse import VanDeVusseModel
from drake_mpfc.thesis.car import CarFlat, car_path
from drake_mpfc.thesis.robot import TwoLinkArmFlat, robot_path
from drake_mpfc.thesis.van_de_vusse import VanDeVusseFlat, vdv_path_p1, vdv_path_p2

RNG = np.random.default_rng(7)


# ----------------------------------------------------------------------------- helpers

def poly_outputs(coefs, t, order):
    """y_i^(j)(t) of polynomial outputs, as t-jets of order 1 (value, d/dt) and values."""
    def der(c, j):
        p = np.polynomial.Polynomial(c)
        for _ in range(j):
            p = p.deriv()
        return p(t)
    jets = [[Jet(np.stack([der(c, j), der(c, j + 1)])) for j in range(order + 1)] for c in coefs]
    values = [[der(c, j) for j in range(order + 1)] for c in coefs]
    return jets, values


def implicit_time_jet(eq: ImplicitEquation, Yj, Yv):
    """w(t) as a t-jet by the implicit-function theorem: w' = -G_t / G_w."""
    w = eq.solve(Yv)
    G_w = eq.residual(Jet(np.stack([w, np.ones_like(w)])), Yv).c[1]
    G = eq.residual(Jet(np.stack([w, np.zeros_like(w)])), Yj)
    return Jet(np.stack([w, -G.c[1] / G_w])), w


def stack(comps):
    return np.stack([np.broadcast_to(np.asarray(c, dtype=float), np.shape(comps[0]))
                     for c in comps], axis=-1)


def finite_difference_error(pr: PathProjection, z, v, scales):
    """max relative error of the projection's Jacobians against central differences."""
    maps = pr.evaluate(z, v)
    q = np.column_stack([z, v])
    worst = 0.0
    for j in range(pr.n + 1):
        e = 1e-6 * scales[j]
        qp, qm = q.copy(), q.copy()
        qp[:, j] += e
        qm[:, j] -= e
        a = pr.evaluate(qp[:, :-1], qp[:, -1], False)
        b = pr.evaluate(qm[:, :-1], qm[:, -1], False)
        for A, B, J in ((a.x, b.x, maps.x_q), (a.u, b.u, maps.u_q),
                        (a.margins, b.margins, maps.margins_q)):
            fd = (A - B) / (2 * e)
            worst = max(worst, np.abs(fd - J[:, :, j]).max(initial=0.0)
                        / (1 + np.abs(fd).max(initial=0.0)))
    return worst


def random_states(pr: PathProjection, scales, M=8):
    lo, hi = pr.domain
    z = np.zeros((M, pr.n))
    z[:, 0] = RNG.uniform(lo + 0.02 * (hi - lo), hi - 0.02 * (hi - lo), M)
    for j in range(1, pr.n):
        z[:, j] = RNG.normal(size=M) * 0.05 * scales[j]
    z[:, 1] = np.abs(z[:, 1])
    return z, RNG.normal(size=M) * 0.05 * scales[pr.n]


# ----------------------------------------------------------------------------- flat maps

def test_output_derivatives_are_4_53():
    p = [RNG.normal(size=5) for _ in range(4)]  # p, p', p'', p''' at 5 points
    z = [RNG.normal(size=5) for _ in range(4)]  # θ, θ', θ'', θ'''
    y = output_derivatives([p], z, 3)[0]
    th1, th2, th3 = z[1], z[2], z[3]
    np.testing.assert_allclose(y[0], p[0])
    np.testing.assert_allclose(y[1], p[1] * th1)  # (4.53a)
    np.testing.assert_allclose(y[2], p[2] * th1**2 + p[1] * th2)  # (4.53b)
    np.testing.assert_allclose(y[3], p[3] * th1**3 + 3 * p[2] * th1 * th2 + p[1] * th3)


def test_van_de_vusse_maps_reproduce_the_dynamics():
    """Along random output trajectories, x = Φ(y, y') and u = Ψ(y, y', y'') give x' = f(x, u)
    (4.62) and h(x) = y (4.63): Φ, Ψ are the flat parametrisation (4.64)."""
    model = VanDeVusseModel()
    flat = VanDeVusseFlat(model)
    coefs = [[111.0, 3.0, -5.0, 2.0], [2.4, 0.5, 1.0, -0.5]]
    Yj, Yv = poly_outputs(coefs, np.linspace(0.0, 0.3, 9), 2)
    cBj, cB = implicit_time_jet(flat.implicit, Yj, Yv)
    assert np.abs(flat.implicit.residual(cB, Yv)).max() < 1e-12
    x = flat.state(Yj, cBj)
    X = stack([c.c[0] for c in x])
    Xdot = stack([c.c[1] for c in x])
    U = stack(flat.input(Yv, cB))
    np.testing.assert_allclose(Xdot, model.f(X, U), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(model.h(X), stack([Yv[0][0], Yv[1][0]]), rtol=1e-13)


def test_van_de_vusse_rest_is_the_models_steady_state():
    model = VanDeVusseModel()
    for path in (vdv_path_p1(), vdv_path_p2()):
        pr = PathProjection(VanDeVusseFlat(model), path)
        theta = np.linspace(*path.domain, 11)
        maps = pr.evaluate(pr.rest(theta), derivatives=False)
        xs, us = model.steady_state(path(theta))
        np.testing.assert_allclose(maps.x, xs, rtol=1e-12)
        np.testing.assert_allclose(maps.u, us, rtol=1e-12)
        np.testing.assert_allclose(model.f(maps.x, maps.u), 0.0, atol=1e-9)


def test_car_maps_reproduce_the_dynamics_and_example_4_3():
    model = CarModel()
    flat = CarFlat(model)
    Yj, Yv = poly_outputs([[0.0, 2.0, 0.3, -0.1], [1.0, 0.5, -0.4, 0.2]],
                          np.linspace(0.0, 2.0, 9), 2)
    x = flat.state(Yj, None)
    X, Xdot = stack([c.c[0] for c in x]), stack([c.c[1] for c in x])
    np.testing.assert_allclose(Xdot, model.f(X, stack(flat.input(Yv, None))), atol=1e-12)
    # Along p = (θ, ρ(θ)) of (5.14): yaw arctan ρ' (the path's third component),
    # u1 = θ' sqrt(1 + ρ'²), u2 = arctan((1 + ρ'²)^(-3/2) ρ'') (Example 4.3).
    path = car_path()
    pr = PathProjection(flat, path, chain_length=2, components=(0, 1))
    theta = np.linspace(-29.0, -1.0, 13)
    speed = RNG.uniform(0.1, 3.0, theta.size)
    maps = pr.evaluate(np.column_stack([theta, speed]), derivatives=False)
    d = path.derivatives(theta, 2)
    rho1, rho2 = d[1, :, 1], d[2, :, 1]
    np.testing.assert_allclose(maps.x, path(theta), atol=1e-12)
    np.testing.assert_allclose(maps.u[:, 0], speed * np.sqrt(1 + rho1**2), rtol=1e-12)
    np.testing.assert_allclose(maps.u[:, 1], np.arctan((1 + rho1**2) ** -1.5 * rho2),
                               atol=1e-12)
    # The general maps of Example 4.3 agree with the along-path ones while moving.
    z = np.column_stack([theta, speed])
    P = [[d[r, :, i] for r in range(3)] for i in range(2)]
    Y = output_derivatives(P, [theta, speed, np.zeros_like(theta)], 2)
    np.testing.assert_allclose(stack(flat.state(Y, None)), pr.evaluate(z, None, False).x,
                               atol=1e-12)
    np.testing.assert_allclose(stack(flat.input(Y, None)), maps.u, atol=1e-12)


def test_robot_input_map_is_the_inverse_dynamics():
    model = TwoLinkArmModel()
    flat = TwoLinkArmFlat(model)
    q, qd, qdd = (RNG.normal(size=(6, 2)) for _ in range(3))
    Y = [[q[:, i], qd[:, i], qdd[:, i]] for i in range(2)]
    U = stack(flat.input(Y, None))
    np.testing.assert_allclose(U, model.inverse_dynamics(q, qd, qdd), rtol=1e-12)
    X = stack(flat.state(Y, None))
    np.testing.assert_allclose(model.f(X, U)[:, 2:], qdd, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("case", ["vdv_p1", "vdv_p2", "car", "robot2", "robot3"])
def test_projection_jacobians_match_finite_differences(case):
    """Exact Jacobians of Φ(z), Ψ(z) (jets; for Van de Vusse through the implicit c_B)."""
    pr, scales = {
        "vdv_p1": (PathProjection(VanDeVusseFlat(), vdv_path_p1()), [1, 1, 10, 100]),
        "vdv_p2": (PathProjection(VanDeVusseFlat(), vdv_path_p2()), [1, 30, 500, 1e4]),
        "car": (PathProjection(CarFlat(), car_path(), 2, (0, 1)), [1, 2, 3]),
        "robot2": (PathProjection(TwoLinkArmFlat(), robot_path(), 2), [1, 1, 10]),
        "robot3": (PathProjection(TwoLinkArmFlat(), robot_path(), 3), [1, 1, 10, 50]),
    }[case]
    z, v = random_states(pr, scales)
    assert finite_difference_error(pr, z, v, scales) < 1e-6


def test_chain_flow_is_the_exact_solution():
    z, v, t = RNG.normal(size=(5, 3)), RNG.normal(size=5), RNG.uniform(0, 2, 5)
    zt, dz, dv, dt = chain_flow(z, v, t)
    np.testing.assert_allclose(zt[:, 0], z[:, 0] + z[:, 1] * t + z[:, 2] * t**2 / 2
                               + v * t**3 / 6)
    np.testing.assert_allclose(zt[:, 2], z[:, 2] + v * t)
    np.testing.assert_allclose(dt, np.column_stack([zt[:, 1], zt[:, 2], v]))
    e = 1e-6
    for j in range(3):
        dzj = np.zeros_like(z)
        dzj[:, j] = e
        fd = (chain_flow(z + dzj, v, t)[0] - chain_flow(z - dzj, v, t)[0]) / (2 * e)
        np.testing.assert_allclose(dz[:, :, j], fd, atol=1e-8)
    np.testing.assert_allclose(dv, (chain_flow(z, v + e, t)[0] - chain_flow(z, v - e, t)[0])
                               / (2 * e), atol=1e-8)


# ----------------------------------------------------------------------------- Definition 4.4

def test_van_de_vusse_paths_are_strongly_steady_state_consistent():
    for path in (vdv_path_p1(), vdv_path_p2()):
        report = steady_state_consistency(PathProjection(VanDeVusseFlat(), path))
        assert report.strong and report.weak and not report.violations
        assert report.equilibrium_residual < 1e-9  # (4.58a)
        assert report.output_residual < 1e-12  # (4.58b)
        assert min(m.min() for m in report.margins.values()) > 0


def test_inconsistent_path_is_reported_where_it_fails():
    """Along (110 °C, y2), y2 up to 3.4, the stationary c_A falls below 2 mol/l: the report
    names the constraint and where, and (4.57) refuses the path."""
    model = VanDeVusseModel()
    path = FunctionPath(lambda th: (110.0, th), (2.2, 3.4), name="too far")
    pr = PathProjection(VanDeVusseFlat(model), path)
    report = steady_state_consistency(pr)
    assert not report.weak and not report.strong
    (c_a,) = [v for v in report.violations if v.constraint == "c_A >= 2"]
    crossing = brentq(lambda y2: model.steady_state([110.0, y2])[0][0] - 2.0, 2.2, 3.4)
    assert c_a.weak and abs(c_a.theta_start - crossing) < 1e-4 and c_a.theta_end == 3.4
    assert "c_A >= 2" in report.summary()
    with pytest.raises(PathConsistencyError, match=r"c_A >= 2.*leaves the closed set") as err:
        MinimumTimeFeedforward(pr, (-1e5, 1e5), intervals=10)
    assert not err.value.report.weak


def test_car_path_is_only_weakly_consistent():
    """u1 = 0 at rest lies on the bound of U = [0, 6] x [-0.63, 0.63] (so 0 is not in int U,
    Corollary 4.1 holds partially); the steering angle stays inside."""
    pr = PathProjection(CarFlat(), car_path(), 2, (0, 1))
    report = steady_state_consistency(pr)
    assert report.weak and not report.strong
    (v,) = report.violations
    assert v.constraint == "u1 >= 0" and not v.weak
    assert (v.theta_start, v.theta_end) == car_path().domain
    assert report.margins["u2 <= 0.63"].min() > 0 and report.margins["u2 >= -0.63"].min() > 0
    with pytest.raises(PathConsistencyError, match="weakly"):
        MinimumTimeFeedforward(pr, (-1.0, 1.0), intervals=10)


# ----------------------------------------------------------------------------- bad paths

def test_car_yaw_leaving_its_domain_is_reported():
    circle = FunctionPath(lambda th: (np.sin(th), -np.cos(th)), (0.0, 3.0), name="circle")
    with pytest.raises(PathValidityError, match=r"yaw in \(-π/2, π/2\)") as err:
        PathProjection(CarFlat(), circle, 2)
    assert abs(err.value.theta - np.pi / 2) < 3.1 / 1000  # p1'(θ) = cos θ = 0


def test_van_de_vusse_output_without_steady_state_is_reported():
    """y2 below 2 sqrt(c_In k2/k1): the quadratic (4.64a) has no real root."""
    model = VanDeVusseModel()
    path = FunctionPath(lambda th: (110.0, 3.7 - th), (1.5, 2.2), name="low y2")
    with pytest.raises(PathValidityError, match="real root") as err:
        PathProjection(VanDeVusseFlat(model), path)
    y2_min = 2.0 * np.sqrt(model.params.c_in * model.k2(110.0) / model.k1(110.0))
    assert abs(err.value.theta - (3.7 - y2_min)) < 0.7 / 1000


class _Cubic(PlantModel):
    """x' = u with the output y = x³ - 3x: flat only away from x = ±1."""

    nx = nu = ny = 1
    state_names, input_names = ("x",), ("u",)
    state_bounds = input_bounds = Box.unbounded(1)

    def f(self, x, u):
        return np.asarray(u, dtype=float)

    def jacobians(self, x, u):
        return np.zeros(np.shape(x) + (1,)), np.ones(np.shape(x) + (1,))

    def h(self, x):
        return np.asarray(x) ** 3 - 3 * np.asarray(x)


class _CubicFlat(FlatSystem):
    orders = (1,)
    name = "cubic"

    def __init__(self):
        self.model = _Cubic()
        self.implicit = ImplicitEquation(
            lambda w, Y: w * w * w - 3.0 * w - Y[0][0],
            lambda Y: 2.0 * np.cos(np.arccos(np.clip(Y[0][0] / 2.0, -1.0, 1.0)) / 3.0), "x")

    def state(self, Y, w):
        return (w,)

    def input(self, Y, w):
        return (Y[0][1] / (3.0 * w * w - 3.0),)


def test_singular_implicit_parametrisation_is_reported():
    """y = -θ runs into y = -2, where ∂G/∂x = 3x² - 3 = 0 on the branch x >= 1."""
    path = FunctionPath(lambda th: (-th,), (-1.0, 2.0), name="to the fold")
    with pytest.raises(PathValidityError, match="singular parametrisation") as err:
        PathProjection(_CubicFlat(), path)
    assert err.value.theta == pytest.approx(2.0, abs=1e-12)
    ok = FunctionPath(lambda th: (-th,), (-1.0, 1.5))
    x = PathProjection(_CubicFlat(), ok).evaluate([[0.0, 0.0]], derivatives=False).x
    assert x[0, 0] ** 3 - 3 * x[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_bad_problem_settings_are_refused():
    pr = PathProjection(TwoLinkArmFlat(), robot_path(), 2)
    with pytest.raises(ValueError, match="chain_length"):
        PathProjection(TwoLinkArmFlat(), robot_path(), 5)
    with pytest.raises(ValueError, match="components"):
        PathProjection(CarFlat(), car_path(), 2)
    with pytest.raises(ValueError, match="0 inside"):
        MinimumTimeFeedforward(pr, (0.0, 50.0))
    with pytest.raises(ValueError, match="intervals"):
        MinimumTimeFeedforward(pr, (-50.0, 50.0), intervals=1)
    with pytest.raises(ValueError, match="constraint_points"):
        MinimumTimeFeedforward(pr, (-50.0, 50.0), constraint_points=(0.5, 1.5))
    with pytest.raises(ValueError, match="require_consistency"):
        MinimumTimeFeedforward(pr, (-50.0, 50.0), require_consistency="maybe")


# ----------------------------------------------------------------------------- (4.60)

def test_input_scaling_of_the_car():
    """u1 -> 0 linearly as θ' -> 0, u2 = arctan(curvature) does not: (4.60) holds partially
    (Example 4.3); on a straight line it holds."""
    pr = PathProjection(CarFlat(), car_path(), 2, (0, 1))
    res = input_scaling(pr)
    assert res.satisfied == (True, False) and not res.holds
    speed = np.linalg.norm(car_path().derivatives(res.theta, 1)[1][:, :2], axis=1)
    np.testing.assert_allclose(res.norms[:, :, 0] / res.speeds[:, None],
                               np.broadcast_to(speed, res.norms.shape[:2]), rtol=1e-12)
    line = FunctionPath(lambda th: (th, 0.5 * th), (0.0, 10.0))
    assert input_scaling(PathProjection(CarFlat(), line, 2)).holds
    robot = input_scaling(PathProjection(TwoLinkArmFlat(), robot_path(), 2))
    assert robot.satisfied == (False, False)  # u -> g(q) at rest


# ----------------------------------------------------------------------------- OCP (4.57)

@pytest.mark.parametrize("n, vmax", [(2, 1.0), (3, 10.0)])
def test_unconstrained_chain_gives_the_bang_bang_minimum_time(n, vmax):
    """Without U and X only V binds: rest to rest over Δθ in T* = 2 sqrt(Δθ/a) (n = 2) and
    (32 Δθ/v̄)^(1/3) (n = 3), with v = ±v̄ switching at T/2 resp. T/4 and 3T/4."""
    pr = PathProjection(TwoLinkArmFlat(), robot_path(), n)
    pb = MinimumTimeFeedforward(pr, (-vmax, vmax), intervals=40,
                                input_bounds=Box.unbounded(2), state_bounds=Box.unbounded(4))
    sol = pb.solve()
    dtheta = 5.3
    exact = 2 * np.sqrt(dtheta / vmax) if n == 2 else (32 * dtheta / vmax) ** (1 / 3)
    assert sol.ocp.success and sol.duration == pytest.approx(exact, rel=1e-7)
    signs = np.sign(np.diff(np.r_[0, np.flatnonzero(np.diff(np.sign(sol.v))) + 1, 40]))
    assert np.allclose(np.abs(sol.v), vmax, rtol=1e-6) and signs.size == n


@pytest.fixture(scope="module")
def vdv_solutions():
    out = {}
    for name, path in (("P1", vdv_path_p1()), ("P2", vdv_path_p2())):
        pb = MinimumTimeFeedforward(PathProjection(VanDeVusseFlat(), path), (-1e6, 1e6),
                                    intervals=24)
        out[name] = pb.solve()
    return out


def test_van_de_vusse_minimum_times_match_the_thesis(vdv_solutions):
    """Section 4.4.2: P1 in < 0.2 h, P2 in ≈ 0.06 h (with |v| <= 1e6), total well below the
    1.0 h of the earlier heuristic; shorter than the slow admissible motion it started from."""
    p1, p2 = vdv_solutions["P1"], vdv_solutions["P2"]
    assert 0.1 < p1.duration < 0.2
    assert 0.04 < p2.duration < 0.07
    assert p1.duration + p2.duration < 0.3
    for sol in (p1, p2):
        assert sol.ocp.success and sol.ocp.kkt_residual < 1e-6
        assert sol.duration < sol.initial_duration


def test_van_de_vusse_feedforward_meets_every_constraint_between_the_nodes(vdv_solutions):
    for sol in vdv_solutions.values():
        check = sol.check(per_interval=200)
        assert check["max_input_violation"] == 0.0 and check["max_state_violation"] == 0.0
        assert check["max_virtual_input_violation"] == 0.0
        assert check["min_path_speed"] > -1e-10 and check["min_domain_margin"] > 0
        assert check["end_state_error"] < 1e-9
        lo, hi = sol.problem.projection.domain
        assert lo - 1e-9 <= check["theta_range"][0] and check["theta_range"][1] <= hi + 1e-9
    # A constraint is active: minimum time presses against U or X somewhere.
    p1 = vdv_solutions["P1"]
    _, _, x, u = p1.evaluate(p1.fine_times(20))
    assert min(x[:, 0].min() - 2.0, u[:, 1].min() - 106.2) < 1e-3


def test_feedforward_signal_matches_psi_of_z(vdv_solutions):
    sol = vdv_solutions["P2"]
    traj = sol.input_trajectory(per_interval=10)
    t = sol.fine_times(10)
    u = np.array([traj.value(ti).ravel() for ti in t])
    np.testing.assert_allclose(u, sol.evaluate(t)[3], rtol=1e-12)
    assert traj.end_time() == pytest.approx(sol.duration)


def _ipopt_minimum_time(pb, z, v, T):
    """(4.57) discretised exactly like `MinimumTimeFeedforward` (same chain flow, points and
    rows; c_B a variable with the implicit equation (4.64a)), solved by Ipopt."""
    ca = pytest.importorskip("casadi")
    from math import factorial

    pr, n, N = pb.projection, pb.n, pb.N
    th0, th1 = pr.domain
    opti = ca.Opti()
    Z, V, Tf = opti.variable(N + 1, n), opti.variable(N), opti.variable()
    h = Tf / N
    opti.subject_to(Z[0, :].T == pb.start_state)
    opti.subject_to(Z[N, :].T == pb.end_state)
    q = ca.MX.sym("q")
    comps = [ca.MX(c) for c in pr.path.fn(q)]
    derivs = [[c] for c in comps]
    for d in derivs:
        for _ in range(2):
            d.append(ca.jacobian(d[-1], q))
    pfun = ca.Function("p", [q], [e for d in derivs for e in d])

    def flow(zk, vk, t):
        return [sum(zk[j] * t ** (j - i) / factorial(j - i) for j in range(i, n))
                + vk * t ** (n - i) / factorial(n - i) for i in range(n)]

    for k in range(N):
        zk = [Z[k, j] for j in range(n)]
        nxt = flow(zk, V[k], h)
        for i in range(n):
            opti.subject_to(Z[k + 1, i] == nxt[i])
        for s in pb.constraint_points:
            zs = flow(zk, V[k], s * h)
            pv = pfun(zs[0])
            Y = output_derivatives([list(pv[:3]), list(pv[3:])], zs + [V[k]], 2)
            c_b = opti.variable()
            opti.set_initial(c_b, 1.0)
            opti.subject_to(pr.flat.implicit.residual(c_b, Y) == 0)
            opti.subject_to(c_b >= 0.1)
            if not (k == 0 and s == 0.0) and s != 1.0:  # as the masked rest/duplicate rows
                x, u = pr.flat.state(Y, c_b), pr.flat.input(Y, c_b)
                opti.subject_to(opti.bounded(2.0, x[0], 10.0))
                opti.subject_to(u[0] >= 0.0)
                opti.subject_to(opti.bounded(106.2, u[1], 115.0))
            if 0.0 < s < 1.0 or (s == 0.0 and k > 0):
                opti.subject_to(zs[1] >= 0)
                opti.subject_to(opti.bounded(th0, zs[0], th1))
    vmax = pb.v_bounds.upper[0]
    opti.subject_to(opti.bounded(-vmax, V, vmax))
    opti.subject_to(Tf >= 1e-4)
    opti.minimize(Tf / pb.initial_duration)
    opti.set_initial(Z, z)
    opti.set_initial(V, v)
    opti.set_initial(Tf, T)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "max_iter": 3000, "tol": 1e-10})
    return float(opti.solve().value(Tf))


def _vdv_peer(path, N):
    pb = MinimumTimeFeedforward(PathProjection(VanDeVusseFlat(), path), (-1e6, 1e6),
                                intervals=N)
    ours = pb.solve(refine=0)  # the same discretisation, no tightening
    T0 = pb.initial_duration
    slow = pb._profile(T0, np.linspace(0.0, T0, N + 1))  # Ipopt starts cold, like ours
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # casadi's numpy-mode notice
        T = _ipopt_minimum_time(pb, slow[:, :pb.n], np.diff(slow[:, pb.n - 1]) / (T0 / N), T0)
    return ours.duration, T


def test_van_de_vusse_minimum_time_agrees_with_ipopt_reduced():
    ours, ipopt = _vdv_peer(vdv_path_p2(), 12)
    assert ours == pytest.approx(ipopt, rel=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("path", [vdv_path_p1(), vdv_path_p2()], ids=["P1", "P2"])
def test_van_de_vusse_minimum_time_agrees_with_ipopt(path):
    ours, ipopt = _vdv_peer(path, 30)
    assert ours == pytest.approx(ipopt, rel=1e-5)


def _phase_plane_minimum_time(path, u1_max, a, num=100001):
    """Time-optimal rest-to-rest speed profile s = θ'² under θ'|p'(θ)| <= u1_max and
    |θ''| <= a: s = min(forward, backward) passes with |ds/dθ| <= 2a under the limit curve;
    T = ∫ dθ/√s, exact for s linear between grid points."""
    theta = np.linspace(*path.domain, num)
    dth = theta[1] - theta[0]
    limit = (u1_max / np.linalg.norm(path.derivatives(theta, 1)[1][:, :2], axis=1)) ** 2
    fwd, bwd = np.empty(num), np.empty(num)
    fwd[0] = bwd[-1] = 0.0
    for i in range(1, num):
        fwd[i] = min(limit[i], fwd[i - 1] + 2 * a * dth)
        bwd[-1 - i] = min(limit[-1 - i], bwd[-i] + 2 * a * dth)
    r = np.sqrt(np.minimum(fwd, bwd))
    return float(np.sum(2 * dth / (r[:-1] + r[1:])))


@pytest.mark.parametrize("a", [1.0, 5.0])
def test_car_minimum_time_matches_the_phase_plane(a):
    """Example 4.3 / 5.1.4: u1 ∈ [0, 6], u2 ∈ [-0.63, 0.63], |θ''| <= a; T* >= L/6."""
    path = car_path()
    pr = PathProjection(CarFlat(), path, 2, (0, 1))
    sol = MinimumTimeFeedforward(pr, (-a, a), intervals=40, require_consistency="weak").solve()
    exact = _phase_plane_minimum_time(path, 6.0, a)
    assert sol.ocp.success
    assert exact <= sol.duration < 1.01 * exact
    length = np.trapezoid(np.linalg.norm(path.derivatives(np.linspace(-30, 0, 20001), 1)[1]
                                         [:, :2], axis=1), np.linspace(-30, 0, 20001))
    assert sol.duration > length / 6.0
    check = sol.check(100)
    assert check["max_input_violation"] < 1e-12 and check["min_domain_margin"] > 0


def test_car_feedforward_drives_the_simulated_car_along_the_path():
    """The feedforward u(t) applied to the Drake car (5.13) from x0 = Φ(z0) keeps x(t) on
    p(θ(t)), yaw included (the path (5.14) lists arctan ρ')."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, TrajectorySource

    from drake_mpfc.plants.car import Car

    path = car_path()
    pr = PathProjection(CarFlat(), path, 2, (0, 1))
    sol = MinimumTimeFeedforward(pr, (-5.0, 5.0), intervals=30,
                                 require_consistency="weak").solve()
    builder = DiagramBuilder()
    car = builder.AddSystem(Car(x0=sol.evaluate(0.0)[2][0]))
    src = builder.AddSystem(TrajectorySource(sol.input_trajectory(50)))
    builder.Connect(src.get_output_port(), car.get_control_input_port())
    log = LogVectorOutput(car.get_state_output_port(), builder)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.get_mutable_integrator().set_target_accuracy(1e-9)
    sim.AdvanceTo(sol.duration)
    data = log.FindLog(sim.get_context())
    theta = sol.path_state(data.sample_times())[0][:, 0]
    assert np.max(np.abs(data.data().T - path(theta))) < 1e-4


def _toppra_time(gridpoints: int) -> float:
    from pydrake.multibody.optimization import Toppra
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.trajectories import PiecewisePolynomial

    from drake_mpfc.plants.two_link_arm import AddTwoLinkArm

    plant = AddTwoLinkArm(DiagramBuilder()).plant
    path = robot_path()
    theta = np.linspace(*path.domain, 401)
    d = path.derivatives(theta, 1)
    traj = PiecewisePolynomial.CubicHermite(theta, d[0].T, d[1].T)  # q(θ), θ ∈ [-5.3, 0]
    toppra = Toppra(traj, plant, np.linspace(*path.domain, gridpoints + 1))
    toppra.AddJointVelocityLimit(np.full(2, -1.5 * np.pi), np.full(2, 1.5 * np.pi))
    toppra.AddJointTorqueLimit(np.full(2, -4000.0), np.full(2, 4000.0))
    s = toppra.SolvePathParameterization()
    return s.end_time() - s.start_time()


def _robot_minimum_time(N: int):
    pr = PathProjection(TwoLinkArmFlat(), robot_path(), 2)  # θ'' = v: u jumps, like Toppra
    return MinimumTimeFeedforward(pr, (-50.0, 50.0), intervals=N).solve()


def test_robot_minimum_time_agrees_with_toppra_reduced():
    """(4.57) for the robot (|u| <= 4000, |q'| <= 1.5π, |θ''| <= 50 inactive) against Drake's
    Toppra on the URDF plant: both are grids, so they agree closely, not exactly."""
    sol = _robot_minimum_time(40)
    toppra = _toppra_time(400)
    assert sol.ocp.success and np.max(np.abs(sol.v)) < 50.0
    assert abs(sol.duration - toppra) / toppra < 0.015
    check = sol.check(50)
    assert check["max_input_violation"] == 0.0 and check["max_state_violation"] == 0.0


@pytest.mark.slow
def test_robot_minimum_time_agrees_with_toppra():
    sol, toppra = _robot_minimum_time(160), _toppra_time(1600)
    assert abs(sol.duration - toppra) / toppra < 0.004
