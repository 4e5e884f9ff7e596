"""Steady-state consistency of a path (Definition 4.4) and input scaling (4.60).

`steady_state_consistency` checks Definition 4.4 along a path and says where it fails
(`PathConsistencyError` carries its report where a path must be consistent);
`input_scaling` checks the input scaling property (4.60) of Corollary 4.1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import Box
from drake_mpfc.design.path_projection import PathProjection

__all__ = [
    "PathConsistencyError",
    "ConsistencyViolation",
    "SteadyStateConsistency",
    "steady_state_consistency",
    "InputScaling",
    "input_scaling",
]


class PathConsistencyError(ValueError):
    """The path is not steady-state consistent (Definition 4.4); ``report`` (a
    `SteadyStateConsistency`) says where."""

    def __init__(self, message: str, report: SteadyStateConsistency):
        super().__init__(message)
        self.report = report


@dataclass(frozen=True)
class ConsistencyViolation:
    """A stretch [theta_start, theta_end] of the path where a constraint's margin at the
    steady state is <= tol (strong consistency fails) or < 0 (weak fails too)."""

    constraint: str
    theta_start: float
    theta_end: float
    worst_theta: float
    worst_margin: float
    weak: bool
    """True if the steady state leaves the closed set there (weak consistency fails)."""


@dataclass
class SteadyStateConsistency:
    """The result of `steady_state_consistency` (Definition 4.4).

    ``margins[name]`` are the distances of x_s(θ), u_s(θ) to each constraint on the grid
    ``theta``; ``equilibrium_residual`` is max |f(x_s, u_s)| (4.58a), ``output_residual``
    max |h(x_s) - p(θ)| (4.58b).
    """

    weak: bool
    strong: bool
    theta: np.ndarray
    x: np.ndarray
    u: np.ndarray
    margins: dict
    violations: list
    equilibrium_residual: float
    output_residual: float

    def summary(self) -> str:
        kind = "strongly" if self.strong else ("weakly" if self.weak else "not")
        lines = [f"path is {kind} steady-state consistent (Definition 4.4)"]
        for v in self.violations:
            what = "leaves the closed set" if v.weak else "touches the boundary"
            lines.append(f"  {v.constraint}: steady state {what} on θ ∈ [{v.theta_start:.6g}, "
                         f"{v.theta_end:.6g}], worst margin {v.worst_margin:.3g} at θ = "
                         f"{v.worst_theta:.6g}")
        return "\n".join(lines)


def _bound_rows(bounds: Box, names, kind: str):
    """(name, index, sign, bound) of the finite bounds: margin = sign (w_index - bound)."""
    rows = []
    for i, (lo, up) in enumerate(zip(bounds.lower, bounds.upper)):
        if np.isfinite(lo):
            rows.append((f"{names[i]} >= {lo:g}", kind, i, 1.0, lo))
        if np.isfinite(up):
            rows.append((f"{names[i]} <= {up:g}", kind, i, -1.0, up))
    return rows


def _crossing(theta, margin, i, j):
    """θ where the margin crosses 0 between grid points i and j (linear interpolation)."""
    a, b = margin[i], margin[j]
    if not (np.isfinite(a) and np.isfinite(b)) or a == b:
        return float(theta[j])
    return float(theta[i] + (theta[j] - theta[i]) * a / (a - b))


def steady_state_consistency(projection: PathProjection, state_bounds: Box | None = None,
                             input_bounds: Box | None = None, num: int = 2001,
                             tol: float = 1e-9) -> SteadyStateConsistency:
    """Check Definition 4.4 numerically on ``num`` points of the path.

    The steady state with output p(θ) is (x_s, u_s) = (Φ(θ, 0, ...), Ψ(θ, 0, ...)); weak
    consistency asks (x_s, u_s) ∈ X × U for all θ (closed sets; the thesis's text repeats
    "int" for both notions, but "if additionally ... int" makes the weak one the closed
    one), strong consistency asks the interior (margin > tol, relative to the bound's scale).
    Where the flat output is invalid the margins of the domain count like constraints.
    """
    model = projection.flat.model
    X = model.state_bounds if state_bounds is None else state_bounds
    U = model.input_bounds if input_bounds is None else input_bounds
    theta = np.linspace(*projection.domain, int(num))
    maps = projection.evaluate(projection.rest(theta), derivatives=False)
    margins = {}
    for name, kind, i, sign, b in (_bound_rows(X, model.state_names, "x")
                                   + _bound_rows(U, model.input_names, "u")):
        w = maps.x[:, i] if kind == "x" else maps.u[:, i]
        margins[name] = sign * (w - b) / max(1.0, abs(b))
    for j, name in enumerate(projection.margin_names):
        margins[f"domain: {name}"] = maps.margins[:, j]
    violations = []
    for name, mg in margins.items():
        mg = np.where(np.isfinite(mg), mg, -np.inf)
        low = mg <= tol
        if not low.any():
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, low.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2] - 1):
            seg = slice(a, b + 1)
            k = a + int(np.argmin(mg[seg]))
            start = theta[a] if a == 0 else _crossing(theta, mg - tol, a - 1, a)
            end = theta[b] if b == len(theta) - 1 else _crossing(theta, mg - tol, b, b + 1)
            violations.append(ConsistencyViolation(name, start, end, float(theta[k]),
                                                   float(mg[k]), bool(mg[k] < 0)))
    ok = np.isfinite(maps.x).all() and np.isfinite(maps.u).all()
    with np.errstate(invalid="ignore"):
        f = model.f(maps.x, maps.u) if ok else np.full_like(maps.x, np.nan)
        y = projection.flat.output(maps.x) if ok else np.nan
    p = projection.path(theta)[:, projection.components]
    weak = ok and not any(v.weak for v in violations)
    return SteadyStateConsistency(
        weak=bool(weak), strong=bool(weak and not violations), theta=theta, x=maps.x, u=maps.u,
        margins=margins, violations=violations,
        equilibrium_residual=float(np.max(np.abs(f))),
        output_residual=float(np.max(np.abs(y - p))))


@dataclass(frozen=True)
class InputScaling:
    """|Ψ_i(θ, z2, 0, ...)| as z2 ↓ 0 (4.60): ``norms`` (len(speeds), len(theta), nu)."""

    theta: np.ndarray
    speeds: np.ndarray
    norms: np.ndarray
    satisfied: tuple[bool, ...]
    """Per input: max_θ |Ψ_i| at the smallest speed <= atol."""

    @property
    def holds(self) -> bool:
        """(4.60) for the whole input vector."""
        return all(self.satisfied)


def input_scaling(projection: PathProjection, theta=None, speeds=None,
                  atol: float = 1e-6) -> InputScaling:
    """Evaluate the input scaling property (4.60) of Corollary 4.1 along the path."""
    theta = np.linspace(*projection.domain, 201) if theta is None else np.atleast_1d(theta)
    speeds = np.logspace(0, -9, 10) if speeds is None else np.atleast_1d(speeds)
    norms = np.empty((speeds.size, theta.size, projection.nu))
    for j, s in enumerate(speeds):
        z = projection.rest(theta)
        if projection.n > 1:
            z[:, 1] = s
        norms[j] = np.abs(projection.evaluate(z, derivatives=False).u)
    smallest = int(np.argmin(speeds))
    return InputScaling(theta, speeds, norms,
                        tuple(bool(norms[smallest, :, i].max() <= atol)
                              for i in range(projection.nu)))

