"""The projection (4.55)/(4.56) of a flat system onto the single-input chain along a path.

`PathProjection`: z = (θ, θ', ..., θ^(n-1)), y^(j) = d^j/dt^j p(θ(t)) (4.53), x = Φ(z),
u = Ψ(z) with exact Jacobians (first-order jets through the path derivatives, the maps and,
for implicit maps, the implicit-function theorem), returned as `ProjectedMaps`. A path that
leaves the parametrisation's domain raises `PathValidityError`.
"""

from typing import NamedTuple

import numpy as np

from drake_mpfc.design.flat_systems import (
    FlatSystem,
    jet_value,
    output_derivatives,
    seed_jets,
    taylor_coefficients,
    taylor_compose,
)
from drake_mpfc.jets import Jet

__all__ = ["PathValidityError", "ProjectedMaps", "PathProjection"]


class PathValidityError(ValueError):
    """The path leaves the flat parametrisation's domain of validity, or the parametrisation
    is singular on it; ``theta`` is the first such path parameter, ``reason`` says why."""

    def __init__(self, message: str, theta: float, reason: str):
        super().__init__(message)
        self.theta, self.reason = float(theta), reason


class ProjectedMaps(NamedTuple):
    """x = Φ(z), u = Ψ(z) (4.56) and validity margins at M points, with Jacobians with
    respect to (z_1, ..., z_n, v) (v = θ^(n); its column is zero unless v enters Ψ)."""

    x: np.ndarray
    u: np.ndarray
    margins: np.ndarray
    x_q: np.ndarray | None
    u_q: np.ndarray | None
    margins_q: np.ndarray | None
    implicit_residual: np.ndarray | None
    implicit_slope: np.ndarray | None


class PathProjection:
    """The flat system along a path: (4.55)/(4.56) on the chain z = (θ, ..., θ^(n-1)).

    ``chain_length`` n is k̂ + 1 by default (Assumption 4.5: θ^(k̂+1) = v, u continuous); with
    n = k̂ the last derivative θ^(k̂) = v enters Ψ directly (piecewise constant v, a jumping
    u, as for the robot and the car in Example 4.3). ``components`` selects the flat output's
    coordinates among the path's (the car's path (5.14) also lists the yaw).

    Raises `PathValidityError` where the path at rest leaves the flat parametrisation's
    domain of validity or the implicit equation is singular (checked on ``check_num``
    points).
    """

    def __init__(self, flat: FlatSystem, path, chain_length: int | None = None,
                 components=None, check_num: int = 1001):
        if not isinstance(flat, FlatSystem):
            raise TypeError(f"flat must be a FlatSystem, got {type(flat).__name__}")
        self.flat, self.path = flat, path
        k = flat.k_hat
        n = k + 1 if chain_length is None else int(chain_length)
        if n not in (k, k + 1) or n < 1:
            raise ValueError(f"chain_length must be k̂ = {k} or k̂ + 1 = {k + 1}, got {n}")
        self.n = n
        comps = tuple(range(path.dim)) if components is None else tuple(int(c) for c in components)
        if len(comps) != flat.ny or not all(0 <= c < path.dim for c in comps):
            raise ValueError(f"the flat output has {flat.ny} components; choose them among the "
                             f"path's {path.dim} (components = {components})")
        self.components = comps
        self.domain = path.domain
        self.nx, self.nu = flat.model.nx, flat.model.nu
        self.margin_names = tuple(flat.validity_names)
        self.check_path(check_num)

    @property
    def k_hat(self) -> int:
        return self.flat.k_hat

    @property
    def v_enters_input(self) -> bool:
        return self.n == self.flat.k_hat

    def rest(self, theta) -> np.ndarray:
        """z = (θ, 0, ..., 0), the steady states along the path."""
        theta = np.atleast_1d(np.asarray(theta, dtype=float))
        z = np.zeros((theta.size, self.n))
        z[:, 0] = theta
        return z

    def evaluate(self, z, v=None, derivatives: bool = True) -> ProjectedMaps:
        """Φ(z), Ψ(z) (and margins) at the rows of z (M, n), with v (M,) if it enters Ψ;
        with ``derivatives`` also their Jacobians with respect to (z, v)."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        if z.shape[-1] != self.n:
            raise ValueError(f"z must have shape (M, {self.n}), got {z.shape}")
        M, n = z.shape[0], self.n
        v = np.zeros(M) if v is None else np.broadcast_to(np.asarray(v, dtype=float), (M,))
        if derivatives:
            q = seed_jets(np.column_stack([z, v]), np.eye(n + 1))
            Z, vj = q[:n], q[n]
        else:
            Z, vj = [z[:, j] for j in range(n)], v
        comps, res, slope = self.evaluate_jets(Z, vj)
        K = 1 if derivatives else 0
        parts = [np.stack([taylor_coefficients(c, K, n + 1, M) for c in group], axis=-1)
                 if group else np.zeros((K + 1, n + 1, M, 0)) for group in comps]
        values = [p[0, 0] for p in parts]
        grads = [np.moveaxis(p[1], 0, -1) if derivatives else None for p in parts]
        return ProjectedMaps(*values, *grads, res, slope)

    def evaluate_jets(self, Z, v=None):
        """Φ, Ψ and the margins as Taylor series (jets) in the variables of Z and v.

        Z[j] = θ^(j), j < n, and v = θ^(n): jets of one order K and shape (D, M) or arrays
        (M,). The path enters as p^(r)(θ(ε)) by Taylor composition with p^(r+j), j <= K; θ is
        expanded about its value clipped to the path's domain. Returns ((x components,
        u components, margin components), implicit residual, ∂G/∂w or None).
        """
        k, n = self.k_hat, self.n
        K = max((a.order for a in list(Z) + [v] if isinstance(a, Jet)), default=0)
        theta = np.clip(jet_value(Z[0]), *self.domain)
        d = self.path.derivatives(theta, k + K)[..., self.components]  # (k+K+1, M, ny)
        delta = Z[0] - theta if isinstance(Z[0], Jet) else 0.0
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            P = [[taylor_compose(d[r:, :, i], delta, K) for r in range(k + 1)]
                 for i in range(self.flat.ny)]
            Zf = list(Z) + ([0.0 if v is None else v] if n == k else [])
            Y = output_derivatives(P, Zf, k)
            w, res, slope = self._implicit(Y, K)
            xs = self.flat.state_on_path(P, Zf, Y, w)
            us = self.flat.input_on_path(P, Zf, Y, w)
            margins = self.flat.validity_on_path(P, Zf, Y, w)
        return (list(xs), list(us), [margins[name] for name in self.margin_names]), res, slope

    def _implicit(self, Y, K: int):
        """w of the implicit equation as a jet: G(w(ε), Y(ε)) = 0 order by order, each
        order linear in its coefficient with slope ∂G/∂w (implicit-function theorem)."""
        eq = self.flat.implicit
        if eq is None:
            return None, None, None
        Yv = [[jet_value(a) for a in row] for row in Y]
        w = np.asarray(eq.solve(Yv), dtype=float)
        G_w = eq.residual(Jet(np.stack([w, np.ones_like(w)])), Yv).c[1]
        G0 = np.asarray(jet_value(eq.residual(w, Yv)), dtype=float)
        if K == 0:
            return w, G0, G_w
        shape = next(a.c.shape[1:] for row in Y for a in row if isinstance(a, Jet))
        c = np.zeros((K + 1, *shape))
        c[0] = w
        for order in range(1, K + 1):
            G = eq.residual(Jet(c.copy()), Y)
            c[order] = -G.c[order] / G_w
        return Jet(c), G0, G_w

    def check_path(self, num: int = 1001):
        """Raise `PathValidityError` at the first θ where the path at rest is invalid."""
        theta = np.linspace(*self.domain, int(num))
        maps = self.evaluate(self.rest(theta), derivatives=False)
        name = getattr(self.path, "name", "") or "path"
        where = f"path {name!r} at rest, flat system {self.flat.name}"
        bad = ~(np.isfinite(maps.x).all(1) & np.isfinite(maps.u).all(1))
        for j, mname in enumerate(self.margin_names):
            col = maps.margins[:, j]
            b = ~(col > 0)
            if b.any():
                i = int(np.flatnonzero(b)[0])
                raise PathValidityError(
                    f"{where}: the flat output leaves the domain of validity ({mname}) at "
                    f"θ = {theta[i]:.6g} (margin {col[i]:.3g}); valid on "
                    f"[{self.domain[0]:.6g}, {theta[max(i - 1, 0)]:.6g}] only"
                    if i else f"{where}: the flat output is outside the domain of validity "
                    f"({mname}) at the path start θ = {theta[0]:.6g} (margin {col[0]:.3g})",
                    theta[i], mname)
        if maps.implicit_slope is not None:
            scale = np.max(np.abs(maps.implicit_slope))
            sing = np.abs(maps.implicit_slope) <= 1e-9 * max(scale, 1e-300)
            if sing.any():
                i = int(np.flatnonzero(sing)[0])
                raise PathValidityError(
                    f"{where}: singular parametrisation, ∂G/∂{self.flat.implicit.name} = 0 in "
                    f"the implicit equation G = 0 at θ = {theta[i]:.6g}", theta[i],
                    "singular implicit equation")
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise PathValidityError(f"{where}: Φ or Ψ is not finite at θ = {theta[i]:.6g}",
                                    theta[i], "not finite")

