"""Asymptotically constant references by system inversion (Assumption 3.2, Section 3.5.5).

A flat output y(t) moves from one steady value to another along a polynomial
"smoothstep" over [0, T] and stays constant before 0 and after T. The flat
parametrisation of the plant turns it into the reference state x_r(t) and input
u_r(t) with x_r' = f(x_r, u_r); x_r'(t) itself is obtained by Taylor arithmetic
(`drake_mpfc.jets`) on the state map x = χ(y, ..., y^(r-1)), independently of the
inversion that gives u_r. For the CSTR (3.53), c_A is a flat output:
x = (c_A, T(c_A, c_A')), u = T_C(c_A, c_A', c_A'') (`CstrModel.flat_inverse`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from math import comb

import numpy as np

from drake_mpfc.jets import Jet
from drake_mpfc.plants.base import PlantModel

__all__ = ["Smoothstep", "FlatOutputTransition", "Reference"]


class Smoothstep:
    """The polynomial s: [0, 1] -> [0, 1] of odd degree 2m+1 with s(0) = 0, s(1) = 1 and
    s^(j)(0) = s^(j)(1) = 0 for j = 1..m, so a transition built from it is C^m on R.

    s(τ) = τ^(m+1) ∑_{k=0}^{m} C(m+k, k) (1-τ)^k; degree 5 is C², degree 7 is C³.
    """

    def __init__(self, degree: int = 7):
        degree = int(degree)
        if degree < 3 or degree % 2 == 0:
            raise ValueError(f"smoothstep degree must be odd and >= 3, got {degree}")
        self.degree = degree
        m = (degree - 1) // 2
        tau = np.polynomial.Polynomial([0.0, 1.0])
        s = sum(comb(m + k, k) * (1.0 - tau) ** k for k in range(m + 1)) * tau ** (m + 1)
        self.smoothness = m
        self._derivs = [s]
        for _ in range(degree):
            self._derivs.append(self._derivs[-1].deriv())

    def derivatives(self, tau, order: int) -> np.ndarray:
        """s, s', ..., s^(order) at τ, shape (order+1, *τ.shape); s = 0 for τ < 0, 1 for τ > 1."""
        tau = np.asarray(tau, dtype=float)
        inside = (tau > 0.0) & (tau < 1.0)
        out = np.zeros((order + 1, *tau.shape))
        out[0] = np.where(tau >= 1.0, 1.0, 0.0)
        for j in range(min(order, self.degree) + 1):
            out[j] = np.where(inside, self._derivs[j](tau), out[j])
        return out


class FlatOutputTransition:
    """y(t) = y_start + (y_end - y_start) s(t/T): rest to rest over [0, T], constant outside."""

    def __init__(self, start, end, duration: float, smoothstep: Smoothstep | None = None):
        self.start = np.atleast_1d(np.asarray(start, dtype=float))
        self.end = np.atleast_1d(np.asarray(end, dtype=float))
        if self.start.ndim != 1 or self.start.shape != self.end.shape:
            raise ValueError(f"start and end must be vectors of one size, got "
                             f"{self.start.shape} and {self.end.shape}")
        if not (np.all(np.isfinite(self.start)) and np.all(np.isfinite(self.end))):
            raise ValueError("start and end must be finite")
        duration = float(duration)
        if not np.isfinite(duration) or duration <= 0:
            raise ValueError(f"duration must be positive and finite, got {duration}")
        self.duration = duration
        self.smoothstep = Smoothstep() if smoothstep is None else smoothstep
        self.dim = self.start.size

    def derivatives(self, t, order: int) -> np.ndarray:
        """y, y', ..., y^(order) at t, shape (order+1, *t.shape, dim)."""
        t = np.asarray(t, dtype=float)
        s = self.smoothstep.derivatives(t / self.duration, order)
        scale = self.duration ** -np.arange(order + 1, dtype=float)
        s = s * scale.reshape((-1,) + (1,) * t.ndim)
        out = s[..., None] * (self.end - self.start)
        out[0] += self.start
        return out


InverseMap = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
StateMap = Callable[[Sequence], Sequence]


class Reference:
    """x_r(t), u_r(t), x_r'(t) of an asymptotically constant reference (Assumption 3.2).

    Parameters
    ----------
    model: the plant x' = f(x, u) (bounds are checked along the reference).
    flat_output: the transition y(t), constant for t <= 0 and for t >= T = duration.
    inverse: (y, y', ..., y^(order)) as one array (order+1, ..., ny) -> (x, u).
    state_map: [y, y', ..., y^(order-1)] -> the nx components of x, written with numpy
        ufuncs so that it also accepts jets; it gives x_r' by Taylor arithmetic.
    order: the highest derivative of y that `inverse` needs (the relative order).
    check_points: grid size on which Assumption 3.2 i)-ii) (x_r in int X, u_r in int U)
        is checked at construction.

    All evaluations are vectorised over the shape of t. The reference is defined on the
    whole real line: its value for t < 0 is the initial steady state.
    """

    def __init__(self, model: PlantModel, flat_output: FlatOutputTransition,
                 inverse: InverseMap, state_map: StateMap, order: int,
                 check_points: int = 2001):
        self.model = model
        self.flat_output = flat_output
        self.order = int(order)
        if self.order < 1:
            raise ValueError(f"order must be >= 1, got {order}")
        if flat_output.smoothstep.smoothness < self.order:
            raise ValueError(f"a C^{flat_output.smoothstep.smoothness} transition cannot give a "
                             f"continuous u_r with relative order {self.order}: raise the "
                             f"smoothstep degree to >= {2 * self.order + 1}")
        self._inverse = inverse
        self._state_map = state_map
        self.duration = flat_output.duration
        t = np.linspace(0.0, self.duration, int(check_points))
        x, u = self.state(t), self.input(t)
        self._check_inside("x_r", x, model.state_bounds, model.state_names)
        self._check_inside("u_r", u, model.input_bounds, model.input_names)
        for end, tt in (("start", 0.0), ("end", self.duration)):
            residual = np.max(np.abs(model.f(self.state(tt), self.input(tt))))
            if residual > 1e-8 * (1.0 + np.max(np.abs(self.state(tt)))):
                raise ValueError(f"the reference {end} is not a steady state: "
                                 f"|f(x_r, u_r)| = {residual:.3g} (Assumption 3.2 iii)")

    @staticmethod
    def _check_inside(name, w, box, names):
        low = np.min(w - box.lower, axis=0)
        high = np.min(box.upper - w, axis=0)
        bad = np.flatnonzero((low <= 0) | (high <= 0))
        if bad.size:
            raise ValueError(f"{name}(t) leaves the interior of its bounds in "
                             f"{[names[i] for i in bad]} (Assumption 3.2): margins to lower "
                             f"{low[bad].tolist()}, to upper {high[bad].tolist()}")

    @property
    def T(self) -> float:
        """End T of the transition: x_r, u_r are constant for t >= T (Assumption 3.2)."""
        return self.duration

    def flat_derivatives(self, t, order: int | None = None) -> np.ndarray:
        """y, ..., y^(order) at t, shape (order+1, *t.shape, ny)."""
        return self.flat_output.derivatives(t, self.order if order is None else order)

    def state_and_input(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(x_r(t), u_r(t)) of shapes (*t.shape, nx), (*t.shape, nu) by the inversion."""
        return self._inverse(self.flat_derivatives(t))

    def state(self, t) -> np.ndarray:
        """x_r(t), shape (*t.shape, nx)."""
        return self.state_and_input(t)[0]

    def input(self, t) -> np.ndarray:
        """u_r(t), shape (*t.shape, nu)."""
        return self.state_and_input(t)[1]

    def state_derivative(self, t) -> np.ndarray:
        """x_r'(t), shape (*t.shape, nx): the state map χ(y, ..., y^(r-1)) differentiated
        along y(t) by first-order jets [y^(i), y^(i+1)]."""
        y = self.flat_derivatives(t)
        t = np.asarray(t, dtype=float)
        jets = [Jet(y[i:i + 2]) for i in range(self.order)]
        out = np.zeros(t.shape + (self.model.nx,))
        for i, comp in enumerate(self._state_map(jets)):
            if isinstance(comp, Jet):
                out[..., i] = np.broadcast_to(comp.c[1], t.shape)
        return out

    def state_from_map(self, t) -> np.ndarray:
        """x_r(t) by the state map alone (a consistency check of `inverse`)."""
        y = self.flat_derivatives(t)
        t = np.asarray(t, dtype=float)
        comps = self._state_map([y[i] for i in range(self.order)])
        return np.stack([np.broadcast_to(np.asarray(c, dtype=float), t.shape) for c in comps],
                        axis=-1)

    def jacobians(self, t) -> tuple[np.ndarray, np.ndarray]:
        """A(t), B(t) of the error system (3.17)/(3.18) along the reference."""
        x, u = self.state_and_input(t)
        return self.model.jacobians(x, u)
