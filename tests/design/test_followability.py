"""Path followability (Section 4.3): relative degree, decoupling matrices, exact inputs."""

import math

import numpy as np
import pydrake.symbolic as sym
import pytest
from pydrake.symbolic import Variable
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from drake_mpfc.design.followability import (
    ExactPathFollowingInputs,
    NumpyFunction,
    ShipPathFollowing,
    SingularDecouplingError,
    SymbolicPath,
    SymbolicSystem,
    augmented_system,
    car_system,
    double_integrator_system,
    output_trackable,
    relative_degree,
    ship_system,
    singular_points,
    symbolic_robot_path,
    symbolic_ship_path,
    two_link_arm_path_input,
    two_link_arm_system,
)
from drake_mpfc.paths import robot_path, ship_path
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.ship import ShipModel, ShipParameters
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel

SHIP = ShipModel()
ARM = TwoLinkArmModel()


@pytest.fixture(scope="module")
def ship():
    """The ship analysis: closed form (Section 4.3.2) and the general symbolic one."""
    analysis = ShipPathFollowing()
    aug = augmented_system(ship_system(SHIP), analysis.path)
    return analysis, aug, relative_degree(aug), ExactPathFollowingInputs(aug)


@pytest.fixture(scope="module")
def cycles(ship):
    analysis = ship[0]
    return analysis.limit_cycle(1, num=801), analysis.limit_cycle(-1, num=801)


@pytest.fixture(scope="module")
def robot():
    path = symbolic_robot_path()
    aug = augmented_system(two_link_arm_system(ARM), path)
    return path, aug, relative_degree(aug), ExactPathFollowingInputs(aug)


def random_eta(analysis, n, rng, min_delta=0.2):
    """(θ, x3) with |δ| >= min_delta, so (4.44) and (4.47) are defined."""
    eta = np.stack([rng.uniform(0, 8000, 4 * n), rng.uniform(-np.pi, np.pi, 4 * n)], -1)
    keep = np.abs(analysis.delta(eta[:, 1], eta[:, 0])) >= min_delta
    return eta[keep][:n]


# ----------------------------------------------------------------- symbolic forms, one truth


def test_symbolic_plants_equal_plant_models():
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 3, (100, 4))
    for system, model, u_scale in ((ship_system(SHIP), SHIP, 1.0),
                                   (two_link_arm_system(ARM), ARM, 3000.0)):
        u = u_scale * rng.uniform(-1, 1, (100, model.nu))
        f = system.f_numeric(x, u)
        np.testing.assert_allclose(f, model.f(x, u), rtol=1e-12, atol=1e-12 * np.abs(f).max())
        np.testing.assert_array_equal(system.h_numeric(x), model.h(x))
    car = CarModel()
    u = rng.uniform(car.input_bounds.lower, car.input_bounds.upper, (100, 2))
    np.testing.assert_allclose(car_system(car).f_numeric(x[:, :3], u), car.f(x[:, :3], u),
                               rtol=1e-12, atol=1e-12)


def test_symbolic_paths_equal_paths():
    for sym_path, path in ((symbolic_robot_path(), robot_path()),
                           (symbolic_ship_path(), ship_path())):
        theta = np.linspace(*path.domain, 57)
        np.testing.assert_allclose(sym_path.derivatives(theta, 3), path.derivatives(theta, 3),
                                   rtol=1e-12, atol=1e-12)
    with pytest.raises(TypeError, match="symbolically"):
        from drake_mpfc.paths import car_path  # uses jets.derivative: not symbolic
        SymbolicPath.from_function_path(car_path())


def test_numpy_function_equals_drake_evaluate():
    a, b = Variable("a"), Variable("b")
    exprs = np.array([[sym.sin(a) * b ** 2 - sym.atan2(a, b) / (1 + a * a),
                       sym.sqrt(1 + b * b) * sym.exp(-a) + sym.abs(a - b) + sym.cos(a) ** 3],
                      [sym.tanh(a) * sym.log(2 + b * b), sym.min(a, b) + sym.max(a, 2 * b)]])
    fn = NumpyFunction(exprs, [a, b])
    w = np.random.default_rng(1).normal(size=(3, 5, 2))
    out = fn(w)
    assert out.shape == (3, 5, 2, 2)
    for idx in np.ndindex(3, 5):
        env = {a: w[idx][0], b: w[idx][1]}
        np.testing.assert_allclose(out[idx], sym.Evaluate(exprs, env), rtol=1e-14, atol=1e-14)
    with pytest.raises(ValueError, match="shape"):
        fn(np.zeros(3))
    with pytest.raises(ValueError, match="depends on"):
        NumpyFunction([a + b], [a])


# ----------------------------------------------------------------- robot, Example 4.2


def test_robot_relative_degree_is_2_2_everywhere(robot):
    path, aug, rd, _ = robot
    plant_rd = relative_degree(two_link_arm_system(ARM))
    assert plant_rd.r == (2, 2)
    assert [v.get_name() for v in plant_rd.variables] == ["q2"]
    q = np.random.default_rng(2).uniform(-np.pi, np.pi, (200, 2))
    x = np.concatenate([q, np.zeros_like(q)], -1)
    np.testing.assert_allclose(plant_rd.matrix(x), np.linalg.inv(ARM.mass_matrix(q)),
                               rtol=1e-12, atol=1e-15)
    # Nowhere singular: det A = 1/det B(q) > 0 over a full turn of q2 (A depends on q2 only).
    assert singular_points(plant_rd, {"q2": (-np.pi, np.pi)}, num=721).points.size == 0
    assert np.min(plant_rd.singularity_at(x)) > 0
    # Augmented (4.32): θ''' = v (Assumption 4.3), r~ = (2, 2, 3), A~ = diag(A(x), 1) (4.19).
    assert aug.nz == 3 and aug.theta_output and rd.r == (2, 2, 3)
    chi = np.concatenate([x, np.random.default_rng(3).normal(size=(200, 3))], -1)
    expected = np.zeros((200, 3, 3))
    expected[:, :2, :2] = np.linalg.inv(ARM.mass_matrix(q))
    expected[:, 2, 2] = 1.0
    np.testing.assert_allclose(rd.matrix(chi), expected, rtol=1e-12, atol=1e-15)


def test_robot_general_inputs_equal_4_34(robot):
    path, aug, rd, exact = robot
    rng = np.random.default_rng(4)
    x = rng.uniform(-3, 3, (50, 4))
    z = np.stack([rng.uniform(-5.3, 0, 50), rng.uniform(0, 2, 50), rng.normal(size=50)], -1)
    v = rng.normal(size=(50, 1))
    u, v_out = exact(x, z, v)
    np.testing.assert_array_equal(v_out, v)  # v is free (Theorem 4.1)
    u434 = two_link_arm_path_input(x, z, ARM, path)
    np.testing.assert_allclose(u, u434, rtol=1e-10, atol=1e-9)
    # u_P makes e'' = 0: q'' = p'' θ'^2 + p' θ''.
    d = path.derivatives(z[:, 0], 2)
    qdd = ARM.f(x, u)[:, 2:]
    np.testing.assert_allclose(qdd, d[2] * z[:, 1:2] ** 2 + d[1] * z[:, 2:3], atol=1e-10)


def simulate_robot(exact, path, timing, z0, gains_system=None, t_max=30.0):
    """Robot (ARM.f) + θ''' = v under the exact inputs, from x on the path with x2 = p'θ'."""
    d = path.derivatives(z0[0], 1)
    x0 = np.r_[d[0], d[1] * z0[1]]

    def rhs(t, w):
        x, z = w[:4], w[4:]
        v = timing(t, z)
        u, _ = exact(x, z, v)
        return np.r_[ARM.f(x, u), z[1], z[2], v]

    def end(t, w):
        return w[4]

    end.terminal = True
    sol = solve_ivp(rhs, (0.0, t_max), np.r_[x0, z0], method="DOP853", rtol=1e-11, atol=1e-12,
                    events=end, dense_output=True)
    t = np.linspace(0.0, sol.t[-1], 1500)
    w = sol.sol(t)
    return t, w[:4].T, w[4:].T


@pytest.mark.parametrize("timing", [
    lambda t, z: 0.0,                                  # θ' constant
    lambda t, z: 2.0 * np.sin(3.0 * t),                # oscillating jerk
    lambda t, z: -4.0 * z[2] - 4.0 * (z[1] - 1.5),      # speed up to θ' = 1.5
], ids=["constant-speed", "sine-jerk", "speed-up"])
def test_robot_exact_feedback_keeps_the_path(robot, timing):
    path, aug, rd, exact = robot
    t, x, z = simulate_robot(exact, path, timing, np.array([-5.3, 0.8, 0.0]))
    e = x[:, :2] - path(z[:, 0])
    assert abs(z[-1, 0]) < 1e-9, "the whole path θ ∈ [-5.3, 0] is traversed"
    assert np.min(z[:, 1]) > 0
    assert np.max(np.abs(e)) < 1e-8
    # and the joints do move along the path: the path is not followed by standing still.
    assert np.ptp(x[:, 1]) > 5.0


def test_robot_transverse_gains_give_linear_error_dynamics(robot):
    """With gains (1, 2): e'' + 2 e' + e = 0, so e(t) = e0 (1 + t) exp(-t) from e'(0) = 0."""
    path, aug, rd, _ = robot
    exact = ExactPathFollowingInputs(aug, gains=[(1.0, 2.0), (1.0, 2.0)])
    z0 = np.array([-5.3, 0.5, 0.0])
    d = path.derivatives(z0[0], 1)
    e0 = np.array([0.05, -0.03])
    x0 = np.r_[d[0] + e0, d[1] * z0[1]]

    def rhs(t, w):
        u, _ = exact(w[:4], w[4:], 0.0)
        return np.r_[ARM.f(w[:4], u), w[5], w[6], 0.0]

    sol = solve_ivp(rhs, (0.0, 5.0), np.r_[x0, z0], method="DOP853", rtol=1e-11, atol=1e-12,
                    t_eval=np.linspace(0, 5, 51))
    e = sol.y[:2].T - path(sol.y[4])
    np.testing.assert_allclose(e, e0 * ((1 + sol.t) * np.exp(-sol.t))[:, None], atol=1e-8)


# ----------------------------------------------------------------- ship, Section 4.3.2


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


def test_singular_decoupling_is_reported_with_its_location(ship):
    analysis, aug, rd, exact = ship
    theta = 1000.0
    x3 = float(analysis.tangent_angle(theta)) + np.pi / 2          # δ = 0
    x = np.array([theta, 0.0, x3, 0.0])
    z = np.array([theta, 5.0])
    with pytest.raises(SingularDecouplingError, match=r"x3 = 1\.\d+, theta = 1000"):
        relative_degree(aug, at=aug.state(x, z))
    with pytest.raises(SingularDecouplingError, match="theta = 1000"):
        exact(x, z)
    with pytest.raises(SingularDecouplingError, match="theta = 1000"):
        analysis.exact_inputs(np.array([theta, x3]))
    with pytest.raises(SingularDecouplingError, match="δ = 0"):
        analysis.simulate_zero_dynamics([theta, x3], 10.0)
    # A point near, not on, the singular set is fine.
    relative_degree(aug, at=aug.state(x + [0, 0, 1e-3, 0], z))
    # The car with its flat output has r = (1, 1) but a decoupling matrix singular everywhere.
    car_rd = relative_degree(car_system())
    assert car_rd.r == (1, 1) and car_rd.identically_singular
    with pytest.raises(SingularDecouplingError, match="x3 = 0.3"):
        car_rd.check_regular([0.0, 0.0, 0.3], input=[1.0, 0.1])


def test_bad_dimensions_are_refused(ship, robot):
    analysis, aug, rd, exact = ship
    x = [Variable("x1"), Variable("x2")]
    u = [Variable("u")]
    with pytest.raises(ValueError, match="entries for 2 states"):
        SymbolicSystem([x[1]], [x[0]], x, u)
    with pytest.raises(ValueError, match="depends on"):
        SymbolicSystem([x[1], u[0]], [x[0] + u[0]], x, u)
    with pytest.raises(ValueError, match="repeated"):
        SymbolicSystem([x[1], u[0]], [x[0]], [x[0], x[0]], u)
    with pytest.raises(TypeError, match="Variable"):
        SymbolicSystem([x[1], u[0]], [x[0]], ["x1", "x2"], u)
    with pytest.raises(ValueError, match="dimension"):
        t = Variable("t")
        augmented_system(ship_system(), SymbolicPath([t], t))
    with pytest.raises(ValueError, match="shape"):
        rd.matrix(np.zeros(5))
    with pytest.raises(ValueError, match=r"x must have shape \(\.\.\., 4\)"):
        exact(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="do not give it"):
        exact(np.zeros(4), np.zeros(2), v=0.0)
    with pytest.raises(ValueError, match="give v"):
        robot[3](np.zeros(4), np.zeros(3))
    with pytest.raises(ValueError, match="gains"):
        ExactPathFollowingInputs(aug, gains=[(1.0,), (1.0, 2.0)])
    with pytest.raises(ValueError, match="no relative degree"):
        a = Variable("a")
        relative_degree(SymbolicSystem([a * 0.0, u[0]], [x[0]], [x[0], a], u))
    with pytest.raises(ValueError, match="give them"):
        singular_points(rd, {"x3": (0, 1)})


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


# ----------------------------------------------------------------- Example 3.1, Remark 3.1


def test_output_trackability_example_3_1():
    system = double_integrator_system()
    t = Variable("t")
    ramp = SymbolicPath([t], t)
    report = output_trackable(system, ramp, 1.0, [1.0, 0.0])
    assert not report and report.relative_degree == (2,)
    assert report.mismatches == ((0, 1, 0.0, 1.0),)
    assert "y1' = 0 ≠ y_r1' = 1" in report.message
    report = output_trackable(system, ramp, 1.0, [1.0, 1.0])
    assert report and report.input == pytest.approx([0.0])
    parabola = SymbolicPath([t * t], t)                       # y_r'' = 2 needs u = 2
    report = output_trackable(system, parabola, 1.0, [1.0, 2.0])
    assert report and report.input == pytest.approx([2.0])
    assert not output_trackable(system, ramp, 1.0, [0.5, 1.0])      # y ≠ y_r


def test_output_trackability_with_an_input_nonlinearity():
    """x' = u + u^3, y = x, y_r = 2t: u + u^3 = 2 has the root u = 1 (Newton's method)."""
    x, u, t = Variable("x"), Variable("u"), Variable("t")
    system = SymbolicSystem([u + u ** 3], [x], [x], [u])
    report = output_trackable(system, SymbolicPath([2 * t], t), 0.0, [0.0])
    assert report and report.input == pytest.approx([1.0], abs=1e-10)


def test_relative_degree_of_a_chain():
    """x1' = x2, x2' = x3, x3' = sin(x1) + (2 + cos x2) u: r = 3, A = 2 + cos x2 > 0."""
    x = [Variable(f"x{i}") for i in (1, 2, 3)]
    u = Variable("u")
    system = SymbolicSystem([x[1], x[2], sym.sin(x[0]) + (2 + sym.cos(x[1])) * u], [x[0]], x,
                            [u])
    rd = relative_degree(system)
    assert rd.r == (3,) and [v.get_name() for v in rd.variables] == ["x2"]
    w = np.random.default_rng(9).normal(size=(20, 3))
    np.testing.assert_allclose(rd.matrix(w)[:, 0, 0], 2 + np.cos(w[:, 1]))
    assert math.isclose(float(rd.regularity([0.0, 0.0, 0.0])), 1.0)
