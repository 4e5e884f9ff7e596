"""Terminal sets x_N in E of the OCPs: equality, ellipsoid (second-order cone), polytope.

- ``TerminalEquality``: g(x_N) = 0, e.g. the zero-path terminal constraint
  x(t_k + T_p) = p(theta(t_k + T_p)) of Corollary 5.1 (E = P).
- ``TerminalEllipsoid``: r(x_N)^T P r(x_N) <= c^2, written as the Lorentz cone
  ||L r(x_N)|| <= c with P = L^T L; r is linearised each SQP iteration. This is the
  level set of (3.33)/(5.25); with ``shape`` the matrix and radius are those of the
  solve's terminal parameters (the time-varying terminal regions of chapter 3).
- ``TerminalPolytope``: A x_N <= b, linear in the state (the cone E_z of (5.25)).

Where the OCP has terminal parameters p (``OCP.n_terminal_params``), every function
here takes them as a second argument: ``fun(x, p)``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from drake_mpfc.bounds import check_scalar, check_spd


def ellipsoid_factor(P, radius) -> tuple[np.ndarray, np.ndarray, float]:
    """(P, L, c) with P = L^T L (Cholesky) of a symmetric positive definite P, c > 0."""
    P = check_spd(P, "ellipsoid matrix P")
    radius = check_scalar(radius, "ellipsoid radius", positive=True)
    return P, np.linalg.cholesky(P).T, radius


class TerminalSet:
    """Base class; ``violation(x, p)`` is the amount by which x lies outside the set."""

    def violation(self, x, p=None) -> float:  # pragma: no cover - abstract
        raise NotImplementedError


def _call(fun, x, p):
    return fun(x) if p is None else fun(x, p)


class TerminalEquality(TerminalSet):
    """g(x_N) = 0 with ``fun(x)`` -> (g (ng,), G (ng, nx))."""

    def __init__(self, fun: Callable, size: int):
        self.fun = fun
        self.size = int(size)

    def evaluate(self, x, p=None):
        return _call(self.fun, x, p)

    def violation(self, x, p=None) -> float:
        return float(np.max(np.abs(self.evaluate(x, p)[0]), initial=0.0))


class TerminalEllipsoid(TerminalSet):
    """r(x_N)^T P r(x_N) <= radius^2 with ``fun(x)`` -> (r (nr,), R (nr, nx)).

    ``shape(p)`` -> (P, radius), optional: the set of the solve's terminal parameters p
    (then P and radius given here are the shape at construction, checked the same way).
    """

    def __init__(self, fun: Callable, P, radius: float, value: Callable | None = None,
                 shape: Callable | None = None):
        self.fun = fun
        self.value = value or (lambda *args: fun(*args)[0])
        """r(x) alone, for the merit function (no Jacobian)."""
        self.P, self.L, self.radius = ellipsoid_factor(P, radius)
        self.size = self.P.shape[0]
        self.shape = shape

    def factor(self, p=None) -> tuple[np.ndarray, float]:
        """(L, radius) of the set for terminal parameters p."""
        if self.shape is None or p is None:
            return self.L, self.radius
        P, L, radius = ellipsoid_factor(*self.shape(p))
        if P.shape != self.P.shape:
            raise ValueError(f"terminal ellipsoid shape(p) gave a {P.shape} matrix, "
                             f"expected {self.P.shape}")
        return L, radius

    def evaluate(self, x, p=None):
        return _call(self.fun, x, p)

    def violation(self, x, p=None) -> float:
        L, radius = self.factor(p)
        return max(float(np.linalg.norm(L @ _call(self.value, x, p))) - radius, 0.0)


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

    def violation(self, x, p=None) -> float:
        return float(np.max(np.maximum(self.A @ x - self.b, 0.0), initial=0.0))
