"""Flat systems (Definition 4.3) by their flat parametrisations (4.49), and jet helpers.

`FlatSystem` is a flat system given by its flat parametrisations x = Φ(y, ..., y^(k-1))
(4.49b) and u = Ψ(y, ..., y^(k)) (4.49c), explicit or implicit (`ImplicitEquation`: part of
the state solves a scalar equation, as c_B of the Van de Vusse reactor), with the region
where the parametrisation is valid. `output_derivatives` is (4.53): the time derivatives of
y = p(θ(t)) along a path.

Jet conventions: a flat map receives Y with Y[i][j] = y_i^(j) as numpy arrays or as
`drake_mpfc.jets.Jet` objects (Taylor series in the decision variables, one direction per
variable) and must use numpy ufuncs and arithmetic only, like a `FunctionPath` formula.
`seed_jets`, `taylor_compose`, `taylor_coefficients` and `jet_value` make and read such jets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from drake_mpfc.jets import Jet
from drake_mpfc.plants.base import PlantModel

__all__ = [
    "ImplicitEquation",
    "FlatSystem",
    "output_derivatives",
    "jet_value",
    "taylor_coefficients",
    "seed_jets",
    "taylor_compose",
]


def jet_value(a):
    """The value of a jet (direction 0) or the array itself."""
    return a.c[0, 0] if isinstance(a, Jet) else a


def taylor_coefficients(comp, K: int, D: int, M: int) -> np.ndarray:
    """Taylor coefficients (K+1, D, M) of a component (jet, array or number)."""
    out = np.zeros((K + 1, D, M))
    if isinstance(comp, Jet):
        out[: comp.c.shape[0]] = comp.c[: K + 1]
    else:
        out[0] = np.asarray(comp, dtype=float)
    return out


def seed_jets(values, directions, order: int = 1) -> list:
    """Jets q_i(ε) = values_i + directions[:, i] ε of the given order, shape (D, M).

    values (M, m), directions (D, m): direction d of every jet is row d (the identity gives
    gradients).
    """
    values = np.atleast_2d(values)
    E = np.asarray(directions, dtype=float)
    out = []
    for i in range(values.shape[1]):
        c = np.zeros((order + 1, E.shape[0], values.shape[0]))
        c[0] = values[:, i]
        if order >= 1:
            c[1] = E[:, i][:, None]
        out.append(Jet(c))
    return out


def taylor_compose(d: np.ndarray, delta, K: int):
    """f(θ0 + δ) = Σ_j f^(j)(θ0) δ^j / j! for the rows d[j] = f^(j)(θ0), δ a jet or 0."""
    if not isinstance(delta, Jet) or K == 0:
        return d[0]
    out, power = d[0], 1.0
    for j in range(1, K + 1):
        power = power * delta
        out = out + d[j] * power / math.factorial(j)
    return out


def output_derivatives(P, Z, order: int):
    """y^(k) = d^k/dt^k p(θ(t)), k = 0..order (4.53), by composing Taylor series in t.

    P[i][r] = p_i^(r)(θ), Z[j] = θ^(j) (arrays or jets), r, j = 0..order. With
    δ(t) = Σ_{j>=1} θ^(j) t^j / j!, p_i(θ(t)) = Σ_r p_i^(r)(θ) δ(t)^r / r!, so
    y_i^(k) = k! Σ_{r<=k} p_i^(r) / r! [t^k] δ^r. Returns Y[i][k].
    """
    d = [0.0] + [Z[j] / math.factorial(j) for j in range(1, order + 1)]
    powers = [[1.0] + [0.0] * order]  # powers[r][k] = [t^k] δ^r
    for r in range(1, order + 1):
        prev = powers[-1]
        powers.append([0.0] * r + [sum(d[l] * prev[k - l] for l in range(1, k - r + 2))
                                   for k in range(r, order + 1)])
    return [[math.factorial(k) * sum(Pi[r] * powers[r][k] / math.factorial(r)
                                     for r in range(k + 1)) for k in range(order + 1)]
            for Pi in P]


@dataclass(frozen=True)
class ImplicitEquation:
    """A scalar unknown w of the parametrisation that solves G(w, Y) = 0.

    ``residual(w, Y)`` is G (ufuncs only: it is differentiated by jets), ``solve(Y)`` returns
    w for arrays Y (the branch the system uses). dw/dY = -G_Y / G_w (implicit-function
    theorem); G_w = 0 is a singular parametrisation.
    """

    residual: Callable
    solve: Callable
    name: str = "w"


class FlatSystem:
    """A flat system (Definition 4.3) by its parametrisations Φ (4.49b) and Ψ (4.49c).

    Subclasses set ``model`` (the `PlantModel`), ``orders`` = (k_1, ..., k_ny), the highest
    derivative of each flat output in Ψ, and implement ``state(Y, w)`` and ``input(Y, w)``
    returning nx and nu components; ``implicit`` (an `ImplicitEquation`) or None for
    explicit maps, in which case w is None. ``validity(Y, w)`` returns named margins that are
    > 0 where the parametrisation is valid. The ``*_on_path`` hooks receive the path
    derivatives P and the path state Z as well; a system overrides them where its general
    maps are 0/0 at rest but have a limit along a path (the car's yaw).
    """

    model: PlantModel
    orders: tuple[int, ...]
    implicit: ImplicitEquation | None = None
    validity_names: tuple[str, ...] = ()
    name: str = "flat system"

    @property
    def ny(self) -> int:
        return len(self.orders)

    @property
    def k_hat(self) -> int:
        """k̂ = max k_i (Assumption 4.5)."""
        return max(self.orders)

    def state(self, Y, w):  # pragma: no cover - abstract
        raise NotImplementedError

    def input(self, Y, w):  # pragma: no cover - abstract
        raise NotImplementedError

    def validity(self, Y, w) -> dict:
        return {}

    def output(self, x) -> np.ndarray:
        """The flat output y = h(x) of the state (4.49a)."""
        return self.model.h(x)

    def state_on_path(self, P, Z, Y, w):
        return self.state(Y, w)

    def input_on_path(self, P, Z, Y, w):
        return self.input(Y, w)

    def validity_on_path(self, P, Z, Y, w) -> dict:
        return self.validity(Y, w)

