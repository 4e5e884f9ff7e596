"""`pydrake.symbolic` expressions compiled into vectorised numpy functions.

- `NumpyFunction` compiles an array of expressions in ordered variables once; calling it
  evaluates all of them over the leading axes of its argument.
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
        self._jacobian_fns: dict[tuple[int, ...], object] = {}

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

    def _generate_with_jacobian(self, wrt: tuple[int, ...]):
        """The program with forward-mode derivatives with respect to the variables ``wrt``
        (indices): each slot's tangent ∂s/∂w_wrt beside its value, the lanes on a leading
        axis (shape (L, ...) against the value's (...), so values broadcast against
        tangents as they are), by the derivative rule of its operation
        (`_TANGENT_RULES`); slots that depend on no variable of ``wrt`` have none. The
        cost grows with the program, not with the size of expression trees, as symbolic
        differentiation's does."""
        value_of = {i: repr(c) for c, i in self._constants.items()}
        names = {}
        tangent = {i: f"_u{k}" for k, i in enumerate(wrt)}

        def ref(i):
            return value_of.get(i, f"s{i}")

        outputs: dict[int, list[int]] = {}
        for j, i in enumerate(self._outputs):
            outputs.setdefault(i, []).append(j)
        last_use = {a: t for t, (_, _, args) in enumerate(self._program) for a in args}

        def store(i):  # the outputs of slot i
            for j in outputs.pop(i, ()):
                lines.append(f"    out[{j}] = {ref(i)}")
                if i in tangent:
                    lines.append(f"    jac[{j}] = {tangent[i]}")

        lines = ["def program(w, units, out, jac):"]
        lines += [f"    s{i} = w[{i}]" for i in range(self.n)]
        lines += [f"    _u{k} = units[{k}]" for k in range(len(wrt))]
        for t, (out, op, args) in enumerate(self._program):
            names[op.__name__] = op
            lines.append(f"    s{out} = {_call(op, [ref(a) for a in args])}")
            d = _TANGENT_RULES[op](f"s{out}", [ref(a) for a in args],
                                   [tangent.get(a) for a in args])
            if d is not None:
                tangent[out] = f"d{out}"
                lines.append(f"    d{out} = {d}")
            store(out)
            # free what no later operation reads: the working set stays in the caches
            dead = sorted({a for a in args if a >= self.n and last_use[a] == t
                           and a not in value_of})
            if dead:
                lines.append("    del " + ", ".join(
                    [f"s{a}" for a in dead] + [tangent[a] for a in dead if a in tangent]))
        for i in list(outputs):  # variables and constants
            store(i)
        namespace = dict(names, sign=np.sign, sqrt=np.sqrt, where=np.where, log=np.log)
        namespace.update(sin=np.sin, cos=np.cos, cosh=np.cosh, sinh=np.sinh)
        exec(compile("\n".join(lines) + "\n", f"<NumpyFunction jacobian {self.shape}>",
                     "exec"), namespace)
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
        forward-mode differentiation of the compiled program (generated on first use)."""
        w = self._check(values)
        lead = w.shape[:-1]
        out = np.empty((len(self._outputs),) + lead)
        jac = self.columns_with_jacobian(np.moveaxis(w, -1, 0), wrt, out)
        return (np.moveaxis(out, 0, -1).reshape(lead + self.shape),
                np.moveaxis(jac, (0, 1), (-2, -1)).reshape(lead + self.shape + (-1,)))

    def columns_with_jacobian(self, columns, wrt, out, jac_shape=None) -> np.ndarray:
        """The forward-mode program on a sequence of one array per variable (broadcast
        together): the values into ``out`` (``out[j]`` the output j), and returned, the
        derivatives with respect to the variables ``wrt`` (indices, default all), shape
        (outputs, *jac_shape); exact zeros where an output does not depend on them.

        The lanes of the derivatives lead the shape the columns of ``wrt`` broadcast to:
        columns of shape (N,) give derivatives of shape (L, N), the default
        ``jac_shape``; a further column of shape (2, 1, 1) (two values of a variable
        outside ``wrt``) gives values of shape (2, 1, N) and derivatives of shape
        (2, L, N), to be asked for."""
        wrt = self._wrt(wrt)
        if wrt not in self._jacobian_fns:
            self._jacobian_fns[wrt] = self._generate_with_jacobian(wrt)
        if len(columns) != self.n:
            raise ValueError(f"need {self.n} columns, got {len(columns)}")
        shape = np.broadcast_shapes(*(np.shape(c) for c in columns))
        jac_shape = (len(wrt),) + shape if jac_shape is None else tuple(jac_shape)
        own = np.broadcast_shapes(*(np.shape(columns[k]) for k in wrt))
        units = np.eye(len(wrt)).reshape((len(wrt), len(wrt)) + (1,) * len(own))
        jac = np.zeros((len(self._outputs),) + jac_shape)
        self._jacobian_fns[wrt](columns, units, out, jac)
        return jac


_OPERATORS = {np.add: "+", np.subtract: "-", np.multiply: "*", np.divide: "/"}


def _call(op, args) -> str:
    """The source of op(*args): an operator where there is one (cheaper than a call)."""
    if op in _OPERATORS:
        return f"{args[0]} {_OPERATORS[op]} {args[1]}"
    return f"-{args[0]}" if op is np.negative else f"{op.__name__}({', '.join(args)})"


def _sum(*terms) -> str | None:
    """The sum of tangent terms (None: zero) as source, None if all are zero."""
    terms = [t for t in terms if t is not None]
    return " + ".join(f"({t})" for t in terms) if terms else None


def _scaled(factor: str, d: str | None) -> str | None:
    return None if d is None else f"{factor} * {d}"


def _difference(d):
    """The tangent of a - b from those of a and b (None: zero)."""
    if d[1] is None:
        return d[0]
    return f"-{d[1]}" if d[0] is None else f"{d[0]} - {d[1]}"


def _quotient_rule(out, a, d):
    if d[1] is None:
        return None if d[0] is None else f"{d[0]} / {a[1]}"
    db = f"(-{out} / {a[1]}) * {d[1]}"
    return db if d[0] is None else f"({d[0]} - {out} * {d[1]}) / {a[1]}"


def _power_rule(out, a, d):
    (x, y), (dx, dy) = a, d
    return _sum(_scaled(f"({y} * {x} ** ({y} - 1.0))", dx),
                _scaled(f"({out} * log({x}))", dy))


def _minmax_rule(pick_first):
    def rule(out, a, d):
        if d[0] is None and d[1] is None:
            return None
        da, db = (t if t is not None else "0.0" for t in d)
        return f"where({a[0]} {pick_first} {a[1]}, {da}, {db})"
    return rule


_TANGENT_RULES = {
    # rule(out, value sources of the arguments, their tangents) -> tangent source or None;
    # values broadcast against tangents (the lanes lead), factors are formed on values
    np.add: lambda out, a, d: _sum(*d),
    np.subtract: lambda out, a, d: _difference(d),
    np.negative: lambda out, a, d: None if d[0] is None else f"-{d[0]}",
    np.multiply: lambda out, a, d: _sum(_scaled(a[1], d[0]), _scaled(a[0], d[1])),
    np.divide: _quotient_rule,
    np.power: _power_rule,
    np.sqrt: lambda out, a, d: _scaled(f"(0.5 / {out})", d[0]),
    np.sin: lambda out, a, d: _scaled(f"cos({a[0]})", d[0]),
    np.cos: lambda out, a, d: _scaled(f"(-sin({a[0]}))", d[0]),
    np.tan: lambda out, a, d: _scaled(f"(1.0 + {out} ** 2)", d[0]),
    np.exp: lambda out, a, d: _scaled(out, d[0]),
    np.log: lambda out, a, d: None if d[0] is None else f"{d[0]} / {a[0]}",
    np.arctan2: lambda out, a, d: None if d[0] is None and d[1] is None else
    f"({_sum(_scaled(a[1], d[0]), _scaled(f'(-{a[0]})', d[1]))}) / ({a[0]} ** 2 + {a[1]} ** 2)",
    np.arcsin: lambda out, a, d: _scaled(f"(1.0 / sqrt(1.0 - {a[0]} ** 2))", d[0]),
    np.arccos: lambda out, a, d: _scaled(f"(-1.0 / sqrt(1.0 - {a[0]} ** 2))", d[0]),
    np.arctan: lambda out, a, d: _scaled(f"(1.0 / (1.0 + {a[0]} ** 2))", d[0]),
    np.sinh: lambda out, a, d: _scaled(f"cosh({a[0]})", d[0]),
    np.cosh: lambda out, a, d: _scaled(f"sinh({a[0]})", d[0]),
    np.tanh: lambda out, a, d: _scaled(f"(1.0 - {out} ** 2)", d[0]),
    np.abs: lambda out, a, d: _scaled(f"sign({a[0]})", d[0]),
    np.minimum: _minmax_rule("<="),
    np.maximum: _minmax_rule(">="),
    np.ceil: lambda out, a, d: None,
    np.floor: lambda out, a, d: None,
}
"""Forward-mode derivative rules of the operations a `NumpyFunction` program uses."""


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
