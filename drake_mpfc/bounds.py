"""Bounds and argument checks: the one low home of `Box` and of every input validation.

Nothing here imports Drake: paths, timing laws, plants, the OCP core and the design
methods all validate their arguments with these functions, so one message and one
tolerance serve the whole package. Each check returns the validated value (as a float
array where it is one) or raises a ValueError (TypeError for a wrong kind) that names
the argument.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class Box:
    """Componentwise bounds lower <= w <= upper (entries may be +-inf)."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        lower = np.asarray(self.lower, dtype=float).reshape(-1)
        upper = np.asarray(self.upper, dtype=float).reshape(-1)
        if lower.shape != upper.shape:
            raise ValueError(f"Box bounds of different sizes: {lower.shape} vs {upper.shape}")
        if np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
            raise ValueError("Box bounds must not be NaN")
        if np.any(lower > upper):
            bad = np.flatnonzero(lower > upper)
            raise ValueError(f"Box bounds inverted at components {bad.tolist()}: "
                             f"lower={lower[bad].tolist()} > upper={upper[bad].tolist()}")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @staticmethod
    def unbounded(n: int) -> Box:
        return Box(np.full(n, -np.inf), np.full(n, np.inf))

    @property
    def size(self) -> int:
        return self.lower.size

    def violation(self, w) -> np.ndarray:
        """Largest violation of the bounds along the last axis (0 where inside)."""
        w = np.asarray(w, dtype=float)
        return np.max(np.maximum(np.maximum(self.lower - w, w - self.upper), 0.0), axis=-1)

    def clip(self, w) -> np.ndarray:
        return np.clip(w, self.lower, self.upper)

    def magnitude(self) -> np.ndarray:
        """max(|lower|, |upper|) over the finite bounds of each entry, 0 where none is."""
        finite = np.abs(np.stack([self.lower, self.upper]))
        return np.max(np.where(np.isfinite(finite), finite, 0.0), axis=0)


class NonFiniteStateError(RuntimeError):
    """A simulated state (or its derivative) became NaN or infinite: the simulation
    cannot go on (raised by the plants' systems and by the scenarios' simulator monitor,
    one line naming the time and the system)."""


def as_box(bounds, n: int, name: str, names: Iterable[str] | None = None) -> Box:
    """``bounds`` (a `Box`, a ``(lower, upper)`` pair of n entries or scalars, or None for
    unbounded) as a Box of n entries; a ValueError naming the entry where a bound is NaN,
    inverted, or infinite in the wrong direction (lower = +inf or upper = -inf)."""
    if bounds is None:
        return Box.unbounded(n)
    if isinstance(bounds, Box):
        lower, upper = bounds.lower, bounds.upper
    else:
        try:
            lower, upper = bounds
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be a Box or a (lower, upper) pair, "
                            f"got {bounds!r}") from None
    pair = []
    for side, w in (("lower", lower), ("upper", upper)):
        w = np.asarray(w, dtype=float)
        w = np.full(n, float(w)) if w.ndim == 0 else w.reshape(-1)
        if w.size != n:
            raise ValueError(f"{name}: {side} must have {n} entries, got {w.size}")
        pair.append(w)
    lower, upper = pair
    label = [str(i) for i in range(n)] if names is None else list(names)
    bad = np.isnan(lower) | np.isnan(upper) | (lower > upper) | (lower == np.inf) \
        | (upper == -np.inf)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{label[i]}] = [{lower[i]}, {upper[i]}] admits no value")
    return Box(lower, upper)


def check_last_axis(w, n: int, name: str, scalar: bool = False) -> np.ndarray:
    """w as a float array of shape (..., n), or a ValueError naming it; with ``scalar``
    a scalar counts as shape (1,)."""
    w = np.asarray(w, dtype=float)
    if scalar and w.ndim == 0:
        w = w.reshape(1)
    if w.ndim == 0 or w.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}) ({n} entries along its last "
                         f"axis), got {w.shape}")
    return w


def check_vector(w, n: int, name: str, names: Iterable[str] | None = None) -> np.ndarray:
    """w as a finite float vector of size n, or a ValueError naming it (and its entries)."""
    w = np.asarray(w, dtype=float).reshape(-1)
    if w.size != n:
        entries = "" if names is None else f" {tuple(names)}"
        raise ValueError(f"{name} must have {n} entries{entries}, got {w.size}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"{name} must be finite, got {w.tolist()}")
    return w


def check_flag(value, name: str) -> bool:
    """value as a bool; ValueError for anything else (1, "yes", None)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def check_scalar(value, name: str, positive: bool = False) -> float:
    """value as a finite float (> 0 with ``positive``); TypeError for a non-number."""
    if isinstance(value, bool):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if positive and not value > 0:
        raise ValueError(f"{name} must be positive, got {value}")
    return value


def check_symmetric(M, name: str, n: int | None = None, *, definite: bool = False,
                    semidefinite: bool = False, diagonal: bool = False) -> np.ndarray:
    """A finite symmetric matrix (or stack of them, shape (..., n, n)), symmetrised.

    ``diagonal``: a vector of n entries stands for the diagonal matrix. ``definite`` and
    ``semidefinite`` ask for positive (semi)definiteness of every matrix; semidefinite
    allows eigenvalues down to -1e-12 times the largest (rounding).
    """
    M = np.asarray(M, dtype=float)
    if M.ndim == 0 and n == 1:
        M = M.reshape(1, 1)
    if diagonal and M.ndim == 1:
        M = np.diag(M)
    square = M.ndim >= 2 and M.shape[-1] == M.shape[-2]
    if not square or (n is not None and M.shape[-1] != n):
        size = "n" if n is None else n
        diag = f"a vector of {size} or " if diagonal else ""
        raise ValueError(f"{name} must be {diag}a {size}x{size} matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} must be finite")
    MT = np.swapaxes(M, -1, -2)
    if not np.allclose(M, MT, rtol=1e-10, atol=1e-12 * (1 + np.abs(M).max(initial=0.0))):
        raise ValueError(f"{name} must be symmetric")
    M = 0.5 * (M + MT)
    if definite or semidefinite:
        lam = np.linalg.eigvalsh(M)
        low, high = float(lam.min()), float(lam.max())
        if definite and low <= 0:
            raise ValueError(f"{name} must be positive definite, smallest eigenvalue {low:.3g}")
        if low < -1e-12 * max(1.0, high):
            raise ValueError(f"{name} must be positive semidefinite, "
                             f"smallest eigenvalue {low:.3g}")
    return M


def check_psd(W, name: str, n: int) -> np.ndarray:
    """A weight: n x n symmetric positive semidefinite (a vector of n is its diagonal)."""
    return check_symmetric(W, name, n, semidefinite=True, diagonal=True)


WEIGHT_MAX = 1e12
"""The largest magnitude a weight's entry may have: beyond it the QP's data (weights
times squared residuals, next to O(1) constraint rows) lose every digit of the rest."""
CONDITION_MAX = 1e14
"""The largest condition number of a weight's block that must be positive definite:
beyond it the smallest weight is below the rounding of the largest (1e-16 relative)."""


def check_weight_scalar(value, name: str, positive: bool = False) -> float:
    """A scalar weight (an end penalty's η, a penalty factor): finite, >= 0 (> 0 with
    ``positive``) and at most `WEIGHT_MAX`, or a ValueError naming it."""
    value = check_scalar(value, name)
    if value < 0 or (positive and value == 0):
        raise ValueError(f"{name} must be {'positive' if positive else '>= 0'}, got {value}")
    if value > WEIGHT_MAX:
        raise ValueError(f"{name} = {value:.3g} exceeds {WEIGHT_MAX:.0e}: the QP is meaningless "
                         "in double precision; scale the cost down")
    return value


def check_weight(W, name: str, n: int) -> np.ndarray:
    """A quadratic weight (`check_psd`: n x n symmetric positive semidefinite, a vector of
    n its diagonal) whose QP is meaningful in double precision.

    Refused with a ValueError naming the weight and the entry: an entry of magnitude
    above `WEIGHT_MAX`, and a nonzero diagonal entry below 1/`CONDITION_MAX` of the
    largest eigenvalue (lost to rounding next to it: write 0 or rescale). The blocks a
    problem needs positive definite go to `check_conditioning` too.
    """
    W = check_psd(W, name, n)
    if not W.size:
        return W
    big = np.abs(W)
    if big.max() > WEIGHT_MAX:
        i, j = np.unravel_index(int(np.argmax(big)), W.shape)
        raise ValueError(f"{name}[{i}, {j}] = {W[i, j]:.3g} exceeds {WEIGHT_MAX:.0e} in "
                         "magnitude: the QP is meaningless in double precision; scale the "
                         "cost down")
    top = float(np.linalg.eigvalsh(W).max())
    d = np.diag(W)
    tiny = (d > 0) & (d < top / CONDITION_MAX)
    if np.any(tiny):
        i = int(np.flatnonzero(tiny)[0])
        raise ValueError(f"{name}[{i}, {i}] = {d[i]:.3g} is below 1/{CONDITION_MAX:.0e} of "
                         f"the largest weight {top:.3g}: lost to rounding (write 0 or "
                         "rescale)")
    return W


def check_conditioning(W, name: str) -> None:
    """A positive definite block W of a weight (``name`` says which) with a condition
    number of at most `CONDITION_MAX`, or a ValueError naming it."""
    lam = np.linalg.eigvalsh(np.asarray(W, dtype=float))
    if lam.size and lam.min() <= 0:
        raise ValueError(f"{name} must be positive definite, smallest eigenvalue "
                         f"{lam.min():.3g}")
    if lam.size and lam.max() > CONDITION_MAX * lam.min():
        raise ValueError(f"{name} has condition number {lam.max() / lam.min():.3g} > "
                         f"{CONDITION_MAX:.0e}: its smallest weight is lost to rounding")


def check_inside(w, box: Box, name: str, names: Iterable[str] | None = None,
                 what: str = "the input box") -> np.ndarray:
    """w (a vector of box.size entries) inside ``box`` (``what`` names it), or a
    ValueError naming the first entry outside it."""
    w = np.asarray(w, dtype=float).reshape(-1)
    out = (w < box.lower) | (w > box.upper)
    if np.any(out):
        i = int(np.flatnonzero(out)[0])
        label = list(names)[i] if names is not None else str(i)
        raise ValueError(f"{name}[{label}] = {w[i]:.6g} lies outside {what} "
                         f"[{box.lower[i]:.6g}, {box.upper[i]:.6g}]")
    return w


def check_spd(M, name: str, n: int | None = None) -> np.ndarray:
    """A symmetric positive definite n x n matrix (or a stack of them)."""
    return check_symmetric(M, name, n, definite=True)


def broadcast_pair(a, b, na: int, nb: int, name_a: str = "x", name_b: str = "u"):
    """a, b as float arrays of shapes S + (na,), S + (nb,) over their common leading shape S."""
    a = check_last_axis(a, na, name_a)
    b = check_last_axis(b, nb, name_b)
    if a.shape[:-1] == b.shape[:-1]:  # the OCP's hot path: nothing to broadcast
        return a, b
    lead = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    return np.broadcast_to(a, lead + (na,)), np.broadcast_to(b, lead + (nb,))


def check_parameters(params, positive: Iterable[str] = (),
                     finite: Iterable[str] | None = None) -> None:
    """Validate the fields of a parameter dataclass (call it in ``__post_init__``).

    Every field must be a real number (TypeError); the fields in ``finite`` (by default
    all) must be finite and those in ``positive`` finite and > 0 (ValueError naming
    ``Class.field``).
    """
    cls = type(params).__name__
    names = [field.name for field in fields(params)]
    positive = set(positive)
    finite = (set(names) if finite is None else set(finite)) | positive
    unknown = finite - set(names)
    if unknown:
        raise ValueError(f"{cls} has no fields {sorted(unknown)}")
    for name in names:
        value = getattr(params, name)
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise TypeError(f"{cls}.{name} must be a real number, got {type(value).__name__}")
        if name in finite and not math.isfinite(value):
            raise ValueError(f"{cls}.{name} must be finite, got {value}")
        if name in positive and not value > 0:
            raise ValueError(f"{cls}.{name} must be positive, got {value}")


def parameters_or_default(params, cls: type):
    """``params``, or ``cls()`` where it is None; a TypeError where it is not a ``cls``."""
    params = cls() if params is None else params
    if not isinstance(params, cls):
        raise TypeError(f"params must be {cls.__name__}, got {type(params).__name__}")
    return params
