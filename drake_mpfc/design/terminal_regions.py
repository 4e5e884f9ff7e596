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
``gravity(q)`` (..., n), ``input_bounds`` and ``state_bounds`` (Box) as in the two-link
arm's `TwoLinkArmModel`, whose consistent Coriolis matrix is used (docs/thesis_examples.md,
erratum ER7 on (5.21e)).

Step 2 ((F.3), (F.4)) is `drake_mpfc.design.path_parameter_region`, Step 3's bounds
((F.7)-(F.9)) `drake_mpfc.design.robot_bounds`; here are the LQR (F.5) and the region:
`terminal_region` builds E for a given robot, path and design parameters (the thesis's
instance of Section 5.2.2 has θ'_max = 0.4, v ∈ [-50, 50], k1 = -0.1).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import solve_continuous_are

from drake_mpfc.bounds import check_last_axis, check_spd
from drake_mpfc.design.path_parameter_region import (
    PathParameterRegion,
    path_parameter_gain,
    path_parameter_region,
)
from drake_mpfc.design.robot_bounds import (
    RobotBounds,
    check_robot_model,
    level_set_radius,
    robot_bounds,
)
from drake_mpfc.paths import Path
from drake_mpfc.problems.terminal import EllipsoidTerminalRegion

__all__ = ["transversal_chain", "transversal_lqr", "TerminalRegion", "terminal_region"]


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


# ---------------------------------------------------------------- the terminal region


@dataclass(frozen=True, eq=False)
class TerminalRegion(EllipsoidTerminalRegion):
    """E (F.10)/(5.25): ξ^T P_ξ ξ <= c^2 and z ∈ E_z, with the terminal laws (F.3), (F.6).

    An `EllipsoidTerminalRegion` (P = P_ξ, radius = c, terminal law (u_E, v_E)): an
    `MPFCProblem` takes it as its terminal set as it is.

    ξ = (q - p(θ), q' - p'(θ) θ') with z = (θ, θ'). Under u_E and v_E the set is positively
    invariant and ||u_E|| <= ū, ||q'|| <= q̄', θ' >= 0 hold on it (Appendix F). Angles are
    taken literally: bring measured revolute angles to the path's 2π-branch first
    (the two-link arm's `wrap_to_branch`).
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
    def P(self) -> np.ndarray:
        return self.P_xi

    @property
    def radius(self) -> float:
        return self.c

    @property
    def terminal_law(self):
        return self.terminal_control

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


def terminal_region(model, path: Path, *, theta_dot_max: float, virtual_input_bounds,
                    K_eta=None, k1: float | None = None, Q_xi=None, R_xi=None,
                    torque_limit: float | None = None, joint_speed_limit: float | None = None,
                    grid_points: int = 73) -> TerminalRegion:
    """The terminal region E (F.10) and laws (F.3), (F.6) of Appendix F.

    ``theta_dot_max`` is θ'_max of (F.4), ``virtual_input_bounds`` the interval V of v;
    K_η is ``K_eta`` or, if None, `path_parameter_gain` (θ0, θ'_max, ``k1``), the (F.3)
    limit for that k1. Q_ξ, R_ξ of the LQR (F.5) default to I; ū and q̄' default to the
    model's bounds (F.7), θ ∈ path.domain. Raises ValueError for a robot that is not fully
    actuated, a path of another dimension, gains violating (F.3), v_E leaving the virtual
    input bounds on E_z, or bounds too tight for (F.9) to have a solution.
    """
    n = check_robot_model(model, path)
    if K_eta is None:
        if k1 is None:
            raise ValueError("give K_eta = (k1, k2) or k1 (then k2 is the (F.3) limit)")
        K_eta = path_parameter_gain(path.domain[0], theta_dot_max, k1, path.domain[1])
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


def _matvec(M, v) -> np.ndarray:
    return np.einsum("...ij,...j->...i", M, v)
