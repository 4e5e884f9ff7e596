"""End penalties of the problems: E(θ) of MPFC (5.12) and η eᵀ(P + I)e of tracking (3.50).

An `EndPenalty` is what `MPFCProblem.end_penalty` takes: E_k(θ) = η (-1)^k θ^k / k (5.12b)
(`PowerEndPenalty`) and superpositions of them (Lemma 5.1, `SumOfEndPenalties`); it is
turned into the OCP's terminal cost on the augmented state (x, z) by `as_terminal_cost`.
`drake_mpfc.design.penalties` checks (5.12a) for a given path and stage cost.
"""

from __future__ import annotations

from numbers import Integral

import numpy as np

from drake_mpfc.bounds import WEIGHT_MAX, check_symmetric, check_weight_scalar
from drake_mpfc.ocp.problem import TerminalCost


def theta_values(theta) -> np.ndarray:
    """θ as a finite float array (a ValueError otherwise)."""
    th = np.asarray(theta, dtype=float)
    if not np.all(np.isfinite(th)):
        raise ValueError(f"theta must be finite, got {theta!r}")
    return th


class EndPenalty:
    """An end penalty E(θ) of the path parameter; subclasses give value, gradient, hessian."""

    def value(self, theta) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def gradient(self, theta) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def hessian(self, theta) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, theta) -> np.ndarray:
        return self.value(theta)

    def as_terminal_cost(self, theta_index: int, nx_aug: int) -> TerminalCost:
        """E(x_aug[theta_index]) as a `TerminalCost` on the augmented state (x, θ) of (5.6)."""
        if isinstance(nx_aug, bool) or not isinstance(nx_aug, Integral) or nx_aug < 1:
            raise ValueError(f"nx_aug must be a positive integer, got {nx_aug!r}")
        if isinstance(theta_index, bool) or not isinstance(theta_index, Integral) \
                or not -nx_aug <= theta_index < nx_aug:
            raise ValueError(f"theta_index must index a state of size {nx_aug}, "
                             f"got {theta_index!r}")
        i, n = int(theta_index) % int(nx_aug), int(nx_aug)

        def fun(x):
            x = np.asarray(x, dtype=float)
            if x.shape[-1:] != (n,):
                raise ValueError(f"terminal state must have {n} entries, got shape {x.shape}")
            th = x[..., i]
            grad = np.zeros(x.shape)
            grad[..., i] = self.gradient(th)
            hess = np.zeros(x.shape + (n,))
            hess[..., i, i] = self.hessian(th)
            return self.value(th), grad, hess

        return TerminalCost(fun)


class PowerEndPenalty(EndPenalty):
    """E_k(θ) = η (-1)^k θ^k / k (5.12b), η > 0, k >= 1; E_k >= 0 and decreasing on θ <= 0.

    Vectorised over θ; defined for every real θ (an SQP iterate may step past θ = 0).
    """

    def __init__(self, eta: float, k: int):
        if isinstance(k, bool) or not isinstance(k, Integral) or k < 1:
            raise ValueError(f"k must be an integer >= 1 (5.12b), got {k!r}")
        try:
            eta = check_weight_scalar(eta, "eta (5.12a)", positive=True)
        except TypeError:
            raise ValueError(f"eta must be positive and finite (5.12a), got {eta!r}") from None
        self.eta, self.k = eta, int(k)
        self._sign = -1.0 if self.k % 2 else 1.0

    def __repr__(self) -> str:
        return f"PowerEndPenalty(eta={self.eta!r}, k={self.k})"

    def value(self, theta):
        return self.eta * self._sign * theta_values(theta) ** self.k / self.k

    def gradient(self, theta):
        """dE_k/dθ = η (-1)^k θ^(k-1)."""
        return self.eta * self._sign * theta_values(theta) ** (self.k - 1)

    def hessian(self, theta):
        """d²E_k/dθ² = η (-1)^k (k-1) θ^(k-2) (zero for k = 1)."""
        th = theta_values(theta)
        if self.k == 1:
            return np.zeros_like(th)
        return self.eta * self._sign * (self.k - 1) * th ** (self.k - 2)


class SumOfEndPenalties(EndPenalty):
    """Superposition Σ α_i E_i(θ) of end penalties (Lemma 5.1), α_i >= 0 (default 1).

    Lemma 5.1: if every E_i satisfies (5.12a) and Σ α_i >= 1, so does the sum.
    """

    def __init__(self, penalties, weights=None):
        self.penalties = tuple(penalties)
        if not self.penalties or not all(isinstance(p, EndPenalty) for p in self.penalties):
            raise ValueError("penalties must be a non-empty sequence of EndPenalty objects")
        w = np.ones(len(self.penalties)) if weights is None else np.asarray(weights, float)
        if w.shape != (len(self.penalties),) or not np.all(np.isfinite(w)) or np.any(w < 0) \
                or not np.any(w > 0):
            raise ValueError(f"weights must be {len(self.penalties)} finite numbers >= 0, "
                             f"not all 0, got {weights!r}")
        if np.any(w > WEIGHT_MAX):
            i = int(np.argmax(w))
            raise ValueError(f"weights[{i}] = {w[i]:.3g} exceeds {WEIGHT_MAX:.0e}: the QP is "
                             "meaningless in double precision")
        self.weights = w

    @property
    def satisfies_lemma_5_1(self) -> bool:
        """Σ α_i >= 1, the weight condition of Lemma 5.1."""
        return bool(self.weights.sum() >= 1.0)

    def _sum(self, name, theta):
        return sum(a * getattr(p, name)(theta) for a, p in zip(self.weights, self.penalties))

    def value(self, theta):
        return self._sum("value", theta)

    def gradient(self, theta):
        return self._sum("gradient", theta)

    def hessian(self, theta):
        return self._sum("hessian", theta)


def quadratic_tracking_end_penalty(P, eta: float, x_ref=None) -> TerminalCost:
    """Ẽ(t, e) = η e^T (P(t) + I) e (3.50) with e = x - x_r(t) at t = t_k + T_p.

    ``P`` is P(t_k + T_p) from the RDE (3.21) (symmetric, P + I > 0), η >= 0, ``x_ref`` is
    x_r(t_k + T_p) (default 0: x is the tracking error itself).
    """
    P = check_symmetric(P, "P")
    if P.ndim != 2:
        raise ValueError(f"P must be one n x n matrix, got shape {P.shape}")
    n = P.shape[0]
    W = P + np.eye(n)
    if np.linalg.eigvalsh(W)[0] <= 0:
        raise ValueError("P + I must be positive definite (3.25)")
    eta = check_weight_scalar(eta, "eta (3.50)")
    if eta * np.abs(W).max() > WEIGHT_MAX:
        raise ValueError(f"eta (P + I) reaches {eta * np.abs(W).max():.3g} > {WEIGHT_MAX:.0e}: "
                         "the end penalty (3.50) is meaningless in double precision")
    x_ref = np.zeros(n) if x_ref is None else np.asarray(x_ref, dtype=float).reshape(-1)
    if x_ref.shape != (n,) or not np.all(np.isfinite(x_ref)):
        raise ValueError(f"x_ref must be {n} finite numbers")
    H = 2.0 * eta * W

    def fun(x):
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (n,):
            raise ValueError(f"terminal state must have {n} entries, got shape {x.shape}")
        e = x - x_ref
        g = e @ H  # H symmetric
        return 0.5 * np.einsum("...i,...i->...", g, e), g, np.broadcast_to(H, x.shape + (n,)).copy()

    return TerminalCost(fun)
