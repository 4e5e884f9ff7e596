"""Path followability (Section 4.3): relative degree, decoupling matrices, exact inputs."""

import math

import numpy as np
import pydrake.symbolic as sym
import pytest
from pydrake.symbolic import Variable
from scipy.integrate import solve_ivp

from drake_mpfc.design.followability import (
    ExactPathFollowingInputs,
    SingularDecouplingError,
    augmented_system,
    relative_degree,
    singular_points,
)
from drake_mpfc.design.symbolic_systems import SymbolicPath, SymbolicSystem
from drake_mpfc.plants.ship import ShipModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.thesis.car import car_system
from drake_mpfc.thesis.robot import (
    symbolic_robot_path,
    two_link_arm_path_input,
    two_link_arm_system,
)
from drake_mpfc.thesis.ship import ship_system

SHIP = ShipModel()
ARM = TwoLinkArmModel()


@pytest.fixture(scope="module")
def robot():
    path = symbolic_robot_path()
    aug = augmented_system(two_link_arm_system(ARM), path)
    return path, aug, relative_degree(aug), ExactPathFollowingInputs(aug)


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


# ----------------------------------------------------------------- singular points, bad input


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
    with pytest.raises(TypeError, match="augmented_system needs a SymbolicSystem"):
        augmented_system("ship", SymbolicPath([t], t))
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


# ----------------------------------------------------------------- a chain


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
