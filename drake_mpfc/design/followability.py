"""Path followability (Section 4.3): relative degree, singular points, exact inputs.

- `relative_degree` computes the vector relative degree (Def. 4.2) of a `SymbolicSystem` by
  Lie derivatives, the decoupling matrix (4.9c)/(4.19), a function whose zero set is where
  it is singular, and the transverse coordinates Φ_ξ (4.20a) of the normal form;
  `singular_points` lists that singular set in a region.
- `augmented_system` is (4.14) with the thesis's defaults: the chain length from the
  plant's relative degree.
- `ExactPathFollowingInputs` solves (4.29): the inputs that keep e ≡ 0 on the zero-path-error
  manifold of the augmented system (4.14) (`drake_mpfc.design.SymbolicSystem`).

Every derived expression is compiled once into a vectorised numpy function
(`drake_mpfc.symbolic.NumpyFunction`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.symbolic import Expression, Variable
from scipy.optimize import brentq

from drake_mpfc.design.symbolic_systems import AugmentedSystem, SymbolicPath, SymbolicSystem
from drake_mpfc.symbolic import (
    NumpyFunction,
    determinant,
    ignore_fp_errors,
    is_zero,
    variable_ids,
)

__all__ = [
    "RelativeDegree",
    "SingularDecouplingError",
    "SingularPoints",
    "ExactPathFollowingInputs",
    "augmented_system",
    "relative_degree",
    "singular_points",
]


def _point_text(names, values) -> str:
    return ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, np.asarray(values).reshape(-1)))


# ----------------------------------------------------------------- relative degree

class SingularDecouplingError(ValueError):
    """The decoupling matrix is singular (rank deficient) where it was needed."""


@dataclass(frozen=True)
class SingularPoints:
    """Points of a region where the decoupling matrix is singular (`singular_points`)."""

    names: tuple[str, ...]
    """The variables the decoupling matrix depends on, in the columns of ``points``."""
    points: np.ndarray
    """(k, len(names)) singular points found."""
    everywhere: bool
    """The matrix is singular identically (then ``points`` is the whole grid)."""


class RelativeDegree:
    """Vector relative degree r (Def. 4.2) of a `SymbolicSystem` and its decoupling matrix.

    Attributes: ``r`` (one entry per output), ``lie_derivatives[k]`` = (h_k, L_f h_k, ...,
    L_f^{r_k} h_k) (only the last depends on u), ``decoupling_matrix`` (ny, nu) of
    ∂/∂u_j L_f^{r_k} h_k (4.9c) (for (4.14) it has the block form (4.19)), ``singularity``
    (det A for square A, the Gram determinant otherwise: zero exactly where A loses rank),
    ``variables`` (what A depends on) and ``identically_singular``.

    Numeric methods take ``state`` (..., nx) and, if A depends on u, ``input`` (..., nu).
    """

    @ignore_fp_errors
    def __init__(self, system: SymbolicSystem, max_order: int | None = None):
        self.system = system
        max_order = system.nx if max_order is None else int(max_order)
        r, lie, rows = [], [], []
        for k, hk in enumerate(system.h):
            chain = [hk]
            for i in range(1, max_order + 1):
                chain.append(system.lie_derivative(chain[-1]))
                row = [chain[-1].Differentiate(uj) for uj in system.u]
                row = [Expression(0.0) if is_zero(d) else d for d in row]
                if not all(is_zero(d) for d in row):
                    r.append(i)
                    rows.append(row)
                    break
            else:
                raise ValueError(
                    f"output {k} of {system.name!r} ({hk}) has no relative degree <= "
                    f"{max_order}: no input appears in its first {max_order} derivatives")
            lie.append(tuple(chain))
        self.r = tuple(r)
        self.lie_derivatives = tuple(lie)
        A = np.array(rows, dtype=object)
        self.decoupling_matrix = A
        ny, nu = A.shape
        gram = A if ny == nu else (A @ A.T if ny < nu else A.T @ A)
        self.singularity = determinant(gram)
        order = list(system.x) + list(system.u)
        used = set().union(*(variable_ids(e) for e in A.reshape(-1)))
        self.variables = tuple(v for v in order if v.get_id() in used)
        self.depends_on_input = any(v.get_id() in used for v in system.u)
        self.identically_singular = is_zero(self.singularity)
        self._A = NumpyFunction(A, order)
        self._s = NumpyFunction([self.singularity], order)
        self._xi = NumpyFunction([e for chain in lie for e in chain[:-1]], order)
        self._top = NumpyFunction([chain[-1] for chain in lie], order)
        self._order = order

    def __repr__(self) -> str:
        return f"RelativeDegree(r={self.r}, system={self.system.name!r})"

    def _values(self, state, input):
        nx, nu = self.system.nx, self.system.nu
        state = np.asarray(state, dtype=float)
        if state.ndim == 0 or state.shape[-1] != nx:
            raise ValueError(f"state must have shape (..., {nx}) {self.system.state_names}, "
                             f"got {state.shape}")
        if input is None:
            if self.depends_on_input:
                raise ValueError("the decoupling matrix depends on the input: give input")
            input = np.zeros(nu)
        input = np.asarray(input, dtype=float)
        if input.ndim == 0 or input.shape[-1] != nu:
            raise ValueError(f"input must have shape (..., {nu}), got {input.shape}")
        lead = np.broadcast_shapes(state.shape[:-1], input.shape[:-1])
        return np.concatenate([np.broadcast_to(state, lead + (nx,)),
                               np.broadcast_to(input, lead + (nu,))], axis=-1)

    def matrix(self, state, input=None) -> np.ndarray:
        """The decoupling matrix (4.9c) at the given points, shape (..., ny, nu)."""
        return self._A(self._values(state, input))

    def singularity_at(self, state, input=None) -> np.ndarray:
        """The function ``singularity`` at the given points (zero where A is singular)."""
        return self._s(self._values(state, input))[..., 0]

    def regularity(self, state, input=None) -> np.ndarray:
        """σ_min/σ_max of the decoupling matrix: 1 well conditioned, 0 singular."""
        s = np.linalg.svd(self.matrix(state, input), compute_uv=False)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(s[..., 0] > 0, s[..., -1] / s[..., 0], 0.0)

    def check_regular(self, state, input=None, tol: float = 1e-10):
        """Raise `SingularDecouplingError` naming the first point where regularity < tol."""
        values = self._values(state, input)
        reg = self.regularity(values[..., :self.system.nx], values[..., self.system.nx:])
        bad = np.flatnonzero(~(np.asarray(reg).reshape(-1) >= tol))
        if bad.size:
            raise self.singular_error(values.reshape(-1, values.shape[-1])[bad[0]],
                                      float(np.asarray(reg).reshape(-1)[bad[0]]))

    def singular_error(self, point, regularity: float) -> SingularDecouplingError:
        """The error for a singular decoupling matrix at ``point`` = (state, input)."""
        names = [v.get_name() for v in self._order]
        where = dict(zip(names, point))
        used = [v.get_name() for v in self.variables] or names
        return SingularDecouplingError(
            f"decoupling matrix (4.9c) of {self.system.name!r} is singular at "
            f"{_point_text(used, [where[n] for n in used])} (σ_min/σ_max = {regularity:.3g}, "
            f"det = {float(self._s(point)[0]):.3g}): no vector relative degree there "
            "(Def. 4.2)")

    def transverse_coordinates(self, state) -> np.ndarray:
        """Φ_ξ (4.20a): (h_1, ..., L^{r_1-1} h_1, h_2, ...), shape (..., Σ r_k)."""
        state = np.asarray(state, dtype=float)
        return self._xi(self._values(state, np.zeros(state.shape[:-1] + (self.system.nu,))))

    def highest_derivatives(self, state, input) -> np.ndarray:
        """(L_f^{r_1} h_1, ..., L_f^{r_ny} h_ny) at (state, input), shape (..., ny)."""
        return self._top(self._values(state, input))


def relative_degree(system: SymbolicSystem, at=None, input=None,
                    max_order: int | None = None) -> RelativeDegree:
    """Vector relative degree (Def. 4.2) and decoupling matrix (4.9c) of ``system``.

    r_k is the first order at which an input appears in the time derivatives of y_k, computed
    symbolically. If ``at`` (a state, or an array of states) is given, the decoupling matrix
    must be regular there, else `SingularDecouplingError` names the point.
    """
    if not isinstance(system, SymbolicSystem):
        raise TypeError(f"relative_degree needs a SymbolicSystem, got {type(system).__name__}")
    rd = RelativeDegree(system, max_order)
    if at is not None:
        rd.check_regular(at, input)
    return rd


def augmented_system(plant: SymbolicSystem, path: SymbolicPath, chain_length: int | None = None,
                     theta_output: bool | None = None) -> AugmentedSystem:
    """(4.14) with the defaults of the thesis.

    Square plants (n_u = n_y): output (e, θ) and θ^(r̂+1) = v (Assumption 4.3, Lemma 4.1).
    One input short (n_y = n_u + 1, the ship): output e only, (u, v) square and θ^(r̂) = v
    (Remark 4.5, (4.37)). r̂ is the largest relative degree of the plant's outputs.
    """
    if not isinstance(plant, SymbolicSystem) or not isinstance(path, SymbolicPath):
        raise TypeError(f"augmented_system needs a SymbolicSystem and a SymbolicPath, got "
                        f"{type(plant).__name__} and {type(path).__name__}")
    if theta_output is None:
        if plant.ny == plant.nu:
            theta_output = True
        elif plant.ny == plant.nu + 1:
            theta_output = False
        else:
            raise ValueError(f"no default augmentation for n_u = {plant.nu}, n_y = {plant.ny}: "
                             "give chain_length and theta_output")
    if chain_length is None:
        r_hat = max(relative_degree(plant).r)
        chain_length = r_hat + 1 if theta_output else r_hat
    return AugmentedSystem(plant, path, chain_length, theta_output)


def singular_points(rd: RelativeDegree, region, fixed=None, num: int = 101,
                    tol: float = 1e-8) -> SingularPoints:
    """Where the decoupling matrix is singular in a box of the variables it depends on.

    ``region`` maps variables (or their names) to intervals (lo, hi); ``fixed`` gives values
    to the other variables A depends on. On a grid of ``num`` points per axis, grid points
    with σ_min/σ_max < tol are singular, and for square A every sign change of det A between
    neighbours is refined by Brent's method onto the singular set. (Zeros of det A without a
    sign change, and the singular set of non-square A, are seen only where the grid meets
    them within tol.)
    """
    names = [v.get_name() for v in rd.variables]
    region = {(k.get_name() if isinstance(k, Variable) else str(k)): v
              for k, v in dict(region).items()}
    fixed = {(k.get_name() if isinstance(k, Variable) else str(k)): float(v)
             for k, v in dict(fixed or {}).items()}
    missing = [n for n in names if n not in region and n not in fixed]
    if missing:
        raise ValueError(f"the decoupling matrix depends on {missing}: give them in region "
                         "or fixed")
    axes = [n for n in names if n in region]
    grids = []
    for n in axes:
        lo, hi = (float(b) for b in region[n])
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"region of {n} must be a finite interval lo < hi, got "
                             f"{region[n]}")
        grids.append(np.linspace(lo, hi, int(num)))
    mesh = np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1) if axes else np.zeros((0,))
    order_names = [v.get_name() for v in rd._order]

    def values(pts):  # (..., len(axes)) → full (state, input) vectors, unused entries zero
        full = np.zeros(pts.shape[:-1] + (len(order_names),))
        for n, val in fixed.items():
            if n in order_names:
                full[..., order_names.index(n)] = val
        for i, n in enumerate(axes):
            full[..., order_names.index(n)] = pts[..., i]
        return full

    def measure(pts):
        return rd._s(values(pts))[..., 0]

    if rd.identically_singular:
        return SingularPoints(tuple(axes), mesh.reshape(-1, len(axes)), True)
    if not axes:
        pts = np.zeros((1, 0))
        singular = rd.regularity(values(pts)[..., :rd.system.nx],
                                 values(pts)[..., rd.system.nx:]) < tol
        return SingularPoints((), pts[singular], False)
    v = values(mesh)
    found = list(mesh[rd.regularity(v[..., :rd.system.nx], v[..., rd.system.nx:]) < tol])
    if rd.decoupling_matrix.shape[0] == rd.decoupling_matrix.shape[1]:
        s = measure(mesh)
        for ax in range(len(axes)):
            a = np.moveaxis(mesh, ax, 0)
            sa = np.moveaxis(s, ax, 0)
            change = np.sign(sa[:-1]) * np.sign(sa[1:]) < 0
            for idx in zip(*np.nonzero(change)):
                p0, p1 = a[idx], a[(idx[0] + 1,) + idx[1:]]

                def along(t, p0=p0, p1=p1):
                    return float(measure(p0 + t * (p1 - p0)))

                t = brentq(along, 0.0, 1.0, xtol=1e-14)
                found.append(p0 + t * (p1 - p0))
    pts = np.array(found).reshape(-1, len(axes))
    if pts.size:
        pts = np.unique(np.round(pts, 12), axis=0)
    return SingularPoints(tuple(axes), pts, False)


# ----------------------------------------------------------------- exact path following

class ExactPathFollowingInputs:
    """The exact path-following inputs of Theorem 4.1: α_i(0, η, u_P) = 0 (4.29).

    For the augmented system (4.14), the inputs solve e_k^(r_k) = 0 for every output k, or,
    with ``gains`` c_k = (c_k0, ..., c_k,r_k-1), the decoupled error dynamics
    e_k^(r_k) + c_k,r_k-1 e_k^(r_k-1) + ... + c_k0 e_k = 0 (the stabilising variant after
    (4.47)). On the zero-path-error manifold both are (4.29) and keep e ≡ 0.

    With θ as an output (Lemma 4.1) only u is determined and v is free (the speed along the
    path, Theorem 4.1): call ``exact(x, z, v)``. Without it (Remark 4.5, the ship) (u, v) are
    both determined: ``exact(x, z)``. Returns (u (..., nu), v (..., 1)). The equations are
    solved by Newton's method from ``u = 0`` (one step when they are affine in the inputs).
    """

    @ignore_fp_errors
    def __init__(self, system: AugmentedSystem, gains=None, rd: RelativeDegree | None = None):
        if not isinstance(system, AugmentedSystem):
            raise TypeError("ExactPathFollowingInputs needs an AugmentedSystem (4.14)")
        self.system = system
        self.rd = relative_degree(system) if rd is None else rd
        ne, nu = system.plant.ny, system.plant.nu
        self.solved = nu if system.theta_output else nu + 1
        if ne != self.solved:
            raise ValueError(f"{ne} path errors cannot fix {self.solved} inputs: (4.29) needs as "
                             "many path errors as determined inputs")
        r = self.rd.r[:ne]
        if gains is None:
            gains = [np.zeros(rk) for rk in r]
        gains = [np.asarray(g, dtype=float).reshape(-1) for g in gains]
        if len(gains) != ne or any(g.size != rk for g, rk in zip(gains, r)):
            raise ValueError(f"gains must be {ne} vectors of lengths {r}")
        self.gains = gains
        order = list(system.x) + list(system.u)
        lie = self.rd.lie_derivatives[:ne]
        residual = [chain[-1] + sum((g[i] * chain[i] for i in range(len(chain) - 1)),
                                    Expression(0.0)) for chain, g in zip(lie, gains)]
        solved_vars = list(system.u[:self.solved])
        jac = np.array([[e.Differentiate(w) for w in solved_vars] for e in residual])
        self.affine = all(is_zero(d.Differentiate(w)) for d in jac.reshape(-1)
                          for w in solved_vars)
        self._residual = NumpyFunction(residual, order)
        self._jac = NumpyFunction(jac, order)

    def __call__(self, x, z, v=None, iterations: int = 20, tol: float = 1e-12):
        """(u, v) at states x (..., nx), z (..., nz); v (scalar or (..., 1)) only if free."""
        system = self.system
        chi = system.state(x, z)
        lead = chi.shape[:-1]
        nu = system.plant.nu
        if system.theta_output:
            if v is None:
                raise ValueError("v is free with θ as an output (Theorem 4.1): give v")
            v = np.asarray(v, dtype=float)
            v = np.broadcast_to(v.reshape(1) if v.ndim == 0 else v, lead + (1,))
        elif v is not None:
            raise ValueError("v is determined by (4.29) here (Remark 4.5); do not give it")
        nu_all = np.zeros(lead + (nu + 1,))
        if v is not None:
            nu_all[..., nu:] = v
        for _ in range(1 if self.affine else iterations):
            w = np.concatenate([chi, nu_all], axis=-1)
            res, J = self._residual(w), self._jac(w)
            sv = np.linalg.svd(J, compute_uv=False)
            with np.errstate(invalid="ignore", divide="ignore"):
                reg = np.where(sv[..., 0] > 0, sv[..., -1] / sv[..., 0], 0.0)
            bad = np.flatnonzero(~(reg.reshape(-1) >= 1e-12))
            if bad.size:
                raise self.rd.singular_error(w.reshape(-1, w.shape[-1])[bad[0]],
                                             float(reg.reshape(-1)[bad[0]]))
            step = np.linalg.solve(J, res[..., None])[..., 0]
            nu_all[..., :self.solved] -= step
            if not self.affine and np.max(np.abs(step)) <= tol * (1 + np.max(np.abs(nu_all))):
                break
        return nu_all[..., :nu], nu_all[..., nu:]

