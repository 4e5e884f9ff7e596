"""The ship of Section 4.3.2 in closed form: (4.39)-(4.47), the zero dynamics, Figs. 4.3, 4.4.

The closed forms are checked against the general symbolic analysis of the augmented ship
(4.37) (`drake_mpfc.design`) and against simulations of `ShipModel`.
"""

import numpy as np
import pytest
from pydrake.symbolic import Variable
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from drake_mpfc.design.followability import (
    relative_degree,
    singular_points,
)
from drake_mpfc.plants.ship import ShipModel, ShipParameters
from drake_mpfc.thesis.robot import symbolic_robot_path
from drake_mpfc.thesis.ship import ShipPathFollowing, ship_system, symbolic_ship_path

SHIP = ShipModel()


@pytest.fixture(scope="module")
def cycles(ship):
    analysis = ship[0]
    return analysis.limit_cycle(1, num=801), analysis.limit_cycle(-1, num=801)


def random_eta(analysis, n, rng, min_delta=0.2):
    """(θ, x3) with |δ| >= min_delta, so (4.44) and (4.47) are defined."""
    eta = np.stack([rng.uniform(0, 8000, 4 * n), rng.uniform(-np.pi, np.pi, 4 * n)], -1)
    keep = np.abs(analysis.delta(eta[:, 1], eta[:, 0])) >= min_delta
    return eta[keep][:n]


def test_ship_decoupling_matrix_is_4_39(ship):
    analysis, aug, rd, _ = ship
    assert relative_degree(ship_system(SHIP)).r == (2, 2)
    assert aug.nz == 2 and not aug.theta_output and rd.r == (2, 2)   # (4.37), θ'' = v
    assert sorted(v.get_name() for v in rd.variables) == ["theta", "x3"]
    rng = np.random.default_rng(5)
    x = rng.uniform(-1e3, 1e3, (100, 4))
    z = rng.uniform(0, 8000, (100, 2))
    chi = aug.state(x, z)
    np.testing.assert_allclose(rd.matrix(chi), analysis.decoupling_matrix(x[:, 2], z[:, 0]),
                               rtol=1e-13, atol=1e-15)
    p = SHIP.params
    assert analysis.gamma == pytest.approx(p.L * p.w * p.K / p.tau)
    # det A = γ δ (4.40): the singularity function vanishes exactly where δ does.
    np.testing.assert_allclose(rd.singularity_at(chi),
                               analysis.gamma * analysis.delta(x[:, 2], z[:, 0]), rtol=1e-12)


def test_ship_singular_set_is_delta_zero(ship):
    analysis, aug, rd, _ = ship
    found = singular_points(rd, {"x3": (-np.pi, np.pi), "theta": (0.0, 4000.0)}, num=41)
    assert found.names == ("x3", "theta") and not found.everywhere
    x3, theta = found.points.T
    assert len(theta) > 80
    assert np.max(np.abs(analysis.delta(x3, theta))) < 1e-10
    # δ = |p'| cos(x3 - φ(θ)): the singular headings are φ ± π/2, across the path.
    off = np.mod(x3 - analysis.tangent_angle(theta), 2 * np.pi)
    assert np.all(np.minimum(np.abs(off - np.pi / 2), np.abs(off - 3 * np.pi / 2)) < 1e-9)
    # on every θ grid line both singular headings are found
    for th in np.linspace(0.0, 4000.0, 41)[::8]:
        assert np.sum(np.isclose(theta, th)) == 2


def test_ship_inverse_map_4_44(ship):
    analysis, aug, rd, _ = ship
    rng = np.random.default_rng(6)
    x = np.stack([rng.uniform(0, 8000, 300), rng.uniform(-1e3, 1e3, 300),
                  rng.uniform(-np.pi, np.pi, 300), rng.uniform(-0.05, 0.05, 300)], -1)
    z = np.stack([rng.uniform(0, 8000, 300), rng.uniform(0, 10, 300)], -1)
    keep = np.abs(analysis.delta(x[:, 2], z[:, 0])) > 0.05
    x, z = x[keep], z[keep]
    xi, eta = analysis.transverse_coordinates(x, z)
    # ξ = (e1, e1', e2, e2') (4.41) are the Lie derivatives of (4.20a)
    np.testing.assert_allclose(xi, rd.transverse_coordinates(aug.state(x, z)),
                               rtol=1e-12, atol=1e-9)
    x_back, z_back = analysis.inverse(xi, eta)
    np.testing.assert_allclose(x_back, x, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(z_back, z, rtol=1e-10, atol=1e-9)
    # (4.45a): η' = (θ', x3') = (z2, x4)
    np.testing.assert_allclose(analysis.internal_dynamics(xi, eta), np.stack([z[:, 1], x[:, 3]],
                                                                             -1), atol=1e-9)


def test_ship_zero_dynamics_are_4_7(ship):
    analysis = ship[0]
    eta = random_eta(analysis, 200, np.random.default_rng(7))
    p = SHIP.params
    d1 = analysis.path.derivatives(eta[:, 0], 1)[1]
    c, s = np.cos(eta[:, 1]), np.sin(eta[:, 1])
    den = c * d1[:, 0] + s * d1[:, 1]
    theta_dot = p.w / den                                              # (4.7a)
    x3_dot = (c * d1[:, 1] - s * d1[:, 0]) / (p.L * den)               # (4.7b)
    np.testing.assert_allclose(analysis.zero_dynamics(eta), np.stack([theta_dot, x3_dot], -1),
                               rtol=1e-12)


def test_ship_inputs_4_47_equal_general_4_29(ship):
    analysis, aug, rd, exact = ship
    rng = np.random.default_rng(8)
    eta = random_eta(analysis, 200, rng)
    x, z = analysis.inverse(np.zeros((len(eta), 4)), eta)        # on the manifold, ξ = 0
    u_P, v_P = analysis.exact_inputs(eta)
    u, v = exact(x, z)
    np.testing.assert_allclose(u[:, 0], u_P, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(v[:, 0], v_P, rtol=1e-9, atol=1e-12)
    # Off the manifold too: both give ξ2' = ξ4' = 0, i.e. e'' = 0.
    xi = rng.normal(scale=[1.0, 0.1, 1.0, 0.1], size=(len(eta), 4))
    x, z = analysis.inverse(xi, eta)
    u_s, v_s = analysis.inputs(xi, eta)
    u, v = exact(x, z)
    np.testing.assert_allclose(u[:, 0], u_s, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(v[:, 0], v_s, rtol=1e-8, atol=1e-10)
    e_ddot = rd.highest_derivatives(aug.state(x, z), np.concatenate([u, v], -1))
    assert np.max(np.abs(e_ddot)) < 1e-9


def test_ship_exact_inputs_keep_the_error_zero(ship, cycles):
    """ShipModel.f under (u_P, v_P) from a point of the zero-path-error manifold, 2000 s."""
    analysis, aug, rd, exact = ship
    x0, z0 = analysis.inverse(np.zeros(4), cycles[0][0])

    def rhs(t, w):
        u, v = exact(w[:4], w[4:])
        return np.r_[SHIP.f(w[:4], u), w[5], v]

    sol = solve_ivp(rhs, (0.0, 2000.0), np.r_[x0, z0], method="DOP853", rtol=1e-10, atol=1e-10,
                    t_eval=np.linspace(0.0, 2000.0, 2001))
    assert sol.success
    e = sol.y[:2].T - analysis.path(sol.y[4])
    assert np.max(np.abs(e)) < 1e-6
    assert np.all(np.diff(sol.y[4]) > 0) and sol.y[4, -1] > 1e4        # forward, ≈ 7 m/s
    u = np.array([exact(w[:4], w[4:])[0][0] for w in sol.y.T[::20]])
    assert np.max(np.abs(u)) < SHIP.params.u_max                        # admissible rudder


def test_ship_zero_dynamics_converge_to_the_forward_and_backward_cycles(ship, cycles):
    analysis = ship[0]
    forward, backward = cycles
    P = analysis.period
    # periodic orbits: forward with δ > 0 near the path's heading, backward with δ < 0
    assert forward[-1, 0] - forward[0, 0] == pytest.approx(P)
    assert backward[-1, 0] - backward[0, 0] == pytest.approx(P)    # θ ascending in both
    assert abs(forward[-1, 1] - forward[0, 1]) < 1e-8
    assert abs(backward[-1, 1] - backward[0, 1]) < 1e-8
    assert np.min(analysis.delta(forward[:, 1], forward[:, 0])) > 0.9
    assert np.max(analysis.delta(backward[:, 1], backward[:, 0])) < -0.9

    def on_cycle(cycle, eta, direction):
        th = np.mod(eta[:, 0], P) + (0.0 if direction == 1 else -P)
        return CubicSpline(cycle[:, 0], cycle[:, 1])(th) - eta[:, 1]

    phi0 = float(analysis.tangent_angle(2000.0))
    for offset, direction in ((1.3, 1), (-1.3, 1), (0.4, 1), (1.9, -1), (2.6, -1), (-2.0, -1)):
        eta0 = [2000.0, phi0 + offset]
        assert np.sign(analysis.delta(eta0[1], eta0[0])) == direction
        t, eta = analysis.simulate_zero_dynamics(eta0, 600.0, num=61)
        assert np.all(np.sign(np.diff(eta[:, 0])) == direction)       # θ' = w/δ keeps its sign
        gap = on_cycle(forward if direction == 1 else backward, eta, direction)
        gap = np.mod(gap + np.pi, 2 * np.pi) - np.pi
        assert abs(gap[0]) > 0.3 and np.all(np.abs(gap[t > 300]) < 1e-7)


def test_fig_4_4_data_is_consistent(ship):
    analysis = ship[0]
    nom = analysis.nominal_solution(t_final=600.0, num=6001)
    assert np.min(nom.delta) > 0.9 and np.all(np.diff(nom.eta[:, 0]) > 0)
    p = SHIP.params
    # θ' = w/δ, v_P = θ'' and the rudder u_P = (τ x4' + x4)/K with x4 = x3' (4.6).
    dt = nom.t[1] - nom.t[0]
    np.testing.assert_allclose(nom.theta_dot, p.w / nom.delta, rtol=1e-12)
    np.testing.assert_allclose(np.gradient(nom.theta_dot, dt)[2:-2], nom.v[2:-2], atol=1e-6)
    x4 = analysis.zero_dynamics(nom.eta)[:, 1]
    u_from_x4 = (p.tau * np.gradient(x4, dt) + x4) / p.K
    np.testing.assert_allclose(u_from_x4[2:-2], nom.u[2:-2], atol=1e-5)
    assert 0.5 < np.max(np.abs(nom.u)) < p.u_max


def test_fig_4_3_data(ship):
    analysis = ship[0]
    pp = analysis.phase_portrait(grid=(21, 17), t_final=400.0,
                                 starts=[(4000.0, 0.5), (4000.0, 3.5)])
    assert pp.field.shape == (17, 21, 2) and pp.delta.shape == (17, 21)
    assert np.all(np.sign(pp.field[..., 0]) == np.sign(pp.delta))      # θ' = w/δ
    for curve in pp.singular_curves:
        assert np.max(np.abs(analysis.delta(curve[:, 1], curve[:, 0]))) < 1e-9
    assert len(pp.singular_curves) >= 2
    assert np.min(analysis.delta(pp.forward_cycle[:, 1], pp.forward_cycle[:, 0])) > 0
    assert np.max(analysis.delta(pp.backward_cycle[:, 1], pp.backward_cycle[:, 0])) < 0
    (t1, eta1, s1), (t2, eta2, s2) = pp.trajectories
    assert (s1, s2) == (1, -1)
    assert eta1[-1, 0] > eta1[0, 0] and eta2[-1, 0] < eta2[0, 0]


def test_ship_parameters_enter_the_analysis():
    slow = ShipPathFollowing(ShipParameters(w=5.0))
    eta = np.array([[100.0, 0.8]])
    fast = ShipPathFollowing()
    np.testing.assert_allclose(slow.zero_dynamics(eta)[:, 0], 0.5 * fast.zero_dynamics(eta)[:, 0])
    with pytest.raises(ValueError, match="period"):
        ShipPathFollowing(path=symbolic_ship_path()).limit_cycle()
    with pytest.raises(ValueError, match="dim 2"):
        ShipPathFollowing(path=symbolic_robot_path().at(Variable("s")))
    with pytest.raises(TypeError, match="ShipParameters"):
        ShipPathFollowing(params=SHIP)
