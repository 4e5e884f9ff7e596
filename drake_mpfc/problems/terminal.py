"""Terminal sets of the problems: one vocabulary for MPFC, tracking and set-point NMPC.

- `ZeroTerminalConstraint`: the error vanishes at the end of the horizon: the zero-path
  terminal constraint e(t_k + T_p) = 0 of Corollary 5.1 (with e' = 0 where e' is in the
  cost), the zero terminal constraint of Corollary 3.1, x(t_k + T_p) = x_s for set points.
- `EllipsoidTerminalRegion`: a fixed ellipsoid {ξᵀ P ξ <= c²} in the terminal error
  (5.25)/(3.33), for MPFC with the polytope A_z z <= b_z of the path state (the cone E_z)
  and a terminal law; the region of Appendix F is one (`design.terminal_regions`).
- `TimeVaryingTerminalRegion`: {e | eᵀ M(t) e <= c(t)²} read at the end time t_k + T_p of
  each solve, the level sets (3.44) of chapter 3 (`design.level_sets.LevelSetDesign` is
  one).

``None`` is no terminal constraint. The OCP core turns these into its
`drake_mpfc.ocp.sets` (equality, second-order cone, polytope).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import check_scalar, check_spd


@dataclass(frozen=True)
class ZeroTerminalConstraint:
    """e(t_k + T_p) = 0 (Corollaries 3.1 and 5.1; x(T_p) = x_s for a set point)."""


class EllipsoidTerminalRegion:
    """{ξ | ξᵀ P ξ <= radius²} and, for MPFC, A_z z <= b_z (5.25).

    ξ is the terminal error: (e, e') for output MPFC with e' in the cost, e otherwise,
    x - x_s for a set point. ``terminal_law``, optional: (x, z) -> (u, v) (MPFC) or
    x -> u, the law that renders the region invariant, applied by a controller as the
    fallback of last resort.
    """

    def __init__(self, P, radius: float, A_z=None, b_z=None,
                 terminal_law: Callable | None = None):
        self.P = check_spd(P, "terminal region matrix P")
        self.radius = check_scalar(radius, "terminal region radius", positive=True)
        if (A_z is None) != (b_z is None):
            raise ValueError("the path-state polytope needs both A_z and b_z")
        if A_z is not None:
            A_z = np.atleast_2d(np.asarray(A_z, dtype=float))
            b_z = np.asarray(b_z, dtype=float).reshape(-1)
            if A_z.shape[0] != b_z.size or not np.all(np.isfinite(A_z)) or np.any(np.isnan(b_z)):
                raise ValueError(f"A_z ({A_z.shape}) and b_z ({b_z.shape}) must be finite "
                                 "with one row of A_z per entry of b_z")
        if terminal_law is not None and not callable(terminal_law):
            raise TypeError("terminal_law must be callable")
        self.A_z, self.b_z, self.terminal_law = A_z, b_z, terminal_law

    def __repr__(self) -> str:
        return f"EllipsoidTerminalRegion(P={self.P.tolist()}, radius={self.radius:g})"


class TimeVaryingTerminalRegion:
    """{e | eᵀ M(t) e <= c(t)²} at the end time t of each solve (3.44).

    ``region(t)`` -> (M, c); subclasses may override `at` instead.
    """

    def __init__(self, region: Callable[[float], tuple[np.ndarray, float]] | None = None):
        if region is not None and not callable(region):
            raise TypeError("region must be callable t -> (M, c)")
        self._region = region

    def at(self, t: float, n: int | None = None) -> tuple[np.ndarray, float]:
        """(M(t), c(t)), checked: symmetric positive definite (n x n), c > 0."""
        if self._region is None:  # pragma: no cover - a subclass overrides `at`
            raise NotImplementedError
        return check_region(self._region(t), t, n)


def check_region(region, t: float, n: int | None = None) -> tuple[np.ndarray, float]:
    """A terminal region (M, c) at time t: M symmetric positive definite, c > 0."""
    M, radius = region
    M = check_spd(M, f"terminal region matrix at t = {t:g}", n)
    radius = check_scalar(np.asarray(radius, dtype=float).reshape(-1)[0],
                          f"terminal region radius at t = {t:g}", positive=True)
    return M, radius
