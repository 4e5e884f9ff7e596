"""Terminal sets x_N in E of the OCPs: equality, ellipsoid (second-order cone), polytope.

- ``TerminalEquality``: g(x_N) = 0, e.g. the zero-path terminal constraint
  x(t_k + T_p) = p(theta(t_k + T_p)) of Corollary 5.1 (E = P).
- ``TerminalEllipsoid``: r(x_N)^T P r(x_N) <= c^2, written as the Lorentz cone
  ||L r(x_N)|| <= c with P = L^T L; r is linearised each SQP iteration. This is the
  level set of (3.33)/(5.25); P and c may change between solves (time-varying
  terminal regions of chapter 3).
- ``TerminalPolytope``: A x_N <= b, linear in the state (the cone E_z of (5.25)).
"""

from __future__ import annotations

from typing import Callable

import numpy as np


class TerminalSet:
    """Base class; ``violation(x)`` is the amount by which x lies outside the set."""

    def violation(self, x) -> float:  # pragma: no cover - abstract
        raise NotImplementedError


class TerminalEquality(TerminalSet):
    """g(x_N) = 0 with ``fun(x)`` -> (g (ng,), G (ng, nx))."""

    def __init__(self, fun: Callable, size: int):
        self.fun = fun
        self.size = int(size)

    def violation(self, x) -> float:
        return float(np.max(np.abs(self.fun(x)[0]), initial=0.0))


class TerminalEllipsoid(TerminalSet):
    """r(x_N)^T P r(x_N) <= radius^2 with ``fun(x)`` -> (r (nr,), R (nr, nx))."""

    def __init__(self, fun: Callable, P, radius: float, value: Callable | None = None):
        self.fun = fun
        self.value = value or (lambda x: fun(x)[0])
        """r(x) alone, for the merit function (no Jacobian)."""
        self.set_shape(P, radius)

    def set_shape(self, P, radius: float):
        P = np.asarray(P, dtype=float)
        if P.ndim != 2 or P.shape[0] != P.shape[1]:
            raise ValueError(f"ellipsoid matrix P must be square, got shape {P.shape}")
        if not np.allclose(P, P.T, atol=1e-10 * (1 + np.abs(P).max())):
            raise ValueError("ellipsoid matrix P must be symmetric")
        try:
            L = np.linalg.cholesky(P).T
        except np.linalg.LinAlgError:
            raise ValueError("ellipsoid matrix P must be positive definite") from None
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"ellipsoid radius must be positive, got {radius}")
        self.P, self.L, self.radius = P, L, float(radius)
        self.size = P.shape[0]

    def violation(self, x) -> float:
        return max(float(np.linalg.norm(self.L @ self.value(x))) - self.radius, 0.0)


class TerminalPolytope(TerminalSet):
    """A x_N <= b."""

    def __init__(self, A, b):
        A = np.atleast_2d(np.asarray(A, dtype=float))
        b = np.asarray(b, dtype=float).reshape(-1)
        if A.shape[0] != b.size:
            raise ValueError(f"polytope A has {A.shape[0]} rows but b has {b.size} entries")
        if not (np.all(np.isfinite(A)) and not np.any(np.isnan(b))):
            raise ValueError("polytope data must be finite")
        self.A, self.b = A, b

    def violation(self, x) -> float:
        return float(np.max(np.maximum(self.A @ x - self.b, 0.0), initial=0.0))
