"""The path-parameter part of Appendix F: the feedback v_E = K_η η (F.3) and E_z (F.4).

`path_parameter_gain` is the largest k2 that (F.3) admits for a given k1,
`path_parameter_region` the polytope E_z = `PathParameterRegion` that v_E renders positively
invariant for θ'' = v (the E_η of Appendix F, the E_z of (5.25b)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import check_last_axis

__all__ = ["path_parameter_gain", "PathParameterRegion", "path_parameter_region"]


def path_parameter_gain(theta0: float, theta_dot_max: float, k1: float,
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
