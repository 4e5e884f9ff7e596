"""A plant model written once, as `pydrake.symbolic` expressions, with every derivative generated.

    x = SymbolicPlantModel(x, u, f, h=None, state_bounds=None, input_bounds=None)

takes x' = f(x, u) and y = h(x) (default y = x) and generates, once, what the OCP uses:
f with its Jacobians ∂f/∂x, ∂f/∂u (one compiled function, common subexpressions shared;
f alone a second one),
h with ∂h/∂x, and for the output MPFC (5.19) y' = (∂h/∂x) f with its Jacobians and the
second-order terms of the residuals' curvature (Σ λ_i ∂²h_i/∂x², Σ μ_i ∂²y'_i/∂(x, u)²).
Each is compiled into vectorised numpy (`NumpyFunction`) over leading axes, exactly like
the hand-written models; the second-order functions are compiled on first use.

The SQP's Newton-type Hessian of the shooting constraints (``Hessian.EXACT``) still
differentiates the RK4 sensitivities numerically (`SQPSolver`); their first-order parts
are these generated Jacobians.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from drake_mpfc.bounds import as_box
from drake_mpfc.symbolic import NumpyFunction, ignore_fp_errors, jacobian, system_expressions

from .base import PlantModel

__all__ = ["SymbolicPlantModel"]


def _names(given, vs, name: str) -> tuple[str, ...]:
    names = tuple(v.get_name() for v in vs) if given is None else tuple(map(str, given))
    if len(names) != len(vs):
        raise ValueError(f"{name} must have {len(vs)} entries, got {len(names)}")
    if len(set(names)) != len(names):
        raise ValueError(f"{name} has repeated names: {names}")
    return names


@ignore_fp_errors
def _hessians(es, vs) -> np.ndarray:
    """∂²e_i/∂v_j∂v_k as an object array (len(es), len(vs), len(vs))."""
    return np.array([jacobian(jacobian([e], vs)[0], vs) for e in es], dtype=object)


class SymbolicPlantModel(PlantModel):
    """x' = f(x, u), y = h(x) from expressions, a `PlantModel` like the hand-written ones.

    Args:
        x, u: 1-D arrays of distinct `pydrake.symbolic.Variable` (states, inputs).
        f: nx expressions in x and u.
        h: ny expressions in x only (default: y = x).
        state_bounds, input_bounds: a `Box`, a ``(lower, upper)`` pair (scalars broadcast)
            or None (unbounded).
        state_names, input_names: default: the variables' names.
        name: shown in messages and reprs.

    ``model.system(x0)`` is its Drake `LeafSystem` (`PlantSystem`).
    """

    exact_derivatives = True
    """The Jacobians are generated from the expressions: the problems do not check them."""
    batched_stages = True
    """The RK4 sensitivities find the stage points by f alone (its own compiled function)
    and linearise at all 4 N of them in one call: for the 2-DoF arm (5.21) at 30 nodes
    0.38 instead of 0.61 ms (the median of 60 interleaved calls; one call of the compiled
    f, ∂f/∂x, ∂f/∂u costs 0.11 ms at 30 points and 0.12 ms at 120, f alone 0.03 ms)."""

    def __init__(self, x, u, f, h=None, state_bounds=None, input_bounds=None,
                 state_names=None, input_names=None, name: str = ""):
        super().__init__()
        self.x, self.u, self.f_expr, self.h_expr = system_expressions(x, u, f, h)
        self.nx, self.nu, self.ny = self.x.size, self.u.size, self.h_expr.size
        self.name = str(name)
        self.state_names = _names(state_names, self.x, "state_names")
        self.input_names = _names(input_names, self.u, "input_names")
        self.state_bounds = as_box(state_bounds, self.nx, "state_bounds", self.state_names)
        self.input_bounds = as_box(input_bounds, self.nu, "input_bounds", self.input_names)
        self._w = list(self.x) + list(self.u)
        A, B = jacobian(self.f_expr, self.x), jacobian(self.f_expr, self.u)
        self.C_expr = jacobian(self.h_expr, self.x)
        self._fAB = NumpyFunction(np.concatenate([self.f_expr, A.ravel(), B.ravel()]), self._w)
        self._hC = NumpyFunction(np.concatenate([self.h_expr, self.C_expr.ravel()]), self.x)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.name!r}, nx={self.nx}, nu={self.nu}, "
                f"ny={self.ny})")

    # ---------------------------------------------------------------- evaluation

    def _split(self, values, sizes):
        out, i = [], 0
        lead = values.shape[:-1]
        for shape in sizes:
            n = math.prod(shape)  # np.prod of a tuple costs microseconds per call
            out.append(values[..., i:i + n].reshape(lead + shape))
            i += n
        return out

    def _at(self, x, u) -> np.ndarray:
        x, u = self.broadcast(x, u)
        return np.concatenate([x, u], axis=-1)

    def linearize(self, x, u):
        nx, nu = self.nx, self.nu
        return tuple(self._split(self._fAB(self._at(x, u)), [(nx,), (nx, nx), (nx, nu)]))

    @functools.cached_property
    def _f(self) -> NumpyFunction:
        """f alone, compiled on first use."""
        return NumpyFunction(self.f_expr, self._w)

    def f(self, x, u) -> np.ndarray:
        return self._f(self._at(x, u))

    def jacobians(self, x, u):
        return self.linearize(x, u)[1:]

    def h(self, x) -> np.ndarray:
        return self._hC(x)[..., : self.ny]

    def output_jacobian(self, x) -> np.ndarray:
        values = self._hC(x)
        return values[..., self.ny:].reshape(values.shape[:-1] + (self.ny, self.nx))

    def constant_output_jacobian(self) -> np.ndarray | None:
        """C where every entry of ∂h/∂x is a constant (y = C x + c), else None."""
        if any(e.GetVariables().size() for e in self.C_expr.ravel()):
            return None
        return self.output_jacobian(np.zeros(self.nx))

    # ---------------------------------------------------------------- second order

    @functools.cached_property
    def _output_hessians(self) -> NumpyFunction:
        return NumpyFunction(_hessians(self.h_expr, self.x), self.x)

    @functools.cached_property
    def _output_rate(self) -> tuple[NumpyFunction, NumpyFunction]:
        """(y', ∂y'/∂(x, u)) and ∂²y'_i/∂(x, u)², compiled on first use."""
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            y_dot = self.C_expr.dot(self.f_expr)
            first = np.concatenate([y_dot, jacobian(y_dot, self._w).ravel()])
            return (NumpyFunction(first, self._w),
                    NumpyFunction(_hessians(y_dot, self._w), self._w))

    def output_hessians(self, x) -> np.ndarray:
        return self._output_hessians(np.asarray(x, dtype=float))

    def output_rate(self, x, u):
        ny, nx, nu = self.ny, self.nx, self.nu
        values = self._output_rate[0](self._at(x, u))
        y_dot, J = self._split(values, [(ny,), (ny, nx + nu)])
        return y_dot, J[..., :nx], J[..., nx:]

    def output_rate_curvature(self, x, u, mu) -> np.ndarray:
        return np.einsum("...i,...ijk->...jk", mu, self._output_rate[1](self._at(x, u)))
