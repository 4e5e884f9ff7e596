"""`pydrake.symbolic` expressions compiled into vectorised numpy functions.

- `NumpyFunction` compiles an array of expressions in ordered variables once; calling it
  evaluates all of them over the leading axes of its argument, and its
  `value_and_jacobian` differentiates the compiled program exactly by forward mode,
  batched by levels (`_ForwardPlan`).
- `variables`, `named_variables`, `expression` and `expressions` build and check the
  arrays of variables and expressions the compiler and the symbolic analyses take;
  `variable_ids` and `check_depends_only` say what an expression depends on.
- `is_zero`, `determinant` and `jacobian` are the small algebra the symbolic analyses
  need (identically-zero tests where pydrake does not simplify, determinants of small
  matrices, Jacobians with exact zeros).
- `ignore_fp_errors` silences numpy's spurious floating-point flags raised while numpy
  ufuncs act on expressions.

A lowest layer: it imports numpy and pydrake.symbolic only.
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.symbolic import Expression, ExpressionKind, Variable

__all__ = [
    "NumpyFunction",
    "ignore_fp_errors",
    "variables",
    "named_variables",
    "expression",
    "expressions",
    "variable_ids",
    "check_depends_only",
    "system_expressions",
    "is_zero",
    "determinant",
    "jacobian",
]


_OPS = {
    ExpressionKind.Div: np.divide,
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
    operations (n-ary sums and products as binary chains, squares as products), generated
    as the source of one Python function and compiled; equal operations on equal operands
    are computed once. (pydrake hashes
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
        self._outputs = [self._compile(expression(e)) for e in exprs.reshape(-1)]
        del self._memo
        self._program_fn = self._generate()
        self._plans: dict[tuple[int, ...], _ForwardPlan] = {}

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
        if kind in (ExpressionKind.Add, ExpressionKind.Mul):
            return self._chain(kind, args)
        if kind not in _OPS:
            raise ValueError(f"cannot evaluate {kind} in numpy (expression {e})")
        slots = tuple(self._compile(a) if isinstance(a, Expression) else self._constant(float(a))
                      for a in args)
        if kind == ExpressionKind.Pow and args[1].get_kind() == ExpressionKind.Constant:
            exponent = float(args[1].Evaluate())
            if exponent == 2.0:  # x², x⁻¹ and √x without the general power
                return self._emit(np.multiply, (slots[0], slots[0]))
            if exponent == -1.0:
                return self._emit(np.divide, (self._constant(1.0), slots[0]))
            if exponent == 0.5:
                return self._emit(np.sqrt, (slots[0],))
        return self._emit(_OPS[kind], slots)

    def _chain(self, kind, args) -> int:
        """An n-ary sum or product as a chain of binary operations, without the identity
        (0 in a sum, 1 in a product); a term -t of a sum is subtracted, -1 * t negated."""
        add = kind == ExpressionKind.Add
        identity = 0.0 if add else 1.0
        signed = []  # (sign, slot)
        for a in args:
            a = expression(a)
            if a.get_kind() == ExpressionKind.Constant and float(a.Evaluate()) == identity:
                continue
            sign = 1.0
            if a.get_kind() == ExpressionKind.Mul:
                _, factors = a.Unapply()
                first = expression(factors[0])
                if (first.get_kind() == ExpressionKind.Constant
                        and float(first.Evaluate()) == -1.0 and (add or len(factors) == 2)):
                    sign = -1.0
                    a = _product(factors[1:])
            if not add and a.get_kind() == ExpressionKind.Constant \
                    and float(a.Evaluate()) == -1.0:
                signed.append((-1.0, None))
                continue
            signed.append((sign, self._compile(a)))
        if not add:  # a product: collect the signs of the -1 factors
            negate = sum(1 for sgn, _ in signed if sgn < 0) % 2 == 1
            slots = [slot for _, slot in signed if slot is not None]
            out = slots[0] if slots else self._constant(1.0)
            for slot in slots[1:]:
                out = self._emit(np.multiply, (out, slot))
            return self._emit(np.negative, (out,)) if negate else out
        if not signed:
            return self._constant(0.0)
        positive = [slot for sgn, slot in signed if sgn > 0]
        negative = [slot for sgn, slot in signed if sgn < 0]
        out = positive[0] if positive else self._emit(np.negative, (negative.pop(0),))
        for slot in positive[1:]:
            out = self._emit(np.add, (out, slot))
        for slot in negative:
            out = self._emit(np.subtract, (out, slot))
        return out

    def _emit(self, op, slots: tuple[int, ...]) -> int:
        """The slot of op(*slots), appended to the program once."""
        key = (op, slots)
        if key not in self._memo:
            self._memo[key] = self._new_slot()
            self._program.append((self._memo[key], op, slots))
        return self._memo[key]

    def _generate(self):
        """The program as the source of one Python function of the values and the output
        array, compiled once: locals instead of a list of slots, constants inlined."""
        value_of = {i: repr(c) for c, i in self._constants.items()}
        names = {}

        def ref(i):
            return value_of.get(i, f"s{i}")

        lines = ["def program(w, out):"]
        lines += [f"    s{i} = w[..., {i}]" for i in range(self.n)]
        for out, op, args in self._program:
            names[op.__name__] = op
            lines.append(f"    s{out} = {_call(op, [ref(a) for a in args])}")
        constant = [j for j, i in enumerate(self._outputs) if i in value_of]
        if constant:
            values = [float(value_of[self._outputs[j]]) for j in constant]
            names["_constant_columns"], names["_constant_values"] = constant, values
            lines.append("    out[..., _constant_columns] = _constant_values")
        lines += [f"    out[..., {j}] = s{i}" for j, i in enumerate(self._outputs)
                  if i not in value_of]
        namespace = dict(names)
        exec(compile("\n".join(lines) + "\n", f"<NumpyFunction {self.shape}>", "exec"),
             namespace)
        return namespace["program"]

    def _wrt(self, wrt) -> tuple[int, ...]:
        wrt = tuple(range(self.n)) if wrt is None else tuple(int(k) for k in wrt)
        if len(set(wrt)) != len(wrt) or not all(0 <= k < self.n for k in wrt):
            raise ValueError(f"wrt must be distinct indices of the {self.n} variables, "
                             f"got {wrt}")
        return wrt

    def _check(self, values) -> np.ndarray:
        w = np.asarray(values, dtype=float)
        if w.ndim == 0 or w.shape[-1] != self.n:
            raise ValueError(f"values must have shape (..., {self.n}) for the variables "
                             f"{[v.get_name() for v in self.variables]}, got {w.shape}")
        return w

    def __call__(self, values) -> np.ndarray:
        w = self._check(values)
        lead = w.shape[:-1]
        out = np.empty(lead + (len(self._outputs),))
        self._program_fn(w, out)
        return out.reshape(lead + self.shape)

    def value_and_jacobian(self, values, wrt=None) -> tuple[np.ndarray, np.ndarray]:
        """The values, shape (..., *shape), and their exact derivatives with respect to the
        variables ``wrt`` (indices; default all), shape (..., *shape, len(wrt)), by
        forward-mode differentiation of the compiled program (`_ForwardPlan`, made on
        first use for each ``wrt``)."""
        w = self._check(values)
        wrt = self._wrt(wrt)
        if wrt not in self._plans:
            self._plans[wrt] = _ForwardPlan(self, wrt)
        lead = w.shape[:-1]
        value, jac = self._plans[wrt](w.reshape(-1, self.n))
        return (value.reshape(lead + self.shape),
                jac.reshape(lead + self.shape + (len(wrt),)))


class _ForwardPlan:
    """Forward-mode differentiation of a `NumpyFunction` program, batched by levels.

    Each slot of the program carries its value (P,) and its tangent ∂s/∂w_wrt (L, P) over
    P points. The operations are grouped by their depth in the program and their kind
    (sums and differences together, with signs; products; each other operation by which
    arguments have tangents), and each group is one numpy operation on all its slots: the
    cost of a numpy call is paid once a group (~120 for the UR5's inverse dynamics, of
    ~1480 operations), not once an operation, gathering the arguments' rows between.
    Slots without a tangent (constants, functions of other variables) read a zero row.
    """

    def __init__(self, fn: NumpyFunction, wrt: tuple[int, ...]):
        n, L = fn.n, len(wrt)
        constants = {i: c for c, i in fn._constants.items()}
        depth = dict.fromkeys(list(range(n)) + list(constants), 0)
        tangent = {i: i in wrt for i in depth}
        groups: dict[tuple, list] = {}
        for out, op, args in fn._program:
            depth[out] = 1 + max(depth[a] for a in args)
            tangent[out] = any(tangent[a] for a in args)
            kind = ("sum" if op in (np.add, np.subtract) else "product" if op is np.multiply
                    else (op.__name__, tuple(tangent[a] for a in args)))
            groups.setdefault((depth[out], str(kind)), []).append((out, op, args))
        row = {i: i for i in range(n)}  # value rows: variables, constants, groups
        row.update({i: n + k for k, i in enumerate(constants)})
        self.constants = np.array(list(constants.values()), dtype=float).reshape(-1, 1)
        trow = {v: 1 + k for k, v in enumerate(wrt)}  # tangent rows: zero, units, groups
        rows, trows, self.steps = n + len(constants), 1 + L, []
        for key in sorted(groups, key=lambda k: k[0]):
            # in the order of their arguments' rows: runs of rows are read as slices
            items = sorted(groups[key], key=lambda item: [row[a] for a in item[2]])
            lo, tlo, has = rows, trows, any(tangent[out] for out, _, _ in items)
            for k, (out, _, _) in enumerate(items):
                row[out] = lo + k
                if has:
                    trow[out] = tlo + k
            rows += len(items)
            trows += len(items) if has else 0
            op = items[0][1]
            nargs = len(items[0][2])
            args = [_rows([row[a[k]] for _, _, a in items]) for k in range(nargs)]
            targs = [_rows([trow.get(a[k], 0) for _, _, a in items]) for k in range(nargs)]
            sign = None
            if op in (np.add, np.subtract) and any(o is np.subtract for _, o, _ in items):
                sign = np.array([[-1.0 if o is np.subtract else 1.0] for _, o, _ in items])
            mask = [tangent[a] for a in items[0][2]]
            self.steps.append((op, slice(lo, rows), slice(tlo, trows) if has else None,
                               args, targs, sign, mask))
        self.rows, self.trows, self.n, self.L = rows, trows, n, L
        self.outputs = np.array([row[i] for i in fn._outputs])
        self.toutputs = np.array([trow.get(i, 0) for i in fn._outputs])

    def __call__(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values (P, outputs) and derivatives (P, outputs, L) at the rows of w (P, n)."""
        n, L, P = self.n, self.L, len(w)
        V, T = np.empty((self.rows, P)), np.empty((self.trows, L, P))
        V[:n] = w.T
        V[n:n + len(self.constants)] = self.constants
        T[:1 + L] = 0.0
        T[1 + np.arange(L), np.arange(L)] = 1.0
        for op, out, tout, args, targs, sign, mask in self.steps:
            a = [V[i] for i in args]
            if op is np.add or op is np.subtract:
                if sign is None:
                    np.add(a[0], a[1], out=V[out])
                    if tout is not None:
                        np.add(T[targs[0]], T[targs[1]], out=T[tout])
                else:
                    np.add(a[0], sign * a[1], out=V[out])
                    if tout is not None:
                        np.add(T[targs[0]], sign[:, None] * T[targs[1]], out=T[tout])
                continue
            op(*a, out=V[out])
            if tout is None:
                continue
            if op is np.multiply:
                np.multiply(a[1][:, None], T[targs[0]], out=T[tout])
                T[tout] += a[0][:, None] * T[targs[1]]
                continue
            terms = [p[:, None] * T[t] for p, t, m in
                     zip(_PARTIALS[op](V[out], *a), targs, mask, strict=True) if m]
            np.add(terms[0], terms[1], out=T[tout]) if len(terms) == 2 else \
                np.copyto(T[tout], terms[0])
        return V[self.outputs].T, T[self.toutputs].transpose(2, 0, 1)


def _rows(rows: list[int]):
    """Row indices as a slice where they are a run (a view, not a copy), else an array."""
    if all(b - a == 1 for a, b in zip(rows, rows[1:], strict=False)):
        return slice(rows[0], rows[-1] + 1)
    return np.array(rows)


def _unary(derivative):
    return lambda out, x: (derivative(out, x),)


_PARTIALS = {
    # op -> (value, *arguments) -> the partial derivatives with respect to the arguments
    np.divide: lambda out, x, y: (1.0 / y, -out / y),
    np.power: lambda out, x, y: (y * x ** (y - 1.0), out * np.log(np.where(x > 0, x, 1.0))),
    np.arctan2: lambda out, y, x: (x / (x * x + y * y), -y / (x * x + y * y)),
    np.minimum: lambda out, x, y: ((x <= y) * 1.0, (x > y) * 1.0),
    np.maximum: lambda out, x, y: ((x >= y) * 1.0, (x < y) * 1.0),
    np.negative: _unary(lambda out, x: -np.ones_like(x)),
    np.sqrt: _unary(lambda out, x: 0.5 / out),
    np.sin: _unary(lambda out, x: np.cos(x)),
    np.cos: _unary(lambda out, x: -np.sin(x)),
    np.tan: _unary(lambda out, x: 1.0 + out * out),
    np.exp: _unary(lambda out, x: out),
    np.log: _unary(lambda out, x: 1.0 / x),
    np.arcsin: _unary(lambda out, x: 1.0 / np.sqrt(1.0 - x * x)),
    np.arccos: _unary(lambda out, x: -1.0 / np.sqrt(1.0 - x * x)),
    np.arctan: _unary(lambda out, x: 1.0 / (1.0 + x * x)),
    np.sinh: _unary(lambda out, x: np.cosh(x)),
    np.cosh: _unary(lambda out, x: np.sinh(x)),
    np.tanh: _unary(lambda out, x: 1.0 - out * out),
    np.abs: _unary(lambda out, x: np.sign(x)),
    np.ceil: _unary(lambda out, x: np.zeros_like(x)),
    np.floor: _unary(lambda out, x: np.zeros_like(x)),
}
"""Partial derivatives of the operations a `NumpyFunction` program uses, other than sums,
differences and products (which `_ForwardPlan` does itself)."""


_OPERATORS = {np.add: "+", np.subtract: "-", np.multiply: "*", np.divide: "/"}


def _call(op, args) -> str:
    """The source of op(*args): an operator where there is one (cheaper than a call)."""
    if op in _OPERATORS:
        return f"{args[0]} {_OPERATORS[op]} {args[1]}"
    return f"-{args[0]}" if op is np.negative else f"{op.__name__}({', '.join(args)})"


def _product(factors) -> Expression:
    return functools.reduce(lambda a, b: a * b, map(expression, factors), Expression(1.0))


# ----------------------------------------------------------------- variables and expressions

def ignore_fp_errors(fn):
    """Run fn with numpy's floating-point warnings off: numpy ufuncs on pydrake expressions
    report spurious "invalid value" flags raised inside Drake's C++ code."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return fn(*args, **kwargs)

    return wrapper


def variables(vs, name: str) -> np.ndarray:
    """``vs`` as a 1-D object array of distinct `Variable` objects (``name`` for errors)."""
    vs = list(np.asarray(vs, dtype=object).reshape(-1))
    if not all(isinstance(v, Variable) for v in vs):
        raise TypeError(f"{name} must be pydrake.symbolic.Variable objects")
    if len({v.get_id() for v in vs}) != len(vs):
        raise ValueError(f"{name} has repeated variables: {[v.get_name() for v in vs]}")
    return np.array(vs, dtype=object)


def named_variables(names) -> list[Variable]:
    """One new `Variable` per name, e.g. of a plant's ``state_names``."""
    return [Variable(str(n)) for n in names]


def expression(e) -> Expression:
    """e as an `Expression` (from an expression, a variable or a number)."""
    if isinstance(e, Expression):
        return e
    return Expression(e if isinstance(e, Variable) else float(e))


def expressions(es, name: str) -> np.ndarray:
    """``es`` as a 1-D object array of expressions (numbers allowed; ``name`` for errors)."""
    es = np.asarray(es, dtype=object).reshape(-1)
    try:
        return np.array([expression(e) for e in es], dtype=object)
    except TypeError as err:
        raise TypeError(f"{name} must be symbolic expressions (or numbers): {err}") from None


def variable_ids(e) -> set:
    """The ids of the variables e depends on."""
    return {v.get_id() for v in expression(e).GetVariables()}


def check_depends_only(es, allowed, what: str):
    """Raise ValueError naming the first of ``es`` that depends on a variable not allowed."""
    ids = {v.get_id() for v in allowed}
    for i, e in enumerate(es):
        extra = [v.get_name() for v in expression(e).GetVariables() if v.get_id() not in ids]
        if extra:
            raise ValueError(f"{what}[{i}] = {e} depends on {extra}, which it must not")


def system_expressions(x, u, f, h=None):
    """(x, u, f, h) of a system x' = f(x, u), y = h(x) as checked object arrays.

    x and u: distinct variables, none shared; f: nx expressions in x and u; h: expressions
    in x only (default: y = x). A ValueError names the entry that breaks a rule."""
    x, u = variables(x, "x"), variables(u, "u")
    if x.size < 1 or u.size < 1:
        raise ValueError(f"need at least one state and one input, got {x.size} and {u.size}")
    shared = {v.get_id() for v in x} & {v.get_id() for v in u}
    if shared:
        raise ValueError("x and u share variables: "
                         f"{[v.get_name() for v in x if v.get_id() in shared]}")
    f = expressions(f, "f")
    if f.size != x.size:
        raise ValueError(f"f has {f.size} entries for {x.size} states")
    h = np.array([expression(v) for v in x], dtype=object) if h is None else expressions(h, "h")
    if h.size < 1:
        raise ValueError("h must have at least one entry")
    check_depends_only(f, list(x) + list(u), "f")
    check_depends_only(h, x, "h")
    return x, u, f, h


# ----------------------------------------------------------------- algebra

_ZERO_TEST_POINTS = np.random.default_rng(20120101).normal(size=(8, 64))


def is_zero(e) -> bool:
    """Identically zero: structurally, or (unsimplified cancellations) at 8 random points."""
    e = expression(e)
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


def determinant(m: np.ndarray) -> Expression:
    """det of a small square matrix of expressions (Laplace expansion along the first row)."""
    n = m.shape[0]
    if n == 1:
        return expression(m[0, 0])
    if n == 2:
        return m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    terms = [(-1) ** j * m[0, j] * determinant(np.delete(m[1:], j, axis=1))
             for j in range(n) if not is_zero(m[0, j])]
    return functools.reduce(lambda a, b: a + b, terms, Expression(0.0))


@ignore_fp_errors
def jacobian(es, vs) -> np.ndarray:
    """∂e_i/∂v_j as an object array (len(es), len(vs)); identically zero entries are the
    constant 0 (`is_zero`), so that compiled Jacobians keep their sparsity."""
    es = expressions(es, "es")
    vs = variables(vs, "vs")
    out = np.empty((es.size, vs.size), dtype=object)
    for i, e in enumerate(es):
        for j, v in enumerate(vs):
            d = e.Differentiate(v)
            out[i, j] = Expression(0.0) if is_zero(d) else d
    return out
