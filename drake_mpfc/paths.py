"""Regular curves p: [θ0, θ1] → R^n with exact derivatives.

A path (5.2) is data: a domain and `derivatives(theta, order)` returning p, p', ..., p^(k),
vectorised over θ. `FunctionPath` differentiates a formula exactly by Taylor arithmetic
(`drake_mpfc.jets`), `SplinePath` interpolates waypoints by a quintic (C^4) spline. The
thesis's paths are in `drake_mpfc.thesis`.
"""

from __future__ import annotations

from numbers import Integral

import numpy as np
from scipy.interpolate import make_interp_spline

from drake_mpfc.jets import SUPPORTED_UFUNCS, Jet

__all__ = ["Path", "FunctionPath", "SplinePath"]


_MEMO_SIZE = 8  # results remembered per path
_MEMO_POINTS = 256  # ... for θ arrays of at most this many points


class Path:
    """A regular curve p: [θ0, θ1] → R^n (5.2). Subclasses implement `_derivatives`."""

    def __init__(self, dim: int, domain, name: str = ""):
        theta0, theta1 = (float(t) for t in domain)
        if not (np.isfinite(theta0) and np.isfinite(theta1) and theta0 < theta1):
            raise ValueError(f"path domain must be finite with theta0 < theta1, got {domain}")
        if int(dim) < 1:
            raise ValueError(f"path dimension must be >= 1, got {dim}")
        self.dim = int(dim)
        self.domain = (theta0, theta1)
        self.name = name
        self._memo = {}  # (θ shape, θ bytes) -> derivatives, least recently used first

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dim={self.dim}, domain={self.domain})"

    def _derivatives(self, theta: np.ndarray, order: int) -> np.ndarray:
        raise NotImplementedError

    def _check_theta(self, th: np.ndarray) -> np.ndarray:
        theta0, theta1 = self.domain
        if th.size:  # the common case first, with two reductions: inside, nothing to clip
            lo, hi = np.minimum.reduce(th, None), np.maximum.reduce(th, None)
            if theta0 <= lo and hi <= theta1:  # False for NaN
                return th
        if np.isnan(th).any():
            raise ValueError(f"theta is NaN (path {self.name!r}, domain {self.domain})")
        tol = 1e-9 * (1.0 + np.abs(th))
        bad = (th < theta0 - tol) | (th > theta1 + tol) | np.isinf(th)
        if bad.any():
            raise ValueError(
                f"theta = {th[bad].flat[0]!r} outside the domain {self.domain} "
                f"of path {self.name!r}"
            )
        return np.clip(th, theta0, theta1)

    def derivatives(self, theta, order: int) -> np.ndarray:
        """p, p', ..., p^(order) at θ: shape (order+1, *np.shape(theta), n); exact, not FD.

        The last few results for small θ arrays are remembered (an SQP iteration asks several
        times for the same nodes; a path is immutable data); each call returns a fresh array.
        """
        integer = type(order) is int or isinstance(order, Integral) and not isinstance(order, bool)
        if not integer or order < 0:
            raise ValueError(f"order must be an integer >= 0, got {order!r}")
        th = np.asarray(theta, dtype=float)
        if th.size > _MEMO_POINTS:
            return self._derivatives(self._check_theta(th), int(order))
        key = (th.shape, th.tobytes())
        d = self._memo.pop(key, None)
        if d is None or len(d) <= order:  # a higher order serves the lower ones too
            d = self._derivatives(self._check_theta(th), int(order))
        self._memo[key] = d
        if len(self._memo) > _MEMO_SIZE:
            del self._memo[next(iter(self._memo))]
        return d[: order + 1].copy()  # callers may write into it, the memo stays intact

    def __call__(self, theta) -> np.ndarray:
        """p(θ), shape (*np.shape(theta), n)."""
        return self.derivatives(theta, 0)[0]

    def _grid(self, num: int) -> np.ndarray:
        return np.linspace(*self.domain, int(num))

    def closest_parameter(self, y, weights=None, num: int = 4001) -> float:
        """θ* = argmin_{θ∈[θ0,θ1]} ||y - p(θ)||²_W, W = diag(weights) (5.7), over the whole domain.

        Dense sampling on `num` points, then safeguarded Newton on the best local minima of the
        samples; among minima equal up to 1e-12 max_grid ||y - p||²_W the smallest θ is returned.
        """
        y = np.asarray(y, dtype=float)
        if y.size != self.dim or not np.isfinite(y).all():
            raise ValueError(f"y must be {self.dim} finite numbers, got {y!r}")
        y = y.reshape(self.dim)
        w = np.ones(self.dim) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (self.dim,) or not np.isfinite(w).all() or (w < 0).any() or not w.any():
            raise ValueError(f"weights must be {self.dim} numbers >= 0, not all 0, got {weights!r}")

        def fun(th):  # f, f', f'' of f(θ) = ||y - p(θ)||²_W
            d = self.derivatives(th, 2)
            r = y - d[0]
            return (
                np.sum(w * r * r, -1),
                -2.0 * np.sum(w * r * d[1], -1),
                2.0 * np.sum(w * (d[1] * d[1] - r * d[2]), -1),
            )

        return self._global_minimum(fun, num, rtol=1e-12)[0]

    def _global_minimum(self, fun, num: int, rtol: float = 0.0, few: int = 8):
        """Global minimum on the domain of a scalar f (fun returns f, f', f'' vectorised).

        Values within rtol * (max f on the grid) of the minimum count as ties: smallest θ wins.
        """
        grid = self._grid(max(int(num), 3))
        f = fun(grid)[0]
        if not np.isfinite(f).all():
            bad = grid[~np.isfinite(f)][0]
            raise ValueError(f"path {self.name!r} is not finite at theta = {bad!r}")
        left = np.r_[np.inf, f[:-1]]
        right = np.r_[f[1:], np.inf]
        cand = np.flatnonzero((f <= left) & (f <= right))
        cand = cand[np.argsort(f[cand], kind="stable")[:few]]
        tol = rtol * np.max(np.abs(f))
        cand = np.union1d(cand, np.flatnonzero(f <= f.min() + tol)[:1])
        lo = grid[np.maximum(cand - 1, 0)]
        hi = grid[np.minimum(cand + 1, len(grid) - 1)]
        x = _safeguarded_newton(fun, lo, hi, grid[cand].copy())
        xs = np.r_[x, grid[cand]]
        fs = np.r_[fun(x)[0], f[cand]]
        best = np.min(fs)
        ties = fs <= best + tol
        i = np.flatnonzero(ties)[np.argmin(xs[ties])]
        return float(xs[i]), float(fs[i]), f

    def check_regular(self, num: int = 2001, tol: float | None = None) -> float:
        """Raise ValueError where |p'(θ)| < tol (default 1e-8 max|p'|); return min |p'|.

        The minimum of |p'|² is searched globally like (5.7): grid, then Newton refinement.
        """

        def speed2(th):
            d = self.derivatives(th, 3)
            return (
                np.sum(d[1] * d[1], -1),
                2.0 * np.sum(d[1] * d[2], -1),
                2.0 * np.sum(d[2] * d[2] + d[1] * d[3], -1),
            )

        theta, s2, s2_grid = self._global_minimum(speed2, num)
        vmax = float(np.sqrt(np.max(s2_grid)))
        tol = 1e-8 * vmax if tol is None else float(tol)
        vmin = float(np.sqrt(max(s2, 0.0)))
        if not vmin >= tol:
            raise ValueError(
                f"path {self.name!r} is not regular: |p'({theta!r})| = {vmin:.3g} < {tol:.3g}"
            )
        return vmin


def _safeguarded_newton(fun, lo, hi, x, iters: int = 100):
    """Stationary points of f in [lo, hi] by Newton on f' with bisection (vectorised)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(iters):
            _, g, h = fun(x)
            lo = np.where(g < 0, x, lo)
            hi = np.where(g > 0, x, hi)
            step = x - g / h
            ok = (h > 0) & (step > lo) & (step < hi)
            x_new = np.where(g == 0, x, np.where(ok, step, 0.5 * (lo + hi)))
            done = np.all(np.abs(x_new - x) <= 4e-16 * (1.0 + np.abs(x)))
            x = x_new
            if done:
                break
    return x


class FunctionPath(Path):
    """Path given by a formula fn(θ) -> (p_1, ..., p_n), differentiated exactly by jets.

    fn is called with a `drake_mpfc.jets.Jet` and may use +, -, *, /, ** and the numpy
    functions in `jets.SUPPORTED_UFUNCS`; constant components are allowed. A formula that needs
    ρ'(θ) may call `jets.derivative`; the lost orders are detected and added back.
    """

    def __init__(self, fn, domain, dim: int | None = None, name: str = ""):
        super().__init__(1, domain, name)
        self.fn = fn
        probe_order = 6
        comps = self._evaluate(np.linspace(*self.domain, 3), probe_order)
        if dim is not None and int(dim) != len(comps):
            raise ValueError(f"fn returns {len(comps)} components, dim = {dim}")
        if len(comps) < 1:
            raise ValueError("fn returns no components")
        orders = [c.order for c in comps if isinstance(c, Jet)]
        self.dim = len(comps)
        self._lost = probe_order - min(orders, default=probe_order)
        self.check_regular()

    def _evaluate(self, theta, order):
        try:
            comps = self.fn(Jet.variable(theta, order))
        except TypeError as err:
            raise TypeError(f"{err}; fn may use +, -, *, /, ** and {SUPPORTED_UFUNCS}") from err
        if isinstance(comps, Jet):
            raise TypeError("fn must return a sequence of components, not a single Jet")
        return list(comps)

    def _derivatives(self, theta, order):
        out = np.empty((order + 1, *theta.shape, self.dim))
        for i, c in enumerate(self._evaluate(theta, order + self._lost)):
            if isinstance(c, Jet):
                out[..., i] = c.c[: order + 1]  # normalised Taylor coefficients p^(k) / k!
            else:
                out[0, ..., i] = c
                out[1:, ..., i] = 0.0
        return Jet(out).derivatives()


class SplinePath(Path):
    """Interpolating spline through waypoints (m, n), m >= 2: quintic (C^4) from six
    waypoints on, of degree m - 1 below that (a line through two, a cubic through four).

    Parameterised by chord length ending at 0 (θ from -L to 0, the convention p(0) = path end
    of Chapter 5), or by the given strictly increasing `theta` of length m. Output MPFC with
    e' in the cost uses the third derivative (the residual's curvature): give at least four
    waypoints there.
    """

    max_degree = 5

    def __init__(self, waypoints, theta=None, name: str = ""):
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] < 1:
            raise ValueError(f"waypoints must be an (m, n) array (m points of dimension n), "
                             f"got shape {w.shape}")
        if w.shape[0] < 2:
            raise ValueError(f"a spline path needs at least 2 waypoints, got {w.shape[0]}")
        if not np.isfinite(w).all():
            bad = np.flatnonzero(~np.isfinite(w).all(axis=1))
            raise ValueError(f"waypoints must be finite; rows {bad.tolist()} are not")
        k = self.degree = min(self.max_degree, w.shape[0] - 1)
        chords = np.linalg.norm(np.diff(w, axis=0), axis=1)
        rep = np.flatnonzero(chords <= 1e-12 * (1.0 + np.abs(w).max()))
        if rep.size:
            raise ValueError(f"waypoints {rep[0]} and {rep[0] + 1} coincide: {w[rep[0]]}")
        if theta is None:
            s = np.r_[0.0, np.cumsum(chords)]
            theta = s - s[-1]
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (w.shape[0],) or not np.isfinite(theta).all():
            raise ValueError(f"theta must be {w.shape[0]} finite numbers, got shape {theta.shape}")
        if (np.diff(theta) <= 0).any():
            raise ValueError(f"theta must be strictly increasing, got {theta}")
        self.waypoints = w
        self.theta = theta
        self.spline = make_interp_spline(theta, w, k=k, axis=0)
        self._splines = [self.spline] + [self.spline.derivative(j) for j in range(1, k + 1)]
        super().__init__(w.shape[1], (theta[0], theta[-1]), name)
        self.check_regular(num=max(2001, 20 * w.shape[0]))

    def _grid(self, num):
        return np.union1d(np.linspace(*self.domain, int(num)), self.theta)

    def _derivatives(self, theta, order):
        out = np.zeros((order + 1, *theta.shape, self.dim))
        for j in range(min(order, self.degree) + 1):
            out[j] = self._splines[j](theta)
        return out
