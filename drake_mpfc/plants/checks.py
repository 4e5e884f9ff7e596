"""The check of a hand-written plant model: its Jacobians against finite differences.

A problem (`MPFCProblem`, `TrackingProblem`, `SetPointProblem`) trusts the model's
``jacobians(x, u)`` and ``output_jacobian(x)``: the SQP linearises the dynamics (2.3b),
(5.6b) with them and a wrong entry shows only as a solver that stalls. `check_jacobians`
compares them, at a few points inside the bounds, with central differences of ``f`` and
``h``,

    ∂f_i/∂w_j ≈ (f_i(w + s_j e_j) - f_i(w - s_j e_j)) / (2 s_j),   s_j = 1e-6 (1 + |w_j|),

w = (x, u): truncation and rounding leave a relative error of about 1e-8 (of the entry
and of the row's largest entry), far below a wrong entry's. All perturbed points go to
one vectorised call of ``f`` (and one of ``h``), so the check costs a few evaluations.
Models whose derivatives are generated (`SymbolicPlantModel`, ``exact_derivatives``)
are skipped.
"""

from __future__ import annotations

import numpy as np

from drake_mpfc.bounds import Box

__all__ = ["check_jacobians", "sample_box"]

STEP = 1e-6
"""Relative step of the central differences."""


def sample_box(box: Box, n: int, rng) -> np.ndarray:
    """n points in a box, shape (n, size): uniform where both bounds are finite, within a
    unit of the finite bound where one is (inside it), uniform on [-1, 1] where none is."""
    lo, up = box.lower, box.upper
    r = rng.uniform(size=(n, lo.size))
    both = np.isfinite(lo) & np.isfinite(up)
    low_only = np.isfinite(lo) & ~np.isfinite(up)
    up_only = ~np.isfinite(lo) & np.isfinite(up)
    free = 2.0 * r - 1.0
    with np.errstate(invalid="ignore", over="ignore"):
        return np.where(both, lo + r * (up - lo),
                        np.where(low_only, lo + r, np.where(up_only, up - r, free)))


def _perturbed(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """w of shape (P, n) and its 2 n central perturbations: (P, 1 + 2 n, n), steps (P, n)."""
    step = STEP * (1.0 + np.abs(w))
    D = step[:, None, :] * np.eye(w.shape[-1])[None]                     # (P, n, n)
    shifts = np.concatenate([np.zeros_like(D[:, :1]), D, -D], axis=1)
    return w[:, None, :] + shifts, step


def _differences(values: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(P, r, n) central differences from values (P, 1 + 2 n, r) at `_perturbed` points."""
    n = step.shape[-1]
    d = (values[:, 1:n + 1] - values[:, n + 1:]) / (2.0 * step[:, :, None])
    return np.swapaxes(d, 1, 2)


def _names(model, attr: str, n: int, prefix: str) -> list[str]:
    names = getattr(model, attr, None)
    if names is None or len(names) != n:
        return [f"{prefix}{i}" for i in range(n)]
    return [str(s) for s in names]


def _worst(J: np.ndarray, J_fd: np.ndarray, rtol: float):
    """(point, row, column, mismatch) of the worst entry beyond tolerance, or None.

    The tolerance of entry (i, j) is rtol (|J_ij| + |J_fd,ij| + the largest entry of row i
    of J and J_fd), with rtol of the largest entry of the whole matrix as a floor: entries
    that vanish analytically are held to the row's scale, not to zero.
    """
    err = np.abs(J - J_fd)
    row = np.maximum(np.abs(J), np.abs(J_fd)).max(axis=2, keepdims=True)
    whole = row.max(axis=1, keepdims=True)
    tol = rtol * (np.abs(J) + np.abs(J_fd) + row + 1e-3 * whole) + 1e-12
    ratio = err / tol
    k = np.unravel_index(np.argmax(ratio), ratio.shape)
    if not ratio[k] > 1.0:
        return None
    return int(k[0]), int(k[1]), int(k[2]), float(err[k])


def check_jacobians(model, points: int = 3, rtol: float = 1e-5, seed: int = 0) -> None:
    """Compare ``jacobians(x, u)`` and ``output_jacobian(x)`` with central differences.

    At ``points`` points (x, u) drawn in the model's bounds (`sample_box`; points where f,
    h or a Jacobian is not finite are skipped, out of up to 4 ``points`` drawn), each
    entry must agree within rtol relative to the entry and to its row (see `_worst`).
    Raises a ValueError naming the worst entry by the model's state and input names, its
    point, both values and the mismatch. Models with ``exact_derivatives`` are skipped.
    """
    if getattr(model, "exact_derivatives", False):
        return
    nx, nu = model.nx, model.nu
    label = type(model).__name__
    rng = np.random.default_rng(seed)
    candidates = 4 * points
    x = sample_box(_box(model, "state_bounds", nx), candidates, rng)
    u = sample_box(_box(model, "input_bounds", nu), candidates, rng)
    w = np.concatenate([x, u], axis=1)
    W, step = _perturbed(w)
    with np.errstate(all="ignore"):
        F = np.asarray(model.f(W[..., :nx], W[..., nx:]), dtype=float)   # (P, 1 + 2n, nx)
        A, B = (np.asarray(M, dtype=float) for M in model.jacobians(x, u))
        J = np.concatenate([A, B], axis=2)
        J_fd = _differences(F, step)
        has_output = hasattr(model, "h") and hasattr(model, "output_jacobian")
        if has_output:
            Wx, sx = _perturbed(x)
            H = np.asarray(model.h(Wx), dtype=float)                       # (P, 1 + 2nx, ny)
            C = np.asarray(model.output_jacobian(x), dtype=float)
            C_fd = _differences(H, sx)
    ok = (np.all(np.isfinite(F), axis=(1, 2)) & np.all(np.isfinite(J), axis=(1, 2)))
    if has_output:
        ok &= np.all(np.isfinite(H), axis=(1, 2)) & np.all(np.isfinite(C), axis=(1, 2))
    keep = np.flatnonzero(ok)[:points]
    if keep.size == 0:
        return
    states = _names(model, "state_names", nx, "x")
    inputs = _names(model, "input_names", nu, "u")
    columns = [f"x[{s}]" for s in states] + [f"u[{s}]" for s in inputs]
    checks = [("f", [f"[{s}]" for s in states], J, J_fd)]
    if has_output:
        checks.append(("h", [f"[{i}]" for i in range(C.shape[1])], C, C_fd))
    for fun, rows, M, M_fd in checks:
        bad = _worst(M[keep], M_fd[keep], rtol)
        if bad is None:
            continue
        p, i, j, err = bad
        p = int(keep[p])
        method = "jacobians()" if fun == "f" else "output_jacobian()"
        raise ValueError(
            f"{label}: ∂{fun}{rows[i]}/∂{columns[j]} = {M[p, i, j]:.6g} at "
            f"x = {np.array2string(x[p], precision=4)}, "
            f"u = {np.array2string(u[p], precision=4)}, finite differences give "
            f"{M_fd[p, i, j]:.6g} (mismatch {err:.3g}); fix {method} or pass "
            "check_model=False")


def _box(model, attr: str, n: int) -> Box:
    box = getattr(model, attr, None)
    return Box.unbounded(n) if box is None else box
