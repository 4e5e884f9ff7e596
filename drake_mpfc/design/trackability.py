"""Output trackability (Definition 3.1) at one point: Example 3.1, Remark 3.1."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.design.followability import relative_degree
from drake_mpfc.design.symbolic_systems import SymbolicPath, SymbolicSystem

__all__ = ["TrackabilityReport", "output_trackable"]


@dataclass(frozen=True)
class TrackabilityReport:
    """Result of `output_trackable` (Definition 3.1 at one point)."""

    trackable: bool
    relative_degree: tuple[int, ...]
    mismatches: tuple
    """(output k, derivative order i, y_k^(i)(x), y_r,k^(i)(t)) where they differ."""
    input: np.ndarray | None
    """An input that keeps y^(r) = y_r^(r) at t, when trackable."""
    message: str

    def __bool__(self) -> bool:
        return self.trackable


def output_trackable(system: SymbolicSystem, reference: SymbolicPath, t: float, x,
                     rtol: float = 1e-9, atol: float = 1e-12) -> TrackabilityReport:
    """Can y = h(x) stay on y_r from state x at time t (Definition 3.1, unconstrained)?

    y_r is a `SymbolicPath` in time (``reference.theta`` stands for t). With the relative
    degree r (Def. 4.2), y_k, ..., y_k^(r_k - 1) do not depend on u: they must equal
    y_r,k^(i)(t), and y^(r) = y_r^(r)(t) must be solvable for a finite u. Example 3.1: the
    double integrator with y = x1, y_r = t at t = 1, x = (1, 0) has y' = 0 ≠ 1 (not trackable).
    Definition 3.1 asks this for every x with h(x) = y_r(t0); one negative x refutes it.
    """
    if not isinstance(system, SymbolicSystem) or not isinstance(reference, SymbolicPath):
        raise TypeError("output_trackable needs a SymbolicSystem and a SymbolicPath reference")
    if reference.dim != system.ny:
        raise ValueError(f"reference of dimension {reference.dim} for {system.ny} outputs")
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.size != system.nx or not np.all(np.isfinite(x)):
        raise ValueError(f"x must be {system.nx} finite numbers, got {x}")
    rd = relative_degree(system)
    xi = rd.transverse_coordinates(x)
    yr = reference.derivatives(float(t), max(rd.r))
    mismatches, j = [], 0
    for k, rk in enumerate(rd.r):
        for i in range(rk):
            if not abs(xi[j] - yr[i, k]) <= atol + rtol * abs(yr[i, k]):
                mismatches.append((k, i, float(xi[j]), float(yr[i, k])))
            j += 1
    if mismatches:
        text = "; ".join(f"y{k + 1}{chr(39) * i} = {a:.6g} ≠ y_r{k + 1}{chr(39) * i} = {b:.6g}"
                         for k, i, a, b in mismatches)
        return TrackabilityReport(False, rd.r, tuple(mismatches), None,
                                  f"not output trackable at t = {t:g}: {text}")
    target = np.array([yr[rk, k] for k, rk in enumerate(rd.r)])
    u = np.zeros(system.nu)
    for _ in range(1 if not rd.depends_on_input else 20):
        A = rd.matrix(x, u)
        res = rd.highest_derivatives(x, u) - target
        step, *_ = np.linalg.lstsq(A, res, rcond=None)
        u = u - step
    res = rd.highest_derivatives(x, u) - target
    if not np.all(np.abs(res) <= atol + rtol * np.abs(target)) or not np.all(np.isfinite(u)):
        return TrackabilityReport(False, rd.r, (), None,
                                  f"not output trackable at t = {t:g}: no finite u gives "
                                  f"y^(r) = y_r^(r) (residual {res})")
    return TrackabilityReport(True, rd.r, (), u,
                              f"output trackable at t = {t:g} with u = {u}")
