"""Terminal region of the 2-DoF robot (Appendix F, (5.25)): numbers, bounds, invariance."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from drake_mpfc.design.path_parameter_region import path_parameter_gain, path_parameter_region
from drake_mpfc.design.robot_bounds import level_set_radius
from drake_mpfc.design.terminal_regions import transversal_chain, transversal_lqr
from drake_mpfc.paths import FunctionPath
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.ship import ShipModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel, TwoLinkArmParams
from drake_mpfc.thesis.car import car_path
from drake_mpfc.thesis.robot import robot_path, robot_terminal_region

# Table 5.1 rounds g2 = m2 l2 g = 245.25 to 245.3; the region uses the table's 245.3
# (TwoLinkArmParams' default), which moves g_bar by 0.06 N m.
MODEL = TwoLinkArmModel()
PATH = robot_path()

# (5.25)/(F.10) as printed, two to three digits (docs/thesis_examples.md, "Robot").
P_THESIS = np.array([[1.73, 0, 1, 0], [0, 1.73, 0, 1], [1, 0, 1.73, 0], [0, 1, 0, 1.73]])
K_THESIS = np.array([[1, 0, 1.73, 0], [0, 1, 0, 1.73]])  # printed without the minus sign
K_ETA_THESIS = (-0.1, -1.33)
NORMAL_THESIS = (-0.78, -0.63)
C_THESIS = 1.59


@pytest.fixture(scope="module")
def region():
    return robot_terminal_region(MODEL, PATH)


# ------------------------------------------------------------------- Step 3: LQR


def test_lqr_reproduces_thesis_and_solves_riccati():
    K, P = transversal_lqr(2)
    A, B = transversal_chain(2)
    residual = A.T @ P + P @ A - P @ B @ B.T @ P + np.eye(4)
    assert np.abs(residual).max() < 1e-12
    np.testing.assert_allclose(P, P_THESIS, atol=0.005)  # 1.73 = sqrt(3) rounded
    np.testing.assert_allclose(K, -K_THESIS, atol=0.005)  # w = K_xi xi must stabilise
    assert np.linalg.eigvals(A + B @ K).real.max() < 0
    # V = xi^T P xi decreases along xi' = (A + B K) xi: (A+BK)^T P + P (A+BK) = -(Q + K^T K).
    Acl = A + B @ K
    np.testing.assert_allclose(Acl.T @ P + P @ Acl, -(np.eye(4) + K.T @ K), atol=1e-12)


# -------------------------------------------------------------- Step 2: E_z (F.3), (F.4)


def test_path_parameter_gain_and_cone_reproduce_thesis():
    k = path_parameter_gain(-5.3, 0.4, k1=-0.1)
    assert k[1] == pytest.approx(-1.325)  # the (F.3) limit, printed as -1.33
    np.testing.assert_allclose(k, K_ETA_THESIS, atol=0.0051)
    zr = path_parameter_region(k, PATH.domain, 0.4)
    # the printed normal is that of k2 = -1.325: -1.33 would give (-0.781, -0.625)
    np.testing.assert_allclose(zr.normal, NORMAL_THESIS, atol=0.005)
    rounded = path_parameter_region(K_ETA_THESIS, PATH.domain, 0.4).normal
    assert abs(rounded[1] - NORMAL_THESIS[1]) > 0.005
    # n1 is normal to the fast eigenvector (1, lambda_f) of A_eta + B_eta K_eta.
    Acl = np.array([[0.0, 1.0], k])
    lam, vec = np.linalg.eig(Acl)
    fast = vec[:, np.argmin(lam.real)].real
    assert abs(zr.normal @ fast) < 1e-12
    np.testing.assert_allclose(np.sort(lam.real), zr.eigenvalues, atol=1e-12)
    # E_z = {z1 in [-5.3, 0], z2 in [0, 0.4], n1 z >= 0} (5.25b).
    assert zr.contains([[-5.3, 0.0], [-5.3, 0.4], [-0.33, 0.4], [0.0, 0.0], [-1, 0.2]]).all()
    assert not zr.contains([[-5.31, 0.1], [-1.0, -0.01], [-1.0, 0.41], [-0.2, 0.4],
                            [0.01, 0.0]]).any()


@pytest.mark.parametrize("k_eta", [(-0.1, -1.325), K_ETA_THESIS, (-0.3, -5.0)])
def test_path_parameter_cone_is_invariant(k_eta):
    """On every face of E_z the closed-loop field A_cl eta does not point outwards."""
    zr = path_parameter_region(k_eta, PATH.domain, 0.4)
    Acl = np.array([[0.0, 1.0], k_eta])
    verts = zr.vertices
    edges = np.concatenate([verts, verts[:1]])
    s = np.linspace(0.0, 1.0, 201)[:, None]
    for a, b in zip(edges[:-1], edges[1:]):
        pts = a + s * (b - a)
        active = np.abs(pts @ zr.A.T - zr.b) < 1e-9
        flow = (pts @ Acl.T) @ zr.A.T
        assert (flow[active] <= 1e-12).all()
    # theta -> 0 with theta' >= 0: eigenvalues real and negative, and z(t) from a corner
    t = np.linspace(0.0, 12.0 / abs(zr.eigenvalues[1]), 2001)
    z = np.einsum("tij,j->ti", expm(Acl[None] * t[:, None, None]), verts[0])
    assert (z[:, 1] >= -1e-12).all() and abs(z[-1, 0]) < 1e-3 * abs(verts[0, 0])


@pytest.mark.parametrize("k_eta, match", [((0.1, -1.33), "k1, k2 < 0"),
                                          ((-0.5, -1.0), "real poles"),
                                          ((-0.1, -1.2), "k2 <= ")])
def test_gains_violating_f3_are_refused(k_eta, match):
    with pytest.raises(ValueError, match=match):
        path_parameter_region(k_eta, PATH.domain, 0.4)


# ---------------------------------------------------------- bounds against closed forms


def test_bounds_equal_closed_forms(region):
    p = MODEL.params
    b = region.bounds
    assert b.torque_limit == 4000.0 and b.joint_speed_limit == pytest.approx(1.5 * math.pi)
    # lambda_max(B) is convex in cos q2 (B affine in it): the maximum sits at cos q2 = +-1.
    B_ends = [np.linalg.eigvalsh(MODEL.mass_matrix([0.0, q2]))[-1] for q2 in (0.0, math.pi)]
    assert b.B_bar == pytest.approx(max(B_ends), rel=1e-10)
    # ||g||^2 is convex in (cos q1, cos(q1 + q2)), which range over [-1, 1]^2 independently.
    assert b.g_bar == pytest.approx(math.hypot(p.g1 + p.g2, p.g2), rel=1e-10)
    # ||C(q, q')|| = |c1 sin q2| ||[[b, a+b], [-a, 0]]|| with (a, b) on the circle of q'_bar.
    phi = np.linspace(0.0, 2.0 * math.pi, 200001)
    a, bb = np.cos(phi), np.sin(phi)
    M = np.stack([np.stack([bb, a + bb], -1), np.stack([-a, 0 * a], -1)], -2)
    c_unit = np.linalg.svd(M, compute_uv=False)[:, 0].max()
    assert b.C_bar == pytest.approx(abs(p.c1) * c_unit * b.joint_speed_limit, rel=1e-8)
    # max ||p'|| = sqrt(10) at 0.6 (theta - pi/3) = -pi/2, where theta' = 0.4 is in E_z.
    assert b.p_dot_bar == pytest.approx(0.4 * math.sqrt(10.0), rel=1e-10)
    # p'' on a dense independent grid of E_z: below p_ddot_bar and close to it.
    zr = region.z_region
    th = np.linspace(-5.3, 0.0, 1501)[:, None]
    thd = zr.eta2_max(th) * np.linspace(0.0, 1.0, 301)[None, :]
    d = PATH.derivatives(th[:, 0], 2)
    v = region.K_eta[0] * th + region.K_eta[1] * thd
    pdd = d[2][:, None] * thd[..., None] ** 2 + d[1][:, None] * v[..., None]
    pdd = np.linalg.norm(pdd, axis=-1)
    assert pdd.max() <= b.p_ddot_bar * (1 + 1e-12)
    assert pdd.max() >= b.p_ddot_bar * (1 - 1e-3)
    # the thesis's p'' estimate uses |k1 theta0 + k2 theta'_max| (0 for k2 = -1.325)
    k1, k2 = region.K_eta
    estimate = 1.8 * 0.16 + math.sqrt(10) * abs(k1 * -5.3 + k2 * 0.4)
    assert b.thesis_p_ddot_estimate == pytest.approx(estimate, rel=1e-6)
    assert b.thesis_p_ddot_estimate < b.p_ddot_bar


def test_level_from_f9(region):
    b = region.bounds
    # (F.8): radius = (u - C q' - g - B p'') / (B ||K||), ||K_xi|| = 2.
    radius = (4000.0 - b.C_bar * b.joint_speed_limit - b.g_bar - b.B_bar * b.p_ddot_bar) / (
        2.0 * b.B_bar)
    assert b.error_radius == pytest.approx(radius, rel=1e-12)
    # (F.9b) binds: c = radius sqrt(lambda_min P) = radius sqrt(sqrt3 - 1); (F.9c) holds.
    assert region.c == pytest.approx(radius * math.sqrt(math.sqrt(3.0) - 1.0), rel=1e-12)
    L = np.linalg.cholesky(region.P_xi)
    dirs = np.random.default_rng(1).normal(size=(20000, 4))
    xi = region.c * np.linalg.solve(L.T, (dirs / np.linalg.norm(dirs, axis=1)[:, None]).T).T
    assert np.linalg.norm(xi, axis=1).max() <= radius * (1 + 1e-12)
    assert np.linalg.norm(xi[:, 2:], axis=1).max() <= b.joint_speed_limit - b.p_dot_bar
    # the thesis's c = 1.59 (c^2 = 2.53) is smaller: its region lies inside this one.
    assert C_THESIS < region.c
    thesis = region.with_radius(C_THESIS)
    assert thesis.c == C_THESIS and thesis.c_max == region.c
    with pytest.raises(ValueError, match="c_max"):
        region.with_radius(region.c * 1.01)
    assert level_set_radius(region.P_xi, b) == pytest.approx(region.c)


# ------------------------------------------------------------------- terminal laws


def test_terminal_control_is_the_computed_torque(region):
    rng = np.random.default_rng(2)
    z = np.column_stack([rng.uniform(-5.0, -1.0, 7), rng.uniform(0.0, 0.3, 7)])
    x = rng.normal(size=(7, 4))
    u, v = region.terminal_control(x, z)
    xi = region.transversal_state(x, z)
    d = PATH.derivatives(z[:, 0], 2)
    w = xi @ region.K_xi.T + d[2] * z[:, 1:] ** 2 + d[1] * v
    np.testing.assert_allclose(u, MODEL.inverse_dynamics(x[:, :2], x[:, 2:], w), rtol=1e-12)
    np.testing.assert_allclose(v[:, 0], z @ region.K_eta, rtol=1e-12)
    # transversal Jacobian against central differences
    J = region.transversal_jacobian(x[0], z[0])
    y, h = np.r_[x[0], z[0]], 1e-6
    fd = np.column_stack([(region.transversal_state((y + h * e)[:4], (y + h * e)[4:])
                           - region.transversal_state((y - h * e)[:4], (y - h * e)[4:])) / (2 * h)
                          for e in np.eye(6)])
    np.testing.assert_allclose(J, fd, atol=1e-7)


def _samples(region, count, rng):
    """States of E: z at corners, on faces and inside E_z; xi on the ellipsoid and inside."""
    zr = region.z_region
    verts = zr.vertices
    faces = [verts[i] + rng.uniform(size=(3, 1)) * (verts[(i + 1) % len(verts)] - verts[i])
             for i in range(len(verts))]
    inside = np.column_stack([rng.uniform(zr.theta0, 0.0, 400), rng.uniform(0, 0.4, 400)])
    inside = inside[zr.contains(inside)]
    z = np.concatenate([verts, *faces, inside])[:count]
    dirs = rng.normal(size=(len(z), 4))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    # worst directions of (F.9b)/(F.9c) first: the eigenvectors of the ellipsoid
    w, V = np.linalg.eigh(np.linalg.inv(region.P_xi))
    dirs[: min(4, len(z))] = (V.T @ np.linalg.cholesky(region.P_xi))[: min(4, len(z))]
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    scale = np.where(np.arange(len(z)) % 3 == 2, rng.uniform(0, 1, len(z)), 1.0)
    xi = region.c * scale[:, None] * np.linalg.solve(np.linalg.cholesky(region.P_xi).T,
                                                     dirs.T).T
    d = PATH.derivatives(z[:, 0], 1)
    x = np.concatenate([d[0] + xi[:, :2], d[1] * z[:, 1:] + xi[:, 2:]], axis=1)
    return x, z, xi


def _simulate(region, x, z, duration, dt):
    """RK4 of the robot (5.21a) and theta'' = v under (F.6), (F.3); records the checks."""
    model = region.model

    def rhs(x, z):
        u, v = region.terminal_control(x, z)
        return model.f(x, u), np.concatenate([z[:, 1:], v], axis=1), u, v

    worst = dict(V=0.0, z=-np.inf, u=0.0, qd=0.0, v=0.0, theta_dot=np.inf, theta_step=np.inf,
                 V_increase=-np.inf)
    c2 = region.c ** 2
    zr = region.z_region
    V_prev = region.level(x, z)
    for _ in range(int(round(duration / dt))):
        k1x, k1z, u, v = rhs(x, z)
        k2x, k2z, *_ = rhs(x + 0.5 * dt * k1x, z + 0.5 * dt * k1z)
        k3x, k3z, *_ = rhs(x + 0.5 * dt * k2x, z + 0.5 * dt * k2z)
        k4x, k4z, *_ = rhs(x + dt * k3x, z + dt * k3z)
        theta_old = z[:, 0]
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        z = z + dt / 6 * (k1z + 2 * k2z + 2 * k3z + k4z)
        V = region.level(x, z)
        worst["V"] = max(worst["V"], V.max() / c2)
        worst["V_increase"] = max(worst["V_increase"], ((V - V_prev) / c2).max())
        worst["z"] = max(worst["z"], (z @ zr.A.T - zr.b).max())
        worst["u"] = max(worst["u"], np.abs(u).max())
        worst["qd"] = max(worst["qd"], np.abs(x[:, 2:]).max())
        worst["v"] = max(worst["v"], np.abs(v).max())
        worst["theta_dot"] = min(worst["theta_dot"], z[:, 1].min())
        worst["theta_step"] = min(worst["theta_step"], (z[:, 0] - theta_old).min())
        V_prev = V
    return x, z, worst


def _check_invariance(region, count, duration, dt, seed):
    x0, z0, xi0 = _samples(region, count, np.random.default_rng(seed))
    assert region.contains(x0, z0, tol=1e-9).all()
    x, z, worst = _simulate(region, x0.copy(), z0.copy(), duration, dt)
    assert worst["V"] <= 1.0 + 1e-8  # xi stays in the ellipsoid
    assert worst["V_increase"] <= 1e-10  # and V decreases (F.5)
    assert worst["z"] <= 1e-9  # z stays in E_z
    assert worst["u"] <= region.bounds.torque_limit  # |u| <= 4000
    assert worst["qd"] <= region.bounds.joint_speed_limit  # |q'| <= 1.5 pi
    assert worst["v"] <= 50.0
    assert worst["theta_dot"] >= -1e-12 and worst["theta_step"] >= -1e-12
    # exact linearisation: xi and z follow the linear closed loops of (F.2a)
    A, B = transversal_chain(2)
    Aeta = np.array([[0.0, 1.0], region.K_eta])
    np.testing.assert_allclose(region.transversal_state(x, z),
                               xi0 @ expm((A + B @ region.K_xi) * duration).T, atol=1e-7)
    np.testing.assert_allclose(z, z0 @ expm(Aeta * duration).T, atol=1e-9)
    return x, z, worst


def test_region_is_positively_invariant_under_terminal_laws(region):
    _check_invariance(region, count=50, duration=4.0, dt=2e-3, seed=3)


@pytest.mark.slow
def test_terminal_laws_bring_theta_to_the_path_end(region):
    x, z, _ = _check_invariance(region, count=50, duration=60.0, dt=5e-3, seed=4)
    assert np.abs(z[:, 0]).max() < 0.05 and np.abs(region.transversal_state(x, z)).max() < 1e-6


def test_other_fully_actuated_arm():
    """The construction is not tied to Table 5.1: a lighter arm, a shorter path."""
    params = TwoLinkArmParams(b1=100.0, b2=20.0, b3=10.0, b4=10.0, b5=50.0, c1=-10.0,
                              g1=300.0, g2=100.0, torque_limit=1500.0, joint_speed_limit=4.0)
    path = FunctionPath(lambda th: (0.5 * th, 1.0 + np.sin(th)), (-3.0, 0.0), dim=2)
    region = robot_terminal_region(TwoLinkArmModel(params), path, K_eta=(-0.2, -2.0),
                                   theta_dot_max=0.3)
    assert region.c > 0 and region.bounds.g_bar == pytest.approx(math.hypot(400.0, 100.0))
    _check_invariance_generic(region, path)


def _check_invariance_generic(region, path):
    rng = np.random.default_rng(5)
    zr = region.z_region
    z = np.column_stack([rng.uniform(zr.theta0, 0.0, 200), rng.uniform(0, zr.theta_dot_max, 200)])
    z = np.concatenate([zr.vertices, z[zr.contains(z)]])[:20]
    dirs = rng.normal(size=(len(z), 4))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    xi = region.c * np.linalg.solve(np.linalg.cholesky(region.P_xi).T, dirs.T).T
    d = path.derivatives(z[:, 0], 1)
    x = np.concatenate([d[0] + xi[:, :2], d[1] * z[:, 1:] + xi[:, 2:]], axis=1)
    assert region.contains(x, z).all()
    _, _, worst = _simulate(region, x, z, 2.0, 2e-3)
    assert worst["V"] <= 1 + 1e-8 and worst["z"] <= 1e-9
    assert worst["u"] <= region.bounds.torque_limit and worst["qd"] <= 4.0


# ------------------------------------------------------------------------ bad input


def test_contains_is_vectorised_and_rejects_outside(region):
    z = np.array([[-2.0, 0.2], [-2.0, 0.2], [-2.0, 0.5], [0.3, 0.0]])
    x = np.tile(np.r_[PATH(-2.0), PATH.derivatives(-2.0, 1)[1] * 0.2], (4, 1))
    x[1, 0] += 3.0  # e outside the ellipsoid: 1.73 * 9 > c^2
    np.testing.assert_array_equal(region.contains(x, z), [True, False, False, False])


def test_bad_input_is_refused(region):
    with pytest.raises(ValueError, match="fully actuated"):
        robot_terminal_region(ShipModel(), PATH)
    with pytest.raises(ValueError, match="fully actuated"):
        robot_terminal_region(CarModel(), PATH)
    with pytest.raises(ValueError, match="joint space"):
        robot_terminal_region(MODEL, car_path())
    with pytest.raises(TypeError, match="robot model"):
        robot_terminal_region(object(), PATH)
    with pytest.raises(ValueError, match=r"\(F.9b\)"):
        robot_terminal_region(MODEL, PATH, torque_limit=1500.0)
    with pytest.raises(ValueError, match=r"\(F.9c\)"):
        robot_terminal_region(MODEL, PATH, theta_dot_max=1.6, K_eta=K_ETA_THESIS)
    with pytest.raises(ValueError, match="virtual input"):
        robot_terminal_region(MODEL, PATH, virtual_input_bounds=(-0.1, 0.1))
    with pytest.raises(ValueError, match="positive definite"):
        transversal_lqr(2, Q=-np.eye(4))
    with pytest.raises(ValueError, match="shape"):
        transversal_lqr(2, R=np.eye(3))
    with pytest.raises(ValueError, match=r"x must have shape"):
        region.contains(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match=r"z must have shape"):
        region.terminal_control(np.zeros(4), np.zeros(3))
    with pytest.raises(ValueError, match="outside the domain"):
        region.terminal_control(np.zeros(4), [0.5, 0.0])
