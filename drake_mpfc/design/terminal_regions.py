"""Terminal region of output MPFC for fully actuated robots: Appendix F and (5.25).

The robot B(q) q'' + C(q, q') q' + g(q) = u (5.21) follows a path p(θ) in joint space
with the timing law θ'' = v (5.24b), z = (θ, θ'). The computed torque (F.1)

    u_lin(x, w) = C(q, q') q' + g(q) + B(q) w

linearises it exactly; in the transversal coordinates ξ = (e, e'), e = q - p(θ),
η = z the augmented system becomes (F.2a)

    ξ' = A_ξ ξ + B_ξ (w - p̈),   η' = A_η η + B_η v,
    p̈ = d²/dt² p(θ(t)) = p_θθ(θ) θ'^2 + p_θ(θ) v,

two decoupled chains of double integrators. The terminal laws are (F.3)

    v_E(z) = K_η η,   K_η = (k1, k2),  k1, k2 < 0,  k2^2 > -4 k1,  k2 <= -k1 θ0 / θ'_max,

which renders the polytope E_z (F.4) (the E_η of Appendix F, the E_z of (5.25b))
positively invariant, and (F.6)

    u_E(x, z) = C(q, q') q' + g(q) + B(q) (K_ξ ξ + p̈),

after which ξ' = (A_ξ + B_ξ K_ξ) ξ with the LQR gain K_ξ and Lyapunov matrix P_ξ (F.5).
The level c of the ellipsoid ξ^T P_ξ ξ <= c^2 comes from (F.8)-(F.9): the torque of
(F.6) stays in the 2-norm ball ||u|| <= ū (F.7a) and the speed in ||q'|| <= q̄' (F.7b)
on E = {ξ^T P_ξ ξ <= c^2, z ∈ E_z} (F.10), using bounds B̄, C̄, ḡ and p̄', p̄'' of
ṗ = p_θ θ' and p̈.

How the bounds are computed (sampled maximisation with local refinement, not interval
arithmetic): B̄ = max ||B(q)||, ḡ = max ||g(q)|| over q on the torus [-π, π)^n
(revolute joints, B, C, g 2π-periodic) and C̄ = max ||C(q, q')|| over ||q'|| <= q̄'
(C is linear in q', so over the unit sphere times q̄'), each by a dense grid followed by
a halving pattern search from the best grid points; p̄' = max ||ṗ|| and p̄'' = max ||p̈||
over z ∈ E_z with v = v_E(z), the same way on E_z. p̄'' is the supremum on E_z of the
closed-loop p̈, not the estimate printed in Appendix F, which is no upper bound (see
`RobotBounds`). For the arm of Section 5.2.2 the results equal the closed forms (tests):
B̄ = λmax(B) at cos q2 = 1, ḡ = ((g1 + g2)^2 + g2^2)^1/2, C̄ from a 1-D maximisation.

Robot model interface: ``nu`` = n joints, ``nx`` = 2n, state x = (q, q'), vectorised
``mass_matrix(q)`` (..., n, n), ``coriolis(q, qd)`` (..., n, n) linear in qd,
``gravity(q)`` (..., n), ``input_bounds`` and ``state_bounds`` (Box) as in
`drake_mpfc.plants.two_link_arm.TwoLinkArmModel`, whose consistent Coriolis matrix is
used (docs/thesis_examples.md, erratum ER7 on (5.21e)).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import solve_continuous_are

from drake_mpfc.bounds import check_last_axis, check_spd
from drake_mpfc.paths import Path

__all__ = [
    "transversal_chain",
    "transversal_lqr",
    "path_parameter_gain",
    "PathParameterRegion",
    "path_parameter_region",
    "RobotBounds",
    "robot_bounds",
    "level_set_radius",
    "TerminalRegion",
    "robot_terminal_region",
]


# ----------------------------------------------------------------- Step 3: LQR for ξ


def transversal_chain(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A_ξ, B_ξ of (F.2a): ξ = (e, e') in R^2n, ξ' = (e', w - p̈)."""
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    B = np.zeros((2 * n, n))
    B[n:, :] = np.eye(n)
    return A, B


def transversal_lqr(n: int, Q=None, R=None) -> tuple[np.ndarray, np.ndarray]:
    """K_ξ (n, 2n) and P_ξ (2n, 2n) of (F.5)/(F.6): LQR of (F.2a) with Q_ξ, R_ξ (default I).

    P_ξ solves A^T P + P A - P B R^-1 B^T P + Q = 0 and K_ξ = -R^-1 B^T P, so that
    w = K_ξ ξ + p̈ gives ξ' = (A_ξ + B_ξ K_ξ) ξ. (Appendix F prints K_ξ without the
    minus sign; with Q = R = I both are ± [[1, 0, 1.73, 0], [0, 1, 0, 1.73]].)
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"the number of joints must be >= 1, got {n}")
    Q = np.eye(2 * n) if Q is None else check_spd(Q, "Q_xi", 2 * n)
    R = np.eye(n) if R is None else check_spd(R, "R_xi", n)
    A, B = transversal_chain(n)
    P = solve_continuous_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    K = -np.linalg.solve(R, B.T @ P)
    return K, P


# ---------------------------------------------------- Step 2: path-parameter dynamics


def path_parameter_gain(theta0: float, theta_dot_max: float, k1: float = -0.1,
                        theta_end: float = 0.0) -> np.ndarray:
    """K_η = (k1, k2) with the largest k2 that (F.3) admits: k2 = -k1 (θ0 - θ_end) / θ'_max.

    For θ0 = -5.3, θ'_max = 0.4, k1 = -0.1 this is k2 = -1.325, printed as -1.33 in
    Appendix F (whose normal n1 = (-0.78, -0.63) is that of -1.325). Raises if that k2
    violates k2^2 > -4 k1 (complex poles).
    """
    k1 = float(k1)
    eta1_min = float(theta0) - float(theta_end)
    if not (k1 < 0 and eta1_min < 0 and theta_dot_max > 0):
        raise ValueError(f"need k1 < 0, theta0 < theta_end and theta_dot_max > 0, got k1 = {k1}, "
                         f"theta0 = {theta0}, theta_end = {theta_end}, "
                         f"theta_dot_max = {theta_dot_max}")
    k_eta = np.array([k1, -k1 * eta1_min / float(theta_dot_max)])
    _check_f3(k_eta, eta1_min, float(theta_dot_max))
    return k_eta


@dataclass(frozen=True, eq=False)
class PathParameterRegion:
    """E_z (F.4)/(5.25b) = {θ ∈ [θ0, θ1], θ' ∈ [0, θ'_max], n1 · (z - (θ1, 0)) >= 0}.

    η = z - (θ1, 0) is the state of (F.2a)'s path-parameter part; n1 (unit) is the normal
    of the fast ("upper") eigenvector (1, λ_f) of A_η + B_η K_η. As inequalities
    A z <= b with rows θ >= θ0, θ <= θ1, θ' >= 0, θ' <= θ'_max, n1 · η >= 0.
    """

    K_eta: np.ndarray
    """(k1, k2) of (F.3)."""
    theta0: float
    theta_end: float
    """θ1, the path end (0 in the thesis)."""
    theta_dot_max: float
    """θ'_max of (F.4) (0.4 in the thesis)."""
    eigenvalues: np.ndarray
    """(λ_f, λ_s), the real poles of A_η + B_η K_η, λ_f < λ_s < 0."""
    normal: np.ndarray
    """n1 (F.4), unit; (-0.78, -0.63) in the thesis."""
    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray
    """The corners of E_z in z coordinates, (m, 2)."""

    def eta2_max(self, eta1) -> np.ndarray:
        """The largest θ' in E_z at η1 = θ - θ1: min(θ'_max, λ_f η1)."""
        return np.minimum(self.theta_dot_max, self.eigenvalues[0] * np.asarray(eta1, float))

    def virtual_control(self, z) -> np.ndarray:
        """v_E = K_η η (F.3), shape (..., 1)."""
        z = check_last_axis(z, 2, "z")
        eta = z - np.array([self.theta_end, 0.0])
        return (eta @ self.K_eta)[..., None]

    def contains(self, z, tol: float = 1e-9) -> np.ndarray:
        """Whether A z <= b + tol (1 + |b|), vectorised over leading axes."""
        z = check_last_axis(z, 2, "z")
        return np.all(z @ self.A.T <= self.b + tol * (1.0 + np.abs(self.b)), axis=-1)


def path_parameter_region(K_eta, domain, theta_dot_max: float) -> PathParameterRegion:
    """E_z of (F.4) for the feedback v_E = K_η η; checks (F.3). domain = (θ0, θ1)."""
    theta0, theta_end = (float(t) for t in domain)
    theta_dot_max = float(theta_dot_max)
    if not (np.isfinite(theta0) and np.isfinite(theta_end) and theta0 < theta_end):
        raise ValueError(f"domain must be finite with theta0 < theta1, got {domain}")
    if not (np.isfinite(theta_dot_max) and theta_dot_max > 0):
        raise ValueError(f"theta_dot_max must be positive, got {theta_dot_max}")
    K_eta = np.asarray(K_eta, dtype=float)
    if K_eta.shape != (2,) or not np.all(np.isfinite(K_eta)):
        raise ValueError(f"K_eta must be 2 finite numbers, got {K_eta!r}")
    eta1_min = theta0 - theta_end
    _check_f3(K_eta, eta1_min, theta_dot_max)
    k1, k2 = K_eta
    root = np.sqrt(k2 * k2 + 4.0 * k1)
    lam = np.array([0.5 * (k2 - root), 0.5 * (k2 + root)])  # λ^2 - k2 λ - k1 = 0
    normal = np.array([lam[0], -1.0]) / np.hypot(lam[0], 1.0)  # ⊥ (1, λ_f), n1·(-1, 0) > 0
    A = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0], -normal])
    b = np.array([-theta0, theta_end, 0.0, theta_dot_max, -normal[0] * theta_end])
    top = min(theta_dot_max, lam[0] * eta1_min)  # θ' at θ0 where the cone or θ'_max caps it
    corners = [(eta1_min, 0.0), (eta1_min, top)]
    if lam[0] * eta1_min > theta_dot_max:
        corners.append((theta_dot_max / lam[0], theta_dot_max))
    corners.append((0.0, 0.0))
    vertices = np.array(corners) + np.array([theta_end, 0.0])
    return PathParameterRegion(K_eta.copy(), theta0, theta_end, theta_dot_max, lam, normal,
                               A, b, vertices)


def _check_f3(K_eta: np.ndarray, eta1_min: float, theta_dot_max: float) -> None:
    k1, k2 = K_eta
    bound = -k1 * eta1_min / theta_dot_max
    if not (k1 < 0 and k2 < 0):
        raise ValueError(f"(F.3) needs k1, k2 < 0, got K_eta = {K_eta}")
    if not k2 * k2 > -4.0 * k1:
        raise ValueError(f"(F.3) needs real poles, k2^2 > -4 k1, got K_eta = {K_eta}")
    if not k2 <= bound + 1e-12 * abs(bound):
        raise ValueError(f"(F.3) needs k2 <= -k1 theta0 / theta_dot_max = {bound:.6g} so that "
                         f"theta' <= theta_dot_max stays invariant, got k2 = {k2}")


# --------------------------------------------------------------- Step 3: the bounds


@dataclass(frozen=True)
class RobotBounds:
    """The bounds of Appendix F, Step 3, and the radius of (F.8).

    p_ddot_bar is the supremum over E_z of ||p̈|| = ||p_θθ θ'^2 + p_θ K_η η||. The estimate
    of Appendix F, ||p_θθ||max θ'_max^2 + ||p_θ||max |k1 θ0 + k2 θ'_max|, is not an upper
    bound: |k1 θ0 + k2 θ'_max| is |v_E| at the corner (θ0, θ'_max) (0.002 for k2 = -1.33,
    0 for -1.325), while |v_E| reaches 0.53 at (θ0, 0). `thesis_p_ddot_estimate` keeps it
    for comparison.
    """

    torque_limit: float
    """ū of (F.7a): the largest 2-norm ball inside the input box [N m]."""
    joint_speed_limit: float
    """q̄' of (F.7b): the largest 2-norm ball inside the joint-speed box [rad/s]."""
    B_bar: float
    """max over q of ||B(q)||_2."""
    C_bar: float
    """max over q and ||q'|| <= q̄' of ||C(q, q')||_2 (so ||C q'|| <= C̄ q̄')."""
    g_bar: float
    """max over q of ||g(q)||_2."""
    p_dot_bar: float
    """max over E_z of ||ṗ|| = ||p_θ(θ) θ'||."""
    p_ddot_bar: float
    """max over E_z of ||p̈|| = ||p_θθ(θ) θ'^2 + p_θ(θ) v_E(z)||."""
    K_xi_norm: float
    """||K_ξ||_2."""
    error_radius: float
    """The right side of (F.8): ||ξ|| below it keeps ||u_E|| <= ū."""
    thesis_p_ddot_estimate: float
    """||p_θθ||max θ'_max^2 + ||p_θ||max |k1 θ0 + k2 θ'_max|, as printed in Appendix F."""


def robot_bounds(model, path: Path, z_region: PathParameterRegion, K_xi, *,
                 torque_limit: float | None = None, joint_speed_limit: float | None = None,
                 grid_points: int = 73, max_grid_points: int = 1_000_000) -> RobotBounds:
    """B̄, C̄, ḡ, p̄', p̄'' and the radius of (F.8) for a fully actuated robot.

    Limits default to the largest 2-norm balls inside the model's input and joint-speed
    boxes (F.7). Maxima are sampled on grids of ``grid_points`` per angle (at most
    ``max_grid_points`` in all) and refined by pattern search; see the module docstring.
    """
    n = _check_robot(model, path)
    K_xi = np.asarray(K_xi, dtype=float)
    if K_xi.shape != (n, 2 * n):
        raise ValueError(f"K_xi must have shape ({n}, {2 * n}), got {K_xi.shape}")
    u_bar = _ball_in_box(model.input_bounds, slice(None), torque_limit, "torque_limit")
    qd_bar = _ball_in_box(model.state_bounds, slice(n, 2 * n), joint_speed_limit,
                          "joint_speed_limit")
    grid_points = int(grid_points)
    if grid_points < 9:
        raise ValueError(f"grid_points must be >= 9, got {grid_points}")

    torus = (np.full(n, -np.pi), np.full(n, np.pi), np.ones(n, bool))

    def per_axis(d):
        return max(9, min(grid_points, int(max_grid_points ** (1.0 / d))))

    B_bar = _grid_maximum(lambda q: _spectral_norm(model.mass_matrix(q)), *torus, per_axis(n))
    g_bar = _grid_maximum(lambda q: np.linalg.norm(model.gravity(q), axis=-1), *torus,
                          per_axis(n))
    lo, hi, per = _sphere_box(n)
    C_unit = _grid_maximum(
        lambda w: _spectral_norm(model.coriolis(w[:, :n], _sphere(w[:, n:], n))),
        np.r_[torus[0], lo], np.r_[torus[1], hi], np.r_[torus[2], per], per_axis(2 * n - 1))
    C_bar = C_unit * qd_bar

    # ṗ and p̈ on E_z, parametrised by (η1, s) with θ' = s θ'_max(η1), s ∈ [0, 1].
    zr = z_region
    eta1_min = zr.theta0 - zr.theta_end

    def along(w):
        eta1, eta2 = w[:, 0], w[:, 1] * zr.eta2_max(w[:, 0])
        d = path.derivatives(eta1 + zr.theta_end, 2)
        v = eta1 * zr.K_eta[0] + eta2 * zr.K_eta[1]
        return d, eta2, v

    def p_dot(w):
        d, eta2, _ = along(w)
        return np.linalg.norm(d[1], axis=-1) * eta2

    def p_ddot(w):
        d, eta2, v = along(w)
        return np.linalg.norm(d[2] * eta2[:, None] ** 2 + d[1] * v[:, None], axis=-1)

    box = (np.array([eta1_min, 0.0]), np.array([0.0, 1.0]), np.zeros(2, bool))
    p_dot_bar = _grid_maximum(p_dot, *box, (1001, 101))
    p_ddot_bar = _grid_maximum(p_ddot, *box, (1001, 101))
    d = path.derivatives(np.linspace(zr.theta0, zr.theta_end, 4001), 2)
    thesis_p_ddot = (np.linalg.norm(d[2], axis=-1).max() * zr.theta_dot_max ** 2
                     + np.linalg.norm(d[1], axis=-1).max()
                     * abs(zr.K_eta[0] * eta1_min + zr.K_eta[1] * zr.theta_dot_max))

    K_norm = float(np.linalg.norm(K_xi, 2))
    margin = u_bar - C_bar * qd_bar - g_bar - B_bar * p_ddot_bar
    return RobotBounds(u_bar, qd_bar, B_bar, C_bar, g_bar, p_dot_bar, p_ddot_bar, K_norm,
                       margin / (B_bar * K_norm), float(thesis_p_ddot))


def level_set_radius(P_xi, bounds: RobotBounds) -> float:
    """The largest c of (F.9): on ξ^T P_ξ ξ <= c^2, ||ξ|| <= (F.8) and ||ξ2|| <= q̄' - p̄'.

    max ||ξ|| on the ellipsoid is c / sqrt(λmin(P_ξ)) and max ||ξ2|| is
    c sqrt(λmax([P_ξ^-1]_22)); c is the smaller of the two limits.
    """
    P = check_spd(P_xi, "P_xi", np.shape(P_xi)[0])
    n = P.shape[0] // 2
    if P.shape[0] != 2 * n:
        raise ValueError(f"P_xi must be (2n, 2n), got {P.shape}")
    speed_room = bounds.joint_speed_limit - bounds.p_dot_bar
    if not bounds.error_radius > 0:
        raise ValueError(
            f"(F.9b) has no solution: u_bar - C_bar q'_bar - g_bar - B_bar p''_bar = "
            f"{bounds.error_radius * bounds.B_bar * bounds.K_xi_norm:.4g} N m <= 0 "
            f"(u_bar = {bounds.torque_limit}, C_bar q'_bar = "
            f"{bounds.C_bar * bounds.joint_speed_limit:.4g}, g_bar = {bounds.g_bar:.4g}, "
            f"B_bar p''_bar = {bounds.B_bar * bounds.p_ddot_bar:.4g})")
    if not speed_room > 0:
        raise ValueError(f"(F.9c) has no solution: q'_bar = {bounds.joint_speed_limit} <= "
                         f"p'_bar = {bounds.p_dot_bar:.4g}; lower theta_dot_max")
    c_input = bounds.error_radius * np.sqrt(np.linalg.eigvalsh(P)[0])
    c_speed = speed_room / np.sqrt(np.linalg.eigvalsh(np.linalg.inv(P)[n:, n:])[-1])
    return float(min(c_input, c_speed))


# ---------------------------------------------------------------- the terminal region


@dataclass(frozen=True, eq=False)
class TerminalRegion:
    """E (F.10)/(5.25): ξ^T P_ξ ξ <= c^2 and z ∈ E_z, with the terminal laws (F.3), (F.6).

    ξ = (q - p(θ), q' - p'(θ) θ') with z = (θ, θ'). Under u_E and v_E the set is positively
    invariant and ||u_E|| <= ū, ||q'|| <= q̄', θ' >= 0 hold on it (Appendix F). Angles are
    taken literally: bring measured revolute angles to the path's 2π-branch first
    (`drake_mpfc.plants.two_link_arm.wrap_to_branch`).
    """

    model: object
    path: Path
    K_xi: np.ndarray
    """(n, 2n), w = K_ξ ξ + p̈ (F.6)."""
    P_xi: np.ndarray
    """(2n, 2n), V(ξ) = ξ^T P_ξ ξ (F.5)."""
    c: float
    """The level: ξ^T P_ξ ξ <= c^2."""
    c_max: float
    """The largest level allowed by (F.9); c <= c_max."""
    z_region: PathParameterRegion
    bounds: RobotBounds
    virtual_input_bounds: tuple[float, float]

    @property
    def A_z(self) -> np.ndarray:
        return self.z_region.A

    @property
    def b_z(self) -> np.ndarray:
        return self.z_region.b

    @property
    def K_eta(self) -> np.ndarray:
        return self.z_region.K_eta

    def with_radius(self, c: float) -> TerminalRegion:
        """The same region with a smaller level c <= c_max (every sublevel set is invariant)."""
        c = float(c)
        if not (0 < c <= self.c_max * (1.0 + 1e-12)):
            raise ValueError(f"c must be in (0, c_max = {self.c_max:.6g}], got {c}")
        return replace(self, c=c)

    def _split(self, x, z):
        n = self.K_xi.shape[0]
        x = check_last_axis(x, 2 * n, "x")
        z = check_last_axis(z, 2, "z")
        lead = np.broadcast_shapes(x.shape[:-1], z.shape[:-1])
        return np.broadcast_to(x, lead + x.shape[-1:]), np.broadcast_to(z, lead + (2,)), n

    def _xi(self, x, z, n, theta):
        d = self.path.derivatives(theta, 2)
        xi = np.concatenate([x[..., :n] - d[0], x[..., n:] - d[1] * z[..., 1:2]], axis=-1)
        return xi, d

    def transversal_state(self, x, z) -> np.ndarray:
        """ξ = (e, e') (F.2), shape (..., 2n); θ must lie in the path's domain."""
        x, z, n = self._split(x, z)
        return self._xi(x, z, n, z[..., 0])[0]

    def transversal_jacobian(self, x, z) -> np.ndarray:
        """dξ/d(x, z), shape (..., 2n, 2n + 2), for linearising the terminal constraint."""
        x, z, n = self._split(x, z)
        d = self.path.derivatives(z[..., 0], 2)
        J = np.zeros(x.shape[:-1] + (2 * n, 2 * n + 2))
        J[..., np.arange(2 * n), np.arange(2 * n)] = 1.0
        J[..., :n, 2 * n] = -d[1]
        J[..., n:, 2 * n] = -d[2] * z[..., 1:2]
        J[..., n:, 2 * n + 1] = -d[1]
        return J

    def level(self, x, z) -> np.ndarray:
        """V(ξ) = ξ^T P_ξ ξ (F.5), shape (...)."""
        xi = self.transversal_state(x, z)
        return np.einsum("...i,ij,...j->...", xi, self.P_xi, xi)

    def contains(self, x, z, tol: float = 1e-9) -> np.ndarray:
        """(x, z) ∈ E (F.10), to a relative tolerance tol; vectorised, z outside E_z -> False."""
        x, z, n = self._split(x, z)
        theta = np.clip(z[..., 0], *self.path.domain)
        xi = self._xi(x, z, n, theta)[0]
        V = np.einsum("...i,ij,...j->...", xi, self.P_xi, xi)
        return (V <= self.c ** 2 * (1.0 + tol)) & self.z_region.contains(z, tol)

    def virtual_control(self, z) -> np.ndarray:
        """v_E = K_η η (F.3), shape (..., 1)."""
        return self.z_region.virtual_control(z)

    def terminal_control(self, x, z) -> tuple[np.ndarray, np.ndarray]:
        """(u_E (..., n), v_E (..., 1)) of (F.6) and (F.3), for x = (q, q'), z = (θ, θ').

        u_E = C(q, q') q' + g(q) + B(q) (K_ξ ξ + p_θθ θ'^2 + p_θ v_E): the computed torque
        (F.1) with w = K_ξ ξ + p̈, which makes ξ' = (A_ξ + B_ξ K_ξ) ξ exactly.
        """
        x, z, n = self._split(x, z)
        xi, d = self._xi(x, z, n, z[..., 0])
        v = self.virtual_control(z)
        w = xi @ self.K_xi.T + d[2] * z[..., 1:2] ** 2 + d[1] * v
        q, qd = x[..., :n], x[..., n:]
        u = (_matvec(self.model.mass_matrix(q), w) + _matvec(self.model.coriolis(q, qd), qd)
             + self.model.gravity(q))
        return u, v


def robot_terminal_region(model, path: Path, *, K_eta=None, theta_dot_max: float = 0.4,
                          virtual_input_bounds=(-50.0, 50.0), Q_xi=None, R_xi=None,
                          torque_limit: float | None = None,
                          joint_speed_limit: float | None = None,
                          grid_points: int = 73) -> TerminalRegion:
    """The terminal region E (F.10) and laws (F.3), (F.6) of Appendix F.

    Defaults are the thesis's (Section 5.2.2): θ'_max = 0.4, v ∈ [-50, 50], Q_ξ = I,
    R_ξ = I and K_η = `path_parameter_gain` (θ0, θ'_max, k1 = -0.1) = (-0.1, -1.325), the
    (F.3) limit: the thesis prints it as -1.33, but its normal (-0.78, -0.63) of E_z
    is that of k2 = -1.325 ((-0.7796, -0.6263); k2 = -1.33 gives (-0.7809, -0.6247)).
    ū and q̄' default to the model's bounds
    (|u| <= 4000 N m, |q'| <= 1.5π rad/s for `TwoLinkArmModel`), θ ∈ path.domain.
    Raises ValueError for a robot that is not fully actuated, a path of another
    dimension, gains violating (F.3), v_E leaving the virtual input bounds on E_z,
    or bounds too tight for (F.9) to have a solution.

    For Section 5.2.2 this gives c = 2.65 (c^2 = 7.03), (F.9b) binding; the thesis's
    c = 1.59 (c^2 = 2.53) is smaller, so its region lies inside: ``with_radius(1.59)``.
    """
    n = _check_robot(model, path)
    if K_eta is None:
        K_eta = path_parameter_gain(path.domain[0], theta_dot_max, -0.1, path.domain[1])
    z_region = path_parameter_region(K_eta, path.domain, theta_dot_max)
    v_lo, v_hi = (float(v) for v in virtual_input_bounds)
    if not v_lo < v_hi:
        raise ValueError(f"virtual_input_bounds must be (lower < upper), "
                         f"got {virtual_input_bounds}")
    v_corners = z_region.virtual_control(z_region.vertices)  # v_E is linear: corners bound it
    if v_corners.min() < v_lo or v_corners.max() > v_hi:
        raise ValueError(f"v_E = K_eta eta ranges over [{v_corners.min():.4g}, "
                         f"{v_corners.max():.4g}] on E_z, outside the virtual input bounds "
                         f"[{v_lo}, {v_hi}]")
    K_xi, P_xi = transversal_lqr(n, Q_xi, R_xi)
    bounds = robot_bounds(model, path, z_region, K_xi, torque_limit=torque_limit,
                          joint_speed_limit=joint_speed_limit, grid_points=grid_points)
    c = level_set_radius(P_xi, bounds)
    return TerminalRegion(model, path, K_xi, P_xi, c, c, z_region, bounds, (v_lo, v_hi))


# ------------------------------------------------------------------------ helpers


def _check_robot(model, path) -> int:
    def need(*names):
        for name in names:
            if not hasattr(model, name):
                raise TypeError(f"model must be a robot model B q'' + C q' + g = u with "
                                f"{name!r}, got {type(model).__name__}")

    need("nx", "nu")
    n = int(model.nu)
    if n < 1 or int(model.nx) != 2 * n:
        raise ValueError(f"Appendix F needs a fully actuated robot, x = (q, q') with one input "
                         f"per joint (nx = 2 nu); got nx = {model.nx}, nu = {model.nu}")
    need("mass_matrix", "coriolis", "gravity", "input_bounds", "state_bounds")
    if not isinstance(path, Path):
        raise TypeError(f"path must be a drake_mpfc.paths.Path, got {type(path).__name__}")
    if path.dim != n:
        raise ValueError(f"the path must be in joint space (dim {n}), got dim {path.dim}")
    rng = np.random.default_rng(0)
    q, qd = rng.uniform(-np.pi, np.pi, (3, n)), rng.uniform(-1.0, 1.0, (3, n))
    shapes = {"mass_matrix(q)": (np.shape(model.mass_matrix(q)), (3, n, n)),
              "coriolis(q, qd)": (np.shape(model.coriolis(q, qd)), (3, n, n)),
              "gravity(q)": (np.shape(model.gravity(q)), (3, n))}
    for name, (got, want) in shapes.items():
        if got != want:
            raise ValueError(f"model.{name} must be vectorised with shape (..., {want[1:]}), "
                             f"got {got} for 3 points")
    if not np.allclose(model.coriolis(q, 2.0 * qd), 2.0 * model.coriolis(q, qd),
                       rtol=1e-9, atol=1e-12):
        raise ValueError("model.coriolis(q, qd) must be linear in qd")
    return n


def _ball_in_box(box, index, value, name: str) -> float:
    if value is None:
        lower, upper = box.lower[index], box.upper[index]
        value = float(np.min(np.minimum(-lower, upper)))
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and positive (a bounded box around 0), "
                         f"got {value}")
    return value


def _matvec(M, v) -> np.ndarray:
    return np.einsum("...ij,...j->...i", M, v)


def _spectral_norm(M) -> np.ndarray:
    """||M||_2 over leading axes: sqrt(λmax(M^T M))."""
    M = np.asarray(M, dtype=float)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(np.swapaxes(M, -1, -2) @ M)[..., -1], 0.0))


def _sphere_box(n: int):
    """Box and periodicity of the hyperspherical angles of S^(n-1) (none for n = 1)."""
    if n == 1:
        return np.zeros(0), np.zeros(0), np.zeros(0, bool)
    lo = np.zeros(n - 1)
    hi = np.r_[np.full(n - 2, np.pi), 2.0 * np.pi]
    return lo, hi, np.r_[np.zeros(n - 2, bool), True]


def _sphere(phi, n: int) -> np.ndarray:
    """Unit vectors of R^n from hyperspherical angles phi (..., n-1)."""
    if n == 1:
        return np.ones(phi.shape[:-1] + (1,))
    s = np.cumprod(np.concatenate([np.ones(phi.shape[:-1] + (1,)), np.sin(phi)], -1), -1)
    c = np.concatenate([np.cos(phi), np.ones(phi.shape[:-1] + (1,))], -1)
    return s * c


def _grid_maximum(fun, lower, upper, periodic, num, keep: int = 8, rounds: int = 48,
                  chunk: int = 200_000) -> float:
    """max of fun (vectorised over rows (m, d)) over a box: dense grid, then pattern search.

    The grid has num points per axis (periodic axes without the duplicate end point);
    each round evaluates the 5^d points at offsets {-1, -1/2, 0, 1/2, 1} h around the
    ``keep`` best points so far and halves h, which converges on the local maxima the
    grid resolved (to ~1e-14 of the period after 48 rounds).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    periodic = np.asarray(periodic, bool)
    d = lower.size
    nums = np.broadcast_to(np.asarray(num, int), (d,))
    axes = [np.linspace(lo, hi, k, endpoint=not per)
            for lo, hi, k, per in zip(lower, upper, nums, periodic)]
    h = np.array([(hi - lo) / (k if per else k - 1)
                  for lo, hi, k, per in zip(lower, upper, nums, periodic)])
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    values = np.concatenate([fun(grid[i:i + chunk]) for i in range(0, len(grid), chunk)])
    best = np.argsort(values)[-keep:]
    points, values = grid[best], values[best]
    offsets = np.array(list(itertools.product((-1.0, -0.5, 0.0, 0.5, 1.0), repeat=d)))
    span = upper - lower
    for _ in range(rounds):
        trial = (points[:, None, :] + offsets[None, :, :] * h).reshape(-1, d)
        trial = np.where(periodic, lower + np.mod(trial - lower, span),
                         np.clip(trial, lower, upper))
        trial = np.unique(np.concatenate([points, trial]), axis=0)
        vals = fun(trial)
        best = np.argsort(vals)[-keep:]
        points, values = trial[best], vals[best]
        h = 0.5 * h
    if not np.all(np.isfinite(values)):
        raise ValueError("a bound of Appendix F is not finite")
    return float(values.max())
