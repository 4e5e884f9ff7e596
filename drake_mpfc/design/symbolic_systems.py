"""Systems (4.1), paths (4.2) and the augmented system (4.14) as symbolic expressions.

- `SymbolicSystem` is (4.1), x' = f(x, u), y = h(x), as `pydrake.symbolic` expressions
  with compiled numpy maps; `plant_variables` names its variables after a `PlantModel`,
  `SymbolicSystem.plant_model` makes a `SymbolicPlantModel` (generated Jacobians) of it.
- `SymbolicPath` is p(θ) (4.2) as expressions, made from a `FunctionPath` formula.
- `AugmentedSystem` is (4.14): plant, integrator-chain timing law (4.12) and the path
  error e = h(x) - p(θ) as output, optionally with θ (Lemma 4.1) or without (Remark 4.5);
  `drake_mpfc.design.followability.augmented_system` gives it the thesis's defaults.
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.symbolic import Expression, Variable

from drake_mpfc.bounds import Box
from drake_mpfc.paths import FunctionPath
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.symbolic import (
    NumpyFunction,
    check_depends_only,
    expression,
    expressions,
    ignore_fp_errors,
    is_zero,
    named_variables,
    system_expressions,
)

__all__ = [
    "SymbolicSystem",
    "SymbolicPath",
    "AugmentedSystem",
    "plant_variables",
]


class SymbolicSystem:
    """The system (4.1), x' = f(x, u), y = h(x), as `pydrake.symbolic` expressions.

    f (nx,) may depend on x and u, h (ny,) on x only. ``f_numeric(x, u)`` and
    ``h_numeric(x)`` are the compiled, vectorised maps.
    """

    def __init__(self, f, h, x, u, name: str = ""):
        self.x, self.u, self.f, self.h = system_expressions(x, u, f, h)
        self.nx, self.nu, self.ny = len(self.x), len(self.u), len(self.h)
        self.name = name
        self.state_names = tuple(v.get_name() for v in self.x)
        self.input_names = tuple(v.get_name() for v in self.u)
        self._f_num = NumpyFunction(self.f, list(self.x) + list(self.u))
        self._h_num = NumpyFunction(self.h, self.x)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, nx={self.nx}, nu={self.nu}, ny={self.ny})"

    @ignore_fp_errors
    def lie_derivative(self, phi) -> Expression:
        """L_f φ = (∂φ/∂x) f(x, u) of a function φ(x) (Def. 4.2)."""
        grad = expression(phi).Jacobian(self.x)
        terms = [g * fi for g, fi in zip(grad, self.f) if not is_zero(g)]
        return functools.reduce(lambda a, b: a + b, terms, Expression(0.0))

    def plant_model(self, model=None, h=None, name: str | None = None) -> SymbolicPlantModel:
        """This system as a `SymbolicPlantModel`: f with generated derivatives, output ``h``
        (expressions in this system's x, or a function of x returning them; default: this
        system's h), and the bounds and names of ``model``,
        a hand-written `PlantModel` of the same nx and nu (None: unbounded, the variables'
        names). ``name`` defaults to this system's."""
        kwargs = {}
        if model is not None:
            if (model.nx, model.nu) != (self.nx, self.nu):
                raise ValueError(f"{type(model).__name__} has nx = {model.nx}, nu = {model.nu};"
                                 f" this system nx = {self.nx}, nu = {self.nu}")
            kwargs = dict(
                state_bounds=Box(model.state_bounds.lower.copy(), model.state_bounds.upper.copy()),
                input_bounds=Box(model.input_bounds.lower.copy(), model.input_bounds.upper.copy()),
                state_names=model.state_names, input_names=model.input_names)
        if callable(h):
            h = h(self.x)
        return SymbolicPlantModel(self.x, self.u, self.f, self.h if h is None else h,
                                  name=self.name if name is None else name, **kwargs)

    def f_numeric(self, x, u) -> np.ndarray:
        x, u = self._split_check(x, u)
        return self._f_num(np.concatenate([x, u], axis=-1))

    def h_numeric(self, x) -> np.ndarray:
        return self._h_num(x)

    def _split_check(self, x, u):
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.nx or u.ndim == 0 or u.shape[-1] != self.nu:
            raise ValueError(f"x must have shape (..., {self.nx}) and u (..., {self.nu}), "
                             f"got {x.shape} and {u.shape}")
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        return np.broadcast_to(x, lead + (self.nx,)), np.broadcast_to(u, lead + (self.nu,))


def plant_variables(model) -> tuple[list[Variable], list[Variable]]:
    """(x, u): one variable per name in the ``state_names`` and ``input_names`` of a
    `PlantModel`, to write its f and h symbolically."""
    return named_variables(model.state_names), named_variables(model.input_names)


class SymbolicPath:
    """A path p(θ) (4.2) as expressions in one variable θ (θ not restricted to a domain).

    ``derivative(k)`` is p^(k) symbolically, ``at(w, k)`` p^(k)(w) for an expression w, and
    ``derivatives(theta, order)`` the numeric p, ..., p^(order) with the shape convention of
    `drake_mpfc.paths.Path`: (order+1, *theta.shape, dim).
    """

    def __init__(self, p, theta: Variable, name: str = ""):
        if not isinstance(theta, Variable):
            raise TypeError("theta must be a pydrake.symbolic.Variable")
        self.theta = theta
        self._d = [expressions(p, "p")]
        check_depends_only(self._d[0], [theta], "p")
        self.dim = len(self._d[0])
        self.name = name
        self._num: dict[int, NumpyFunction] = {}

    @classmethod
    @ignore_fp_errors
    def from_function_path(cls, path: FunctionPath) -> SymbolicPath:
        """The formula of a `FunctionPath` called with a symbolic θ (its domain is dropped)."""
        theta = Variable("theta")
        try:
            comps = path.fn(Expression(theta))
        except (TypeError, AttributeError) as err:
            raise TypeError(f"the formula of path {path.name!r} cannot be evaluated "
                            f"symbolically: {err}") from None
        return cls(list(comps), theta, name=path.name)

    def __repr__(self) -> str:
        return f"SymbolicPath({self.name!r}, dim={self.dim})"

    def derivative(self, order: int) -> np.ndarray:
        """p^(order)(θ) as expressions, shape (dim,)."""
        if order < 0:
            raise ValueError(f"order must be >= 0, got {order}")
        while len(self._d) <= order:
            self._d.append(np.array([e.Differentiate(self.theta) for e in self._d[-1]]))
        return self._d[order]

    def at(self, w, order: int = 0) -> np.ndarray:
        """p^(order)(w) for an expression or variable w, shape (dim,)."""
        return np.array([e.Substitute(self.theta, expression(w)) for e in self.derivative(order)])

    def derivatives(self, theta, order: int) -> np.ndarray:
        """p, p', ..., p^(order) at θ (numeric), shape (order+1, *np.shape(theta), dim)."""
        if order not in self._num:
            exprs = np.stack([self.derivative(k) for k in range(order + 1)])
            self._num[order] = NumpyFunction(exprs, [self.theta])
        th = np.asarray(theta, dtype=float)
        return np.moveaxis(self._num[order](th[..., None]), -2, 0)

    def __call__(self, theta) -> np.ndarray:
        return self.derivatives(theta, 0)[0]


class AugmentedSystem(SymbolicSystem):
    """The augmented system (4.14): plant, timing law θ^(n_z) = v (4.12) and e = h(x) - p(θ).

    State (x, z) with z = (θ, θ', ..., θ^(n_z - 1)), input (u, v), output e, followed by θ if
    ``theta_output`` (Lemma 4.1) or not (Remark 4.5).
    """

    @ignore_fp_errors
    def __init__(self, plant: SymbolicSystem, path: SymbolicPath, chain_length: int,
                 theta_output: bool):
        if not isinstance(plant, SymbolicSystem) or not isinstance(path, SymbolicPath):
            raise TypeError(f"AugmentedSystem needs a SymbolicSystem and a SymbolicPath, got "
                            f"{type(plant).__name__} and {type(path).__name__}")
        if path.dim != plant.ny:
            raise ValueError(f"path of dimension {path.dim} for {plant.ny} outputs")
        if int(chain_length) < 1:
            raise ValueError(f"chain_length must be >= 1, got {chain_length}")
        self.plant, self.path = plant, path
        self.nz = int(chain_length)
        self.theta_output = bool(theta_output)
        self.z = np.array([Variable("theta" + "'" * i) for i in range(self.nz)], dtype=object)
        self.v = Variable("v")
        e = plant.h - path.at(self.z[0])
        h = list(e) + ([Expression(self.z[0])] if self.theta_output else [])
        f = list(plant.f) + list(self.z[1:]) + [Expression(self.v)]
        super().__init__(f, h, list(plant.x) + list(self.z), list(plant.u) + [self.v],
                         name=f"{plant.name} along {path.name}")

    def state(self, x, z) -> np.ndarray:
        """The augmented state (x, z), shape (..., nx + nz), with shape checks."""
        x, z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.plant.nx or z.ndim == 0 or z.shape[-1] != self.nz:
            raise ValueError(f"x must have shape (..., {self.plant.nx}) and z (..., {self.nz}), "
                             f"got {x.shape} and {z.shape}")
        lead = np.broadcast_shapes(x.shape[:-1], z.shape[:-1])
        x = np.broadcast_to(x, lead + (self.plant.nx,))
        z = np.broadcast_to(z, lead + (self.nz,))
        return np.concatenate([x, z], axis=-1)
