"""End penalties: E_k(θ) of (5.12) with superposition (Lemma 5.1), E(t) of (3.45), (3.50).

State-space MPFC (Section 5.1.3). With the zero-path terminal set E = P and inputs
(u_P, v_P) that keep the system exactly on the path, the cost-decrease condition (5.8)
reduces to one in θ alone,

    dE/dθ · g(θ, v_P(θ)) + F(p(θ), θ, u_P(θ), v_P(θ)) <= 0   on [θ0, 0],        (5.12a)

which for E_k(θ) = η (-1)^k θ^k / k (5.12b) is a lower bound on η. `PowerEndPenalty` and
`SumOfEndPenalties` are the penalties; `path_following_profile` evaluates the exact path
following along P (the plant enters through its exact path-following inputs u_P) and
`PathFollowingProfile.eta_range` returns the admissible η (Section 5.1.4 checks it for the
car). The penalties themselves are part of the problems' vocabulary
(`drake_mpfc.problems.end_penalties`, re-exported here).

Tracking NMPC (Section 3.5.4): `LevelSetEndPenalty` is the purely time-dependent E(t) of
(3.45) and `quadratic_tracking_end_penalty` the state-dependent η e^T (P + I) e of (3.50),
both pure functions of the level-set data P(t), K(t), π~(t).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import check_psd, check_symmetric
from drake_mpfc.ocp.problem import TerminalCost
from drake_mpfc.paths import Path
from drake_mpfc.problems.end_penalties import (
    EndPenalty,
    PowerEndPenalty,
    SumOfEndPenalties,
    quadratic_tracking_end_penalty,
    theta_values,
)
from drake_mpfc.timing import LinearTimingLaw, TimingLaw

__all__ = [
    "EndPenalty", "PowerEndPenalty", "SumOfEndPenalties", "EtaRange", "admissible_eta",
    "path_following_stage_cost", "PathFollowingProfile", "path_following_profile",
    "end_penalty_eta_range", "PathFollowingTrajectory", "path_following_trajectory",
    "LevelSetEndPenalty", "quadratic_tracking_end_penalty",
]


@dataclass(frozen=True)
class EtaRange:
    """The η with η·r(θ) + F(θ) <= 0 on a grid: [lower, upper] (empty if lower > upper).

    ``theta_lower`` is where the lower bound binds (None if no point bounds η below).
    """

    lower: float
    upper: float
    theta_lower: float | None = None

    @property
    def feasible(self) -> bool:
        return self.lower <= self.upper and self.upper > 0

    def contains(self, eta: float) -> bool:
        return bool(self.feasible and eta > 0 and self.lower <= eta <= self.upper)


def admissible_eta(stage_cost, unit_rate, theta=None, atol: float | None = None) -> EtaRange:
    """η for which (5.12a) holds pointwise: η·r_i + F_i <= 0 for all samples i.

    ``stage_cost`` F_i >= 0 is F along the path; ``unit_rate`` r_i is dE/dθ · g for η = 1.
    Points with r_i = 0 (e.g. θ = 0 with g(0, 0) = 0) need F_i <= atol (default
    1e-12 max(1, max F)). The condition is affine in η, so the set is an interval.
    """
    F = np.asarray(stage_cost, dtype=float).reshape(-1)
    r = np.asarray(unit_rate, dtype=float).reshape(-1)
    if F.shape != r.shape or F.size == 0 or not (np.all(np.isfinite(F))
                                                  and np.all(np.isfinite(r))):
        raise ValueError(f"stage_cost and unit_rate must be finite and of one size, "
                         f"got {F.shape} and {r.shape}")
    atol = 1e-12 * max(1.0, float(F.max())) if atol is None else float(atol)
    if F.min() < -atol:
        raise ValueError(f"stage cost must be >= 0, got min {F.min():.3g}")
    th = None if theta is None else np.asarray(theta, dtype=float).reshape(-1)
    lower, upper, theta_lower = 0.0, np.inf, None
    neg, pos, zero = r < 0, r > 0, r == 0
    if neg.any():
        ratio = F[neg] / -r[neg]
        j = int(np.argmax(ratio))
        lower = float(ratio[j])
        theta_lower = None if th is None else float(th[neg][j])
    if pos.any():
        upper = float(np.min(-F[pos] / r[pos]))
    if zero.any() and F[zero].max() > atol:
        upper = -np.inf
    return EtaRange(lower, upper, theta_lower)


def path_following_stage_cost(path: Path, Q_hat, R, u_offset, path_inputs=None):
    """F(x, θ, u, v) = ||(x - p(θ), θ)||²_Q^ + ||(u - ũ, v)||²_R of (5.11), u shifted by ũ.

    Q^ > 0 is (n+1)x(n+1) for the path dimension n, R >= 0 is (nu+1)x(nu+1) with
    nu = len(ũ) (Section 5.1.4 penalises u - ũ). Returns F, vectorised over leading axes
    of x (..., n), θ (...), u (..., nu), v (...). ``path_inputs(path, θ, θ')``, the plant's
    exact path-following inputs u_P (ũ is usually u_P at the path's end), is kept as
    ``F.path_inputs`` for `path_following_profile`.
    """
    n = path.dim
    u_offset = np.asarray(u_offset, dtype=float).reshape(-1)
    Qh = check_symmetric(Q_hat, "Q_hat", n + 1, definite=True, diagonal=True)
    Rm = check_psd(R, "R", u_offset.size + 1)

    def F(x, theta, u, v):
        th = np.asarray(theta, dtype=float)
        y = np.concatenate([np.asarray(x, float) - path(th), th[..., None]], axis=-1)
        w = np.concatenate([np.asarray(u, float) - u_offset,
                            np.asarray(v, float)[..., None]], axis=-1)
        return np.einsum("...i,ij,...j->...", y, Qh, y) + np.einsum("...i,ij,...j->...", w, Rm, w)

    F.path_inputs = path_inputs
    return F


def _path_inputs(path_inputs, stage_cost=None):
    path_inputs = getattr(stage_cost, "path_inputs", None) if path_inputs is None else path_inputs
    if not callable(path_inputs):
        raise ValueError("give path_inputs(path, theta, theta_dot), the plant's exact "
                         "path-following inputs u_P (Corollary 5.1)")
    return path_inputs


def _first_order_g(timing_law: TimingLaw, theta, v):
    """θ' = g(θ, v) of a one-state timing law (5.1)."""
    if not isinstance(timing_law, TimingLaw) or timing_law.nz != 1:
        raise ValueError(f"state-space MPFC needs a one-state timing law θ' = g(θ, v), "
                         f"got {timing_law!r}")
    return timing_law.f(theta[..., None], v[..., None])[..., 0]


@dataclass(frozen=True)
class PathFollowingProfile:
    """Exact path following along P on a θ grid: v, θ' = g(θ, v), x = p(θ), u_P, F."""

    theta: np.ndarray
    v: np.ndarray
    theta_dot: np.ndarray
    x: np.ndarray
    u: np.ndarray
    stage_cost: np.ndarray

    def penalty_rate(self, penalty: EndPenalty) -> np.ndarray:
        """dE/dθ · g(θ, v) along the path (Fig. 5.4)."""
        return penalty.gradient(self.theta) * self.theta_dot

    def decrease(self, penalty: EndPenalty) -> np.ndarray:
        """Left-hand side of (5.8) on E = P: dE/dθ · g + F (must be <= 0)."""
        return self.penalty_rate(penalty) + self.stage_cost

    def satisfies(self, penalty: EndPenalty, atol: float | None = None) -> bool:
        atol = 1e-12 * max(1.0, float(self.stage_cost.max())) if atol is None else atol
        return bool(np.all(self.decrease(penalty) <= atol))

    def eta_range(self, k: int) -> EtaRange:
        """The η for which E_k = η (-1)^k θ^k / k satisfies (5.12a) on the grid."""
        unit = PowerEndPenalty(1.0, k)
        return admissible_eta(self.stage_cost, self.penalty_rate(unit), self.theta)


def path_following_profile(path: Path, timing_law: TimingLaw, stage_cost, v=0.0,
                           theta_grid=None, path_inputs=None) -> PathFollowingProfile:
    """Evaluate u_P, v_P and F along P (Corollary 5.1 i)-ii)).

    ``v`` is a number, an array on the grid or a function v(θ); ``theta_grid`` defaults
    to 3001 points on the path's domain; ``path_inputs(path, θ, θ')`` gives u_P (default:
    ``stage_cost.path_inputs``, see `path_following_stage_cost`); ``stage_cost(x, θ, u, v)``
    is F of (5.11). Raises ValueError where θ' = g(θ, v) <= 0 before the path's end
    (Corollary 5.1 i)).
    """
    th = np.linspace(*path.domain, 3001) if theta_grid is None else theta_values(theta_grid)
    if th.ndim != 1 or th.size < 2 or np.any(np.diff(th) <= 0):
        raise ValueError("theta_grid must be a strictly increasing 1-D array of >= 2 points")
    x = path(th)  # refuses θ outside the path's domain
    vv = np.asarray(v(th) if callable(v) else v, dtype=float)
    vv = np.broadcast_to(vv, th.shape).astype(float)
    if not np.all(np.isfinite(vv)):
        raise ValueError("v must be finite along the path")
    g = _first_order_g(timing_law, th, vv)
    bad = (th < path.domain[1]) & (g <= 0)
    if bad.any():
        raise ValueError(f"θ' = g(θ, v) = {g[bad][0]:.3g} <= 0 at θ = {th[bad][0]:.6g}: no "
                         f"forward motion along the path (Corollary 5.1 i), Assumption 5.2)")
    u = np.asarray(_path_inputs(path_inputs, stage_cost)(path, th, g), dtype=float)
    F = np.asarray(stage_cost(x, th, u, vv), dtype=float)
    return PathFollowingProfile(th, vv, g, x, u, F)


def end_penalty_eta_range(k: int, path: Path, timing_law: TimingLaw, stage_cost, v=0.0,
                          theta_grid=None, path_inputs=None) -> EtaRange:
    """The η for which E_k satisfies (5.12a) along P (see `path_following_profile`)."""
    PowerEndPenalty(1.0, k)  # validates k before any work
    return path_following_profile(path, timing_law, stage_cost, v, theta_grid,
                                  path_inputs).eta_range(k)


@dataclass(frozen=True)
class PathFollowingTrajectory:
    """Exact path following in time: t, θ(t), θ'(t), x = p(θ(t)), u_P(t) (Fig. 5.3)."""

    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    x: np.ndarray
    u: np.ndarray


def path_following_trajectory(path: Path, timing_law: LinearTimingLaw, times, v=0.0,
                              theta0=None, path_inputs=None) -> PathFollowingTrajectory:
    """θ(t) of θ' = aθ + b v (constant v) from θ0 (default the path's start), and u_P(t)
    from ``path_inputs(path, θ, θ')``, the plant's exact path-following inputs."""
    path_inputs = _path_inputs(path_inputs)
    if not isinstance(timing_law, LinearTimingLaw) or timing_law.nz != 1:
        raise ValueError(f"need a one-state linear timing law, got {timing_law!r}")
    t = theta_values(times).reshape(-1)
    if np.any(t < 0) or np.any(np.diff(t) < 0):
        raise ValueError("times must be non-negative and non-decreasing")
    v = float(v)
    theta0 = path.domain[0] if theta0 is None else float(theta0)
    a, b = float(timing_law.A[0, 0]), float(timing_law.B[0, 0])
    if a == 0.0:
        th = theta0 + b * v * t
    else:
        th_eq = -b * v / a
        th = th_eq + (theta0 - th_eq) * np.exp(a * t)
    g = a * th + b * v
    x = path(th)
    return PathFollowingTrajectory(t, th, g, x, np.asarray(path_inputs(path, th, g)))


class LevelSetEndPenalty:
    """The time-dependent end penalty E(t) of (3.45) on a grid 0 = t_0 < ... < t_M = T.

        E(t) = ∫_t^T α β dτ + α(T) β / (2γ)         t in [0, T)            (3.45a)
               α(T) β / (2γ) e^(-2γ(t-T))            t >= T
        α(t) = π~²(t) ||S^-1(t)||² ||Q_F + K^T R_F K|| + α^,  S = (P + I)^(1/2)  (3.45b)
        β = sup ||P|| + 1,   γ = λ_min(S^-1(T) Q~ S^-1(T)) / (2β)               (3.45c-d)

    ``P`` (M+1, n, n), ``K`` (M+1, nu, n), ``pi_tilde`` (M+1,) > 0 from (3.44), weights
    Q_F, R_F of the stage cost, Q~ of (3.29). α is linear between grid points, so the
    integral and Ė = -α β (3.47) are exact for it. 2-norms throughout.
    """

    def __init__(self, times, pi_tilde, P, K, Q_F, R_F, Q_tilde, alpha_hat: float = 0.0):
        t = np.asarray(times, dtype=float).reshape(-1)
        if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("times must be finite, strictly increasing, >= 2 points")
        P = check_symmetric(P, "P")
        n, m = P.shape[-1], t.size
        K = np.asarray(K, dtype=float)
        pi = np.asarray(pi_tilde, dtype=float).reshape(-1)
        if P.shape != (m, n, n) or K.ndim != 3 or K.shape[0] != m or K.shape[2] != n:
            raise ValueError(f"need P ({m}, {n}, {n}) and K ({m}, nu, {n}), got {P.shape}, "
                             f"{K.shape}")
        if pi.shape != (m,) or not np.all(np.isfinite(pi)) or np.any(pi <= 0):
            raise ValueError(f"pi_tilde must be {m} positive finite numbers")
        Q_F = check_symmetric(Q_F, "Q_F", n, definite=True, diagonal=True)
        R_F = check_symmetric(R_F, "R_F", K.shape[1], definite=True, diagonal=True)
        Q_tilde = check_symmetric(Q_tilde, "Q_tilde", n, definite=True, diagonal=True)
        alpha_hat = float(alpha_hat)
        if not (np.isfinite(alpha_hat) and alpha_hat >= 0):
            raise ValueError(f"alpha_hat must be >= 0 and finite, got {alpha_hat}")
        lam_S, V = np.linalg.eigh(P + np.eye(n))
        if lam_S.min() <= 0:
            raise ValueError("P(t) + I must be positive definite")
        cost = Q_F + np.swapaxes(K, 1, 2) @ R_F @ K
        self.alpha = pi**2 / lam_S[:, 0] * np.linalg.eigvalsh(cost)[:, -1] + alpha_hat
        self.beta = float(np.linalg.norm(P, 2, axis=(1, 2)).max() + 1.0)
        S_inv_T = (V[-1] / np.sqrt(lam_S[-1])) @ V[-1].T
        self.gamma = float(np.linalg.eigvalsh(S_inv_T @ Q_tilde @ S_inv_T)[0] / (2 * self.beta))
        self.times, self.T, self.alpha_hat = t, float(t[-1]), alpha_hat
        tail = np.diff(t) * 0.5 * (self.alpha[1:] + self.alpha[:-1]) * self.beta
        self._integral = np.r_[np.cumsum(tail[::-1])[::-1], 0.0]  # ∫_{t_i}^T α β
        self.end_value = float(self.alpha[-1] * self.beta / (2 * self.gamma))

    def _check_t(self, t):
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)) or np.any(t < self.times[0]):
            raise ValueError(f"t must be finite and >= {self.times[0]}, got {t!r}")
        return t

    def alpha_at(self, t) -> np.ndarray:
        """α(t), linear between grid points, α(T) for t >= T."""
        return np.interp(self._check_t(t), self.times, self.alpha)

    def __call__(self, t) -> np.ndarray:
        t = self._check_t(t)
        tc = np.minimum(t, self.T)
        i = np.clip(np.searchsorted(self.times, tc, side="right") - 1, 0, self.times.size - 2)
        a_t = np.interp(tc, self.times, self.alpha)
        inside = (self.times[i + 1] - tc) * 0.5 * (a_t + self.alpha[i + 1]) * self.beta
        before = inside + self._integral[i + 1] + self.end_value
        after = self.end_value * np.exp(-2 * self.gamma * (t - self.T))
        return np.where(t < self.T, before, after)

    def derivative(self, t) -> np.ndarray:
        """Ė(t) of (3.47): -α(t) β before T, -α(T) β e^(-2γ(t-T)) after."""
        t = self._check_t(t)
        a = np.interp(t, self.times, self.alpha) * self.beta
        return np.where(t < self.T, -a, -a * np.exp(-2 * self.gamma * (t - self.T)))

    def as_terminal_cost(self, t: float, nx: int) -> TerminalCost:
        """E(t) at the end time t = t_k + T_p as a constant `TerminalCost` on a state of size nx.

        It does not depend on the inputs, so it may be dropped from the OCP (Lemma 3.5).
        """
        value = float(self(float(t)))
        return TerminalCost(lambda x: (value, np.zeros(nx), np.zeros((nx, nx))))
