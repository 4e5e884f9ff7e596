"""Path followability (Section 4.3): relative degree, decoupling matrix, exact inputs.

The analysis is symbolic (`pydrake.symbolic`) and the results are handed to numpy:

- `SymbolicSystem` is (4.1), x' = f(x, u), y = h(x), as expressions; `ship_system`,
  `two_link_arm_system`, `car_system` and `double_integrator_system` build the thesis's plants
  from their `PlantModel` parameters (tests check them against `PlantModel.f`).
- `SymbolicPath` is p(θ) (4.2) as expressions, made from a `FunctionPath` formula.
- `augmented_system` builds (4.14): plant, integrator-chain timing law (4.12) and the path
  error e = h(x) - p(θ) as output, optionally with θ (Lemma 4.1) or without (Remark 4.5).
- `relative_degree` computes the vector relative degree (Def. 4.2) by Lie derivatives, the
  decoupling matrix (4.9c)/(4.19) and a function whose zero set is where it is singular;
  `singular_points` lists that set in a region.
- `ExactPathFollowingInputs` solves (4.29): the inputs that keep e ≡ 0 on the zero-path-error
  manifold; `two_link_arm_path_input` is (4.34) of Example 4.2.
- `ShipPathFollowing` is Section 4.3.2 in closed form: (4.39)-(4.47), the zero dynamics, their
  limit cycles and the data of Figs. 4.3 and 4.4.
- `output_trackable` checks Definition 3.1 at one point (Example 3.1, Remark 3.1).

Every derived expression is compiled once into a vectorised numpy function (`NumpyFunction`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from pydrake.symbolic import Expression, ExpressionKind, Variable
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from drake_mpfc.paths import FunctionPath, robot_path, ship_path
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.ship import ShipModel, ShipParameters
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel

__all__ = [
    "NumpyFunction",
    "SymbolicSystem",
    "SymbolicPath",
    "AugmentedSystem",
    "RelativeDegree",
    "SingularDecouplingError",
    "SingularPoints",
    "ExactPathFollowingInputs",
    "ShipPathFollowing",
    "TrackabilityReport",
    "ship_system",
    "two_link_arm_system",
    "car_system",
    "double_integrator_system",
    "symbolic_robot_path",
    "symbolic_ship_path",
    "augmented_system",
    "relative_degree",
    "singular_points",
    "two_link_arm_path_input",
    "output_trackable",
]


# ----------------------------------------------------------------- expressions → numpy

def _sum(*a):
    return functools.reduce(np.add, a)


def _prod(*a):
    return functools.reduce(np.multiply, a)


_OPS = {
    ExpressionKind.Add: _sum, ExpressionKind.Mul: _prod, ExpressionKind.Div: np.divide,
    ExpressionKind.Pow: np.power, ExpressionKind.Atan2: np.arctan2,
    ExpressionKind.Min: np.minimum, ExpressionKind.Max: np.maximum,
    ExpressionKind.Sin: np.sin, ExpressionKind.Cos: np.cos, ExpressionKind.Tan: np.tan,
    ExpressionKind.Asin: np.arcsin, ExpressionKind.Acos: np.arccos,
    ExpressionKind.Atan: np.arctan, ExpressionKind.Sinh: np.sinh, ExpressionKind.Cosh: np.cosh,
    ExpressionKind.Tanh: np.tanh, ExpressionKind.Exp: np.exp, ExpressionKind.Log: np.log,
    ExpressionKind.Sqrt: np.sqrt, ExpressionKind.Abs: np.abs, ExpressionKind.Ceil: np.ceil,
    ExpressionKind.Floor: np.floor,
}


class NumpyFunction:
    """An array of expressions over ordered variables as a vectorised numpy function.

    ``fn(values)`` takes values of shape (..., n) in the order of ``variables`` and returns
    shape (..., *exprs.shape). The expression trees are flattened once into a list of numpy
    operations; equal operations on equal operands are computed once. (pydrake hashes
    expressions by identity, so a shared subtree is walked once per occurrence: compile time
    grows with the size of the tree.)
    """

    def __init__(self, exprs, variables):
        exprs = np.asarray(exprs, dtype=object)
        self.shape = exprs.shape
        self.variables = tuple(variables)
        self.n = len(self.variables)
        self._slot_of_var = {v.get_id(): i for i, v in enumerate(self.variables)}
        self._constants: dict[float, int] = {}
        self._memo: dict[tuple, int] = {}
        self._program: list[tuple[int, object, tuple[int, ...]]] = []
        self._nslots = self.n
        self._outputs = [self._compile(_expr(e)) for e in exprs.reshape(-1)]
        del self._memo

    def _new_slot(self) -> int:
        self._nslots += 1
        return self._nslots - 1

    def _constant(self, c: float) -> int:
        if c not in self._constants:
            self._constants[c] = self._new_slot()
        return self._constants[c]

    def _compile(self, e: Expression) -> int:
        kind = e.get_kind()
        _, args = e.Unapply()
        if kind == ExpressionKind.Constant:
            return self._constant(float(args[0]))
        if kind == ExpressionKind.Var:
            vid = args[0].get_id()
            if vid not in self._slot_of_var:
                raise ValueError(f"expression {e} depends on {args[0]}, not among the variables "
                                 f"{[v.get_name() for v in self.variables]}")
            return self._slot_of_var[vid]
        if kind not in _OPS:
            raise ValueError(f"cannot evaluate {kind} in numpy (expression {e})")
        slots = tuple(self._compile(a) if isinstance(a, Expression) else self._constant(float(a))
                      for a in args)
        key = (kind, slots)
        if key not in self._memo:
            self._memo[key] = self._new_slot()
            op = _OPS[kind]
            if len(slots) == 2 and op in (_sum, _prod):  # the common binary case, no reduce
                op = np.add if op is _sum else np.multiply
            self._program.append((self._memo[key], op, slots))
        return self._memo[key]

    def __call__(self, values) -> np.ndarray:
        w = np.asarray(values, dtype=float)
        if w.ndim == 0 or w.shape[-1] != self.n:
            raise ValueError(f"values must have shape (..., {self.n}) for the variables "
                             f"{[v.get_name() for v in self.variables]}, got {w.shape}")
        slots = [None] * self._nslots
        for i in range(self.n):
            slots[i] = w[..., i]
        for c, i in self._constants.items():
            slots[i] = c
        for out, op, args in self._program:
            slots[out] = op(*(slots[a] for a in args))
        lead = w.shape[:-1]
        out = np.empty(lead + (len(self._outputs),))
        for j, i in enumerate(self._outputs):
            out[..., j] = slots[i]
        return out.reshape(lead + self.shape)


# ----------------------------------------------------------------- helpers

def _symbolic(fn):
    """Run fn with numpy's floating-point warnings off: numpy ufuncs on pydrake expressions
    report spurious "invalid value" flags raised inside Drake's C++ code."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return fn(*args, **kwargs)

    return wrapper


def _variables(vs, name: str) -> np.ndarray:
    vs = list(np.asarray(vs, dtype=object).reshape(-1))
    if not all(isinstance(v, Variable) for v in vs):
        raise TypeError(f"{name} must be pydrake.symbolic.Variable objects")
    if len({v.get_id() for v in vs}) != len(vs):
        raise ValueError(f"{name} has repeated variables: {[v.get_name() for v in vs]}")
    return np.array(vs, dtype=object)


def _expr(e) -> Expression:
    if isinstance(e, Expression):
        return e
    return Expression(e if isinstance(e, Variable) else float(e))


def _expressions(es, name: str) -> np.ndarray:
    es = np.asarray(es, dtype=object).reshape(-1)
    try:
        return np.array([_expr(e) for e in es], dtype=object)
    except TypeError as err:
        raise TypeError(f"{name} must be symbolic expressions (or numbers): {err}") from None


def _ids(e) -> set:
    return {v.get_id() for v in _expr(e).GetVariables()}


def _check_depends_only(es, allowed, what: str):
    ids = {v.get_id() for v in allowed}
    for i, e in enumerate(es):
        extra = [v.get_name() for v in e.GetVariables() if v.get_id() not in ids]
        if extra:
            raise ValueError(f"{what}[{i}] = {e} depends on {extra}, which it must not")


_ZERO_TEST_POINTS = np.random.default_rng(20120101).normal(size=(8, 64))


def _is_zero(e: Expression) -> bool:
    """Identically zero: structurally, or (unsimplified cancellations) at 8 random points."""
    e = _expr(e)
    if e.get_kind() == ExpressionKind.Constant:
        return float(e.Evaluate()) == 0.0
    vs = list(e.GetVariables())
    if len(vs) > _ZERO_TEST_POINTS.shape[1]:
        return False
    for p in _ZERO_TEST_POINTS:
        val = e.Evaluate({v: float(p[i]) for i, v in enumerate(vs)})
        if not abs(val) <= 1e-12:
            return False
    return True


def _determinant(m: np.ndarray) -> Expression:
    """det of a small square matrix of expressions (Laplace expansion along the first row)."""
    n = m.shape[0]
    if n == 1:
        return _expr(m[0, 0])
    if n == 2:
        return m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    terms = [(-1) ** j * m[0, j] * _determinant(np.delete(m[1:], j, axis=1))
             for j in range(n) if not _is_zero(m[0, j])]
    return functools.reduce(lambda a, b: a + b, terms, Expression(0.0))


def _point_text(names, values) -> str:
    return ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, np.asarray(values).reshape(-1)))


# ----------------------------------------------------------------- systems and paths

class SymbolicSystem:
    """The system (4.1), x' = f(x, u), y = h(x), as `pydrake.symbolic` expressions.

    f (nx,) may depend on x and u, h (ny,) on x only. ``f_numeric(x, u)`` and
    ``h_numeric(x)`` are the compiled, vectorised maps.
    """

    def __init__(self, f, h, x, u, name: str = ""):
        self.x = _variables(x, "x")
        self.u = _variables(u, "u")
        if {v.get_id() for v in self.x} & {v.get_id() for v in self.u}:
            raise ValueError("x and u share variables")
        self.f = _expressions(f, "f")
        self.h = _expressions(h, "h")
        self.nx, self.nu, self.ny = len(self.x), len(self.u), len(self.h)
        if self.nx < 1 or self.nu < 1 or self.ny < 1:
            raise ValueError(f"need nx, nu, ny >= 1, got {self.nx}, {self.nu}, {self.ny}")
        if len(self.f) != self.nx:
            raise ValueError(f"f has {len(self.f)} entries for {self.nx} states")
        _check_depends_only(self.f, list(self.x) + list(self.u), "f")
        _check_depends_only(self.h, self.x, "h")
        self.name = name
        self.state_names = tuple(v.get_name() for v in self.x)
        self.input_names = tuple(v.get_name() for v in self.u)
        self._f_num = NumpyFunction(self.f, list(self.x) + list(self.u))
        self._h_num = NumpyFunction(self.h, self.x)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, nx={self.nx}, nu={self.nu}, ny={self.ny})"

    @_symbolic
    def lie_derivative(self, phi) -> Expression:
        """L_f φ = (∂φ/∂x) f(x, u) of a function φ(x) (Def. 4.2)."""
        grad = _expr(phi).Jacobian(self.x)
        terms = [g * fi for g, fi in zip(grad, self.f) if not _is_zero(g)]
        return functools.reduce(lambda a, b: a + b, terms, Expression(0.0))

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


def _plant_variables(model):
    return ([Variable(n) for n in model.state_names], [Variable(n) for n in model.input_names])


@_symbolic
def ship_system(model: ShipModel | None = None) -> SymbolicSystem:
    """The ship (4.6) with output y = (x1, x2), from the parameters of a `ShipModel`."""
    model = ShipModel() if model is None else model
    p = model.params
    x, u = _plant_variables(model)
    c, s = np.cos(x[2]), np.sin(x[2])
    f = [p.w * c - p.L * p.w * x[3] * s, p.w * s + p.L * p.w * x[3] * c, x[3],
         (-x[3] + p.K * u[0]) / p.tau]
    return SymbolicSystem(f, x[:2], x, u, name="ship (4.6)")


@_symbolic
def two_link_arm_system(model: TwoLinkArmModel | None = None) -> SymbolicSystem:
    """The robot (4.31)/(5.21) with y = q (corrected Coriolis matrix, see plants.two_link_arm)."""
    model = TwoLinkArmModel() if model is None else model
    p = model.params
    x, u = _plant_variables(model)
    q1, q2, q1d, q2d = x
    c2 = np.cos(q2)
    b11, b12 = p.b1 + p.b2 * c2, p.b3 + p.b4 * c2
    det = b11 * p.b5 - b12 * b12
    hc = p.c1 * np.sin(q2)
    c12 = np.cos(q1 + q2)
    r1 = u[0] - hc * (2.0 * q1d * q2d + q2d * q2d) - p.g1 * np.cos(q1) - p.g2 * c12
    r2 = u[1] + hc * q1d * q1d - p.g2 * c12
    f = [q1d, q2d, (p.b5 * r1 - b12 * r2) / det, (b11 * r2 - b12 * r1) / det]
    return SymbolicSystem(f, x[:2], x, u, name="two-link arm (4.31)")


@_symbolic
def car_system(model: CarModel | None = None) -> SymbolicSystem:
    """The kinematic car (5.13) with the flat output y = (x1, x2) of Example 4.3.

    Its decoupling matrix [[cos x3, 0], [sin x3, 0]] is singular everywhere: the car is flat
    but has no vector relative degree for this output.
    """
    model = CarModel() if model is None else model
    x, u = _plant_variables(model)
    f = [u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[0] * np.tan(u[1])]
    return SymbolicSystem(f, x[:2], x, u, name="car (5.13)")


@_symbolic
def double_integrator_system() -> SymbolicSystem:
    """The double integrator (3.9) of Example 3.1, y = x1."""
    x, u = [Variable("x1"), Variable("x2")], [Variable("u")]
    return SymbolicSystem([x[1], u[0]], [x[0]], x, u, name="double integrator (3.9)")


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
        self._d = [_expressions(p, "p")]
        _check_depends_only(self._d[0], [theta], "p")
        self.dim = len(self._d[0])
        self.name = name
        self._num: dict[int, NumpyFunction] = {}

    @classmethod
    @_symbolic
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
        return np.array([e.Substitute(self.theta, _expr(w)) for e in self.derivative(order)])

    def derivatives(self, theta, order: int) -> np.ndarray:
        """p, p', ..., p^(order) at θ (numeric), shape (order+1, *np.shape(theta), dim)."""
        if order not in self._num:
            exprs = np.stack([self.derivative(k) for k in range(order + 1)])
            self._num[order] = NumpyFunction(exprs, [self.theta])
        th = np.asarray(theta, dtype=float)
        return np.moveaxis(self._num[order](th[..., None]), -2, 0)

    def __call__(self, theta) -> np.ndarray:
        return self.derivatives(theta, 0)[0]


@functools.lru_cache(maxsize=8)
def symbolic_robot_path(**kwargs) -> SymbolicPath:
    """(5.23) from `drake_mpfc.paths.robot_path` (same formula, same keyword arguments)."""
    return SymbolicPath.from_function_path(robot_path(**kwargs))


@functools.lru_cache(maxsize=8)
def symbolic_ship_path(**kwargs) -> SymbolicPath:
    """(4.48) from `drake_mpfc.paths.ship_path` (same formula, same keyword arguments)."""
    return SymbolicPath.from_function_path(ship_path(**kwargs))


class AugmentedSystem(SymbolicSystem):
    """The augmented system (4.14): plant, timing law θ^(n_z) = v (4.12) and e = h(x) - p(θ).

    State (x, z) with z = (θ, θ', ..., θ^(n_z - 1)), input (u, v), output e, followed by θ if
    ``theta_output`` (Lemma 4.1) or not (Remark 4.5).
    """

    @_symbolic
    def __init__(self, plant: SymbolicSystem, path: SymbolicPath, chain_length: int,
                 theta_output: bool):
        if not isinstance(plant, SymbolicSystem) or not isinstance(path, SymbolicPath):
            raise TypeError("augmented_system needs a SymbolicSystem and a SymbolicPath")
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


def augmented_system(plant: SymbolicSystem, path: SymbolicPath, chain_length: int | None = None,
                     theta_output: bool | None = None) -> AugmentedSystem:
    """(4.14) with the defaults of the thesis.

    Square plants (n_u = n_y): output (e, θ) and θ^(r̂+1) = v (Assumption 4.3, Lemma 4.1).
    One input short (n_y = n_u + 1, the ship): output e only, (u, v) square and θ^(r̂) = v
    (Remark 4.5, (4.37)). r̂ is the largest relative degree of the plant's outputs.
    """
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

    @_symbolic
    def __init__(self, system: SymbolicSystem, max_order: int | None = None):
        self.system = system
        max_order = system.nx if max_order is None else int(max_order)
        r, lie, rows = [], [], []
        for k, hk in enumerate(system.h):
            chain = [hk]
            for i in range(1, max_order + 1):
                chain.append(system.lie_derivative(chain[-1]))
                row = [chain[-1].Differentiate(uj) for uj in system.u]
                row = [Expression(0.0) if _is_zero(d) else d for d in row]
                if not all(_is_zero(d) for d in row):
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
        self.singularity = _determinant(gram)
        order = list(system.x) + list(system.u)
        used = set().union(*(_ids(e) for e in A.reshape(-1)))
        self.variables = tuple(v for v in order if v.get_id() in used)
        self.depends_on_input = any(v.get_id() in used for v in system.u)
        self.identically_singular = _is_zero(self.singularity)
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

    @_symbolic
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
        self.affine = all(_is_zero(d.Differentiate(w)) for d in jac.reshape(-1)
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


def two_link_arm_path_input(x, z, model: TwoLinkArmModel | None = None, path=None) -> np.ndarray:
    """(4.34): u_P = B(q)(p''(θ) θ'² + p'(θ) θ'') + C(q, q') q' + g(q) for z = (θ, θ', θ'').

    The robot's torque that gives q'' = d²p(θ(t))/dt²; from a point with e = e' = 0 it keeps
    e ≡ 0 for every timing v (Example 4.2). Written in x, not in (ξ, η): the printed Φ^-1 and
    (4.34) carry sign slips (x1 = ξ1 + p(η1), and C multiplies q' = ξ2 + p'η2). The Coriolis
    matrix is the corrected one of `TwoLinkArmModel`.
    """
    model = TwoLinkArmModel() if model is None else model
    path = symbolic_robot_path() if path is None else path
    x, z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
    if x.ndim == 0 or x.shape[-1] != 4 or z.ndim == 0 or z.shape[-1] < 3:
        raise ValueError(f"x must have shape (..., 4) and z (..., >= 3), got {x.shape}, {z.shape}")
    d = path.derivatives(z[..., 0], 2)
    qdd = d[2] * z[..., 1, None] ** 2 + d[1] * z[..., 2, None]
    return model.inverse_dynamics(x[..., :2], x[..., 2:], qdd)


# ----------------------------------------------------------------- ship (Section 4.3.2)

@dataclass(frozen=True)
class PhasePortrait:
    """Data of Fig. 4.3: the zero dynamics (4.45a) in the (θ, x3) plane."""

    theta: np.ndarray
    """Grid of θ, shape (n1,)."""
    x3: np.ndarray
    """Grid of x3, shape (n2,)."""
    field: np.ndarray
    """(θ', x3') of (4.45a) at ξ = 0 on the grid, shape (n2, n1, 2) (NaN where δ = 0)."""
    delta: np.ndarray
    """δ(x3, θ) (4.40) on the grid, shape (n2, n1)."""
    singular_curves: list
    """Curves δ = 0 as (m, 2) arrays of (θ, x3): x3 = φ(θ) ± π/2 + 2πk in the x3 range."""
    forward_cycle: np.ndarray
    """The stable oscillation of forward motion (δ > 0), (m, 2) of (θ, x3) on the θ range
    (None if the path's period is unknown)."""
    backward_cycle: np.ndarray
    """The oscillation of backward motion (δ < 0), (m, 2) of (θ, x3) on the θ range."""
    trajectories: list
    """Solutions of (4.45a): (t, eta (k, 2), sign of δ(η(0))) for each start."""


@dataclass(frozen=True)
class NominalSolution:
    """Data of Fig. 4.4: a solution of (4.45a) and the inputs (4.47) along it."""

    t: np.ndarray
    eta: np.ndarray
    """(θ, x3) at t, shape (n, 2)."""
    u: np.ndarray
    """u_P(t) (4.47), the rudder angle [rad]."""
    v: np.ndarray
    """v_P(t) (4.47) = θ''(t)."""
    theta_dot: np.ndarray
    """θ'(t) = w/δ (4.7a)."""
    delta: np.ndarray
    """δ(η(t)) (4.40), > 0 along forward motion."""


class ShipPathFollowing:
    """Path following of the ship, Section 4.3.2, in closed form.

    The augmented ship (4.37) with θ'' = v and e = (x1 - p1(θ), x2 - p2(θ)); coordinates
    ξ = (e1, e1', e2, e2') (4.41), η = (θ, x3) (4.43). ``path`` has
    ``derivatives(theta, order)`` (default: (4.48) as a `SymbolicPath`, θ unbounded);
    ``period`` is the period of p' (needed for the limit cycles; 2π/|c2| for (4.48)).
    All methods are vectorised over leading axes.
    """

    def __init__(self, params: ShipParameters | None = None, path=None, period=None):
        self.params = ShipParameters() if params is None else params
        if not isinstance(self.params, ShipParameters):
            raise TypeError(f"params must be ShipParameters, got {type(self.params).__name__}")
        if path is None:
            path = symbolic_ship_path()
            period = 2.0 * math.pi / 1.5e-3 if period is None else period
        if getattr(path, "dim", None) != 2 or not hasattr(path, "derivatives"):
            raise ValueError("path must be a planar path (dim 2) with derivatives(theta, order)")
        if period is not None and not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be positive and finite, got {period}")
        self.path = path
        self.period = None if period is None else float(period)
        self._cycles: dict[int, np.ndarray] = {}
        p = self.params
        if math.isclose(p.tau, p.L):
            raise ValueError("(4.46) needs τ ≠ L")
        self.gamma = p.L * p.w * p.K / p.tau                                      # (4.39)
        self.a1 = p.w * (p.tau - p.L) / p.tau                                       # (4.46)
        self.a2 = p.K * p.L / (p.tau - p.L)
        self.a3 = p.L * p.tau / (p.tau - p.L)

    def _d(self, theta, order=2):
        return self.path.derivatives(np.asarray(theta, dtype=float), order)

    def delta(self, x3, theta) -> np.ndarray:
        """δ(x3, θ) = p1'(θ) cos x3 + p2'(θ) sin x3 (4.40); A is singular where δ = 0."""
        d1 = self._d(theta, 1)[1]
        return d1[..., 0] * np.cos(x3) + d1[..., 1] * np.sin(x3)

    def decoupling_matrix(self, x3, theta) -> np.ndarray:
        """A(x, z) = [[-γ sin x3, -p1'], [γ cos x3, -p2']] (4.39), shape (..., 2, 2)."""
        d1 = self._d(theta, 1)[1]
        x3, p1, p2 = np.broadcast_arrays(x3, d1[..., 0], d1[..., 1])
        return np.stack([np.stack([-self.gamma * np.sin(x3), -p1], -1),
                         np.stack([self.gamma * np.cos(x3), -p2], -1)], -2)

    def transverse_coordinates(self, x, z):
        """(ξ, η) = Φ~(x, z), (4.41) and (4.43); z = (θ, θ')."""
        x, z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
        p = self.params
        d = self._d(z[..., 0], 1)
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        xi = np.stack([x[..., 0] - d[0][..., 0],
                       p.w * c - p.L * p.w * x[..., 3] * s - d[1][..., 0] * z[..., 1],
                       x[..., 1] - d[0][..., 1],
                       p.w * s + p.L * p.w * x[..., 3] * c - d[1][..., 1] * z[..., 1]], -1)
        return xi, np.stack([z[..., 0], x[..., 2]], -1)

    def inverse(self, xi, eta):
        """(x, z) = Φ~^-1(ξ, η) (4.44), defined where δ(η) ≠ 0."""
        xi, eta = np.asarray(xi, dtype=float), np.asarray(eta, dtype=float)
        p = self.params
        d = self._d(eta[..., 0], 1)
        p1, p2 = d[1][..., 0], d[1][..., 1]
        c, s = np.cos(eta[..., 1]), np.sin(eta[..., 1])
        dl = p1 * c + p2 * s
        x4 = (p1 * (xi[..., 3] - p.w * s) + p2 * (p.w * c - xi[..., 1])) / (p.L * p.w * dl)
        theta_dot = (p.w - xi[..., 1] * c - xi[..., 3] * s) / dl
        x = np.stack([xi[..., 0] + d[0][..., 0], xi[..., 2] + d[0][..., 1], eta[..., 1], x4], -1)
        return x, np.stack([eta[..., 0], theta_dot], -1)

    def internal_dynamics(self, xi, eta) -> np.ndarray:
        """η' = β(ξ, η) (4.45a); at ξ = 0 the zero dynamics, equal to (4.7) of Example 4.1."""
        x, z = self.inverse(xi, eta)
        return np.stack([z[..., 1], x[..., 3]], -1)

    def zero_dynamics(self, eta) -> np.ndarray:
        """(4.45a) at ξ = 0: θ' = w/δ, x3' = (p2' cos x3 - p1' sin x3)/(L δ)."""
        return self.internal_dynamics(np.zeros(np.shape(eta)[:-1] + (4,)), eta)

    def inputs(self, xi, eta, gain=None):
        """(u, v) = A^-1(η)(k_P(ξ, η) + K ξ) (4.47); ξ = 0, K = 0 gives (u_P, v_P).

        Then (ξ2', ξ4') = K ξ (4.45b): K (2, 4) is the transversal feedback after (4.47).
        """
        xi, eta = np.asarray(xi, dtype=float), np.asarray(eta, dtype=float)
        beta = self.internal_dynamics(xi, eta)
        d = self._d(eta[..., 0], 2)
        c, s = np.cos(eta[..., 1]), np.sin(eta[..., 1])
        b1, b2 = beta[..., 0], beta[..., 1]
        k = np.stack([self.a1 * (b2 * s + self.a3 * b2 ** 2 * c) + d[2][..., 0] * b1 ** 2,
                      -self.a1 * (b2 * c - self.a3 * b2 ** 2 * s) + d[2][..., 1] * b1 ** 2], -1)
        if gain is not None:
            k = k + np.einsum("ij,...j->...i", np.asarray(gain, dtype=float).reshape(2, 4), xi)
        p1, p2 = d[1][..., 0], d[1][..., 1]
        dl = p1 * c + p2 * s
        self._check_regular(dl, np.hypot(p1, p2), eta)
        # A^-1 = 1/(γ δ) [[-p2', p1'], [-γ cos x3, -γ sin x3]], det A = γ δ.
        u = (-p2 * k[..., 0] + p1 * k[..., 1]) / (self.gamma * dl)
        v = (-c * k[..., 0] - s * k[..., 1]) / dl
        return u, v

    @staticmethod
    def _check_regular(dl, speed, eta):
        singular = np.asarray(np.abs(dl) <= 1e-12 * speed).reshape(-1)
        if singular.any():
            point = np.broadcast_to(eta, np.shape(dl) + (2,)).reshape(-1, 2)[np.argmax(singular)]
            raise SingularDecouplingError(
                f"decoupling matrix (4.39) singular, δ = 0 (4.40), at "
                f"{_point_text(['theta', 'x3'], point)}")

    def exact_inputs(self, eta):
        """The exact path-following inputs (u_P, v_P) (4.47) on the zero-path-error manifold."""
        return self.inputs(np.zeros(np.shape(eta)[:-1] + (4,)), eta)

    def heading_slope(self, theta, x3) -> np.ndarray:
        """dx3/dθ along the zero dynamics: (p2' cos x3 - p1' sin x3)/(L w), regular at δ = 0."""
        d1 = self._d(theta, 1)[1]
        p = self.params
        return (d1[..., 1] * np.cos(x3) - d1[..., 0] * np.sin(x3)) / (p.L * p.w)

    def tangent_angle(self, theta) -> np.ndarray:
        """φ(θ) = atan2(p2', p1'), the heading of the path; δ = |p'| cos(x3 - φ)."""
        d1 = self._d(theta, 1)[1]
        return np.arctan2(d1[..., 1], d1[..., 0])

    def limit_cycle(self, direction: int = 1, theta0: float = 0.0, num: int = 401,
                    periods: int = 3, rtol: float = 1e-11) -> np.ndarray:
        """The periodic solution of the zero dynamics: (num, 2) of (θ, x3), θ ascending over
        [θ0, θ0 + P] (forward) or [θ0 - P, θ0] (backward), P the path's period.

        direction = +1: forward motion (δ > 0, heading near φ(θ)); -1: backward (δ < 0,
        heading near φ + π). Along (4.45a) x3 depends on θ through ``heading_slope``; that
        scalar ODE is integrated in the direction of motion, where its periodic orbit
        attracts, for ``periods`` periods (the Poincaré map's fixed point), then once more.
        """
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        if self.period is None:
            raise ValueError("limit_cycle needs the period of the path (ShipPathFollowing(period))")
        P = direction * self.period

        def rhs(th, x3):
            return self.heading_slope(th, x3)

        x3 = float(self.tangent_angle(theta0)) + (0.0 if direction == 1 else math.pi)
        for _ in range(int(periods)):
            sol = solve_ivp(rhs, (theta0, theta0 + P), [x3], method="DOP853", rtol=rtol,
                            atol=1e-12)
            change = float(sol.y[0, -1]) - x3
            x3 = float(sol.y[0, -1])
            if abs(change) <= 1e-9:
                break
        else:
            raise RuntimeError(f"no periodic orbit found: x3 changed by {change:.3g} rad over "
                               f"the last of {periods} periods")
        th = np.linspace(theta0, theta0 + P, int(num))
        sol = solve_ivp(rhs, (theta0, theta0 + P), [x3], method="DOP853", rtol=rtol,
                        atol=1e-12, t_eval=th)
        out = np.stack([sol.t, sol.y[0]], -1)
        return out if direction == 1 else out[::-1]

    def _cycle_over(self, theta, direction):
        """The limit cycle's x3 at arbitrary θ (periodic continuation)."""
        if direction not in self._cycles:
            self._cycles[direction] = self.limit_cycle(direction, theta0=0.0, num=2001)
        cyc = self._cycles[direction]
        th_cyc = cyc[:, 0] if direction == 1 else cyc[:, 0] + self.period  # onto [0, P]
        return np.stack([theta, np.interp(np.mod(theta, self.period), th_cyc, cyc[:, 1])], -1)

    def simulate_zero_dynamics(self, eta0, t_final: float, num: int = 501,
                               theta_range=None, rtol: float = 1e-10):
        """Solve (4.45a) at ξ = 0 from η(0) in time; stops early if θ leaves ``theta_range``.

        Returns (t (k,), eta (k, 2)). Raises a `SingularDecouplingError` if δ(η(0)) = 0.
        """
        eta0 = np.asarray(eta0, dtype=float).reshape(2)
        speed = np.linalg.norm(self._d(eta0[0], 1)[1])
        self._check_regular(self.delta(eta0[1], eta0[0]), speed, eta0)
        events = []
        if theta_range is not None:
            lo, hi = theta_range

            def leave(t, e):
                return (e[0] - lo) * (hi - e[0])

            leave.terminal = True
            events.append(leave)
        t_eval = np.linspace(0.0, t_final, int(num))
        sol = solve_ivp(lambda t, e: self.zero_dynamics(e), (0.0, t_final), eta0,
                        method="DOP853", rtol=rtol, atol=1e-9, t_eval=t_eval,
                        events=events or None)
        return sol.t, sol.y.T

    def phase_portrait(self, theta_range=None, x3_range=(-math.pi / 2, 3 * math.pi / 2),
                       grid=(41, 41), starts=None, t_final: float = 3000.0) -> PhasePortrait:
        """The data of Fig. 4.3 (plotting is left to the caller).

        Defaults: θ over two periods from 0, x3 ∈ [-π/2, 3π/2] (holds both cycles), starts at
        θ = period/2 with headings on both sides of δ = 0.
        """
        if theta_range is None:
            if self.period is None:
                raise ValueError("give theta_range (the path's period is unknown)")
            theta_range = (0.0, 2.0 * self.period)
        th = np.linspace(*theta_range, grid[0])
        x3 = np.linspace(*x3_range, grid[1])
        TH, X3 = np.meshgrid(th, x3)
        dl = self.delta(X3, TH)
        with np.errstate(divide="ignore", invalid="ignore"):
            field = self.zero_dynamics(np.stack([TH, X3], -1))
        field[dl == 0] = np.nan
        th_fine = np.linspace(*theta_range, 20 * grid[0])
        phi = self.tangent_angle(th_fine)
        curves = []
        for offset in (math.pi / 2, -math.pi / 2):
            for k in range(-2, 3):
                c = phi + offset + 2 * math.pi * k
                inside = (c >= x3_range[0]) & (c <= x3_range[1])
                if inside.any():
                    curves.append(np.stack([th_fine[inside], c[inside]], -1))
        forward = backward = None
        if self.period is not None:
            forward = self._cycle_over(th_fine, 1)
            backward = self._cycle_over(th_fine, -1)
        if starts is None:
            mid = 0.5 * (theta_range[0] + theta_range[1])
            phi0 = float(self.tangent_angle(mid))
            starts = [(mid, phi0 + a) for a in (-1.2, -0.6, 0.6, 1.2, 2.2, math.pi, 4.1)]
        trajectories = []
        for eta0 in starts:
            t, eta = self.simulate_zero_dynamics(eta0, t_final, theta_range=theta_range)
            trajectories.append((t, eta, int(np.sign(self.delta(eta0[1], eta0[0])))))
        return PhasePortrait(th, x3, field, dl, curves, forward, backward, trajectories)

    def nominal_solution(self, t_final: float = 2000.0, eta0=None, num: int = 2001,
                         rtol: float = 1e-10) -> NominalSolution:
        """The data of Fig. 4.4: η(t) of (4.45a) for δ > 0 and (u_P, v_P) (4.47) along it.

        Default start: on the forward limit cycle at θ = 0.
        """
        if eta0 is None:
            eta0 = self.limit_cycle(1, theta0=0.0, num=2)[0]
        t, eta = self.simulate_zero_dynamics(eta0, t_final, num=num, rtol=rtol)
        u, v = self.exact_inputs(eta)
        return NominalSolution(t, eta, u, v, self.zero_dynamics(eta)[:, 0],
                               self.delta(eta[:, 1], eta[:, 0]))


# ----------------------------------------------------------------- output trackability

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
