"""Truncated Taylor arithmetic (jets) for exact derivatives of paths.

A `Jet` of order K holds the normalised Taylor coefficients c_k = f^(k)(θ)/k!, k = 0..K, of a
function f at points θ of any shape, as an array of shape (K+1, *shape). Arithmetic and the numpy
ufuncs listed in `SUPPORTED_UFUNCS` act on truncated series exactly, by the usual recurrences
(Griewank & Walther, *Evaluating Derivatives*, 2nd ed., ch. 13), vectorised over θ; the only
Python loops run over the order. Mixing jets of different orders truncates to the lower order,
which is what is known of the result; `derivative` lowers the order by one, so a path written
with ρ'(θ) (the car path (5.14)) is evaluated with one extra order.
"""

from __future__ import annotations

from functools import lru_cache
from math import factorial

import numpy as np

__all__ = ["Jet", "SUPPORTED_UFUNCS", "derivative"]


class Jet:
    """Truncated Taylor series ∑_k c[k] t^k of a function at points θ (c of shape (K+1, *shape))."""

    __slots__ = ("c",)

    def __init__(self, coefficients):
        c = np.asarray(coefficients, dtype=float)
        if c.ndim < 1 or c.shape[0] < 1:
            raise ValueError(f"jet coefficients need shape (order+1, *shape), got {c.shape}")
        self.c = c

    @classmethod
    def variable(cls, theta, order: int) -> Jet:
        """The independent variable θ + t, truncated at `order`."""
        theta = np.asarray(theta, dtype=float)
        c = np.zeros((order + 1, *theta.shape))
        c[0] = theta
        if order >= 1:
            c[1] = 1.0
        return cls(c)

    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    @property
    def shape(self) -> tuple[int, ...]:
        return self.c.shape[1:]

    @property
    def value(self) -> np.ndarray:
        return self.c[0]

    def derivatives(self) -> np.ndarray:
        """f, f', ..., f^(K) at θ, shape (K+1, *shape)."""
        return self.c * _factorials(len(self.c), self.c.ndim)

    def derivative(self) -> Jet:
        """The jet of f' (order K-1)."""
        if self.order < 1:
            raise ValueError("the derivative of an order-0 jet is unknown")
        return _jet(self.c[1:] * _k(len(self.c), self.c.ndim)[1:])

    def __getitem__(self, key) -> Jet:
        key = key if isinstance(key, tuple) else (key,)
        return Jet(self.c[(slice(None), *key)])

    def __repr__(self) -> str:
        return f"Jet(order={self.order}, shape={self.shape})"

    # numpy protocol: ufuncs on jets dispatch to the recurrences below.
    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        impl = _UFUNCS.get(ufunc)
        if method != "__call__" or kwargs or impl is None:
            return NotImplemented
        return impl(*inputs)

    def __add__(self, other):
        return _add(self, other)

    def __radd__(self, other):
        return _add(other, self)

    def __sub__(self, other):
        return _sub(self, other)

    def __rsub__(self, other):
        return _sub(other, self)

    def __mul__(self, other):
        return _mul(self, other)

    def __rmul__(self, other):
        return _mul(other, self)

    def __truediv__(self, other):
        return _div(self, other)

    def __rtruediv__(self, other):
        return _div(other, self)

    def __pow__(self, other):
        return _power(self, other)

    def __rpow__(self, other):
        return _power(other, self)

    def __neg__(self):
        return _jet(-self.c)

    def __pos__(self):
        return self

    def __abs__(self):
        return _abs(self)


def derivative(x) -> Jet | float:
    """d/dθ of a jet (order drops by one); 0 for a constant."""
    return x.derivative() if isinstance(x, Jet) else 0.0 * np.asarray(x, dtype=float)


# On the few points of a horizon the cost is the number of numpy calls, not the arithmetic:
# every operation below makes O(1) calls per order (one `vecdot` over the past coefficients),
# a product one gather and one `reduceat`, and a function of a linear argument a_0 + a_1 t
# (θ scaled and shifted) has a closed form.


@lru_cache
def _k(n: int, ndim: int) -> np.ndarray:
    """0, 1, ..., n-1 as a column broadcasting against coefficients with ndim axes."""
    k = np.arange(float(n)).reshape((n,) + (1,) * (ndim - 1))
    k.flags.writeable = False
    return k


@lru_cache
def _factorials(n: int, ndim: int) -> np.ndarray:
    """0!, 1!, ..., (n-1)! as a column like `_k`."""
    f = np.array([factorial(i) for i in range(n)], dtype=float).reshape(_k(n, ndim).shape)
    f.flags.writeable = False
    return f


@lru_cache
def _taylor_exp(n: int, ndim: int, factor: complex) -> np.ndarray:
    """factor^k / k!, the coefficients of exp(factor t), as a column like `_k`."""
    e = np.array([factor**i / factorial(i) for i in range(n)]).reshape(_k(n, ndim).shape)
    e.flags.writeable = False
    return e


@lru_cache
def _cauchy_pairs(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (i, j) with i + j = k, for k = 0..n-1 in turn, and where each k starts."""
    i = np.concatenate([np.arange(k + 1) for k in range(n)])
    return i, np.concatenate([np.arange(k, -1, -1) for k in range(n)]), np.cumsum(np.r_[0, 1:n])


def _vecdot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """∑_j conj(x_j) y_j over the order axis (numpy's vecdot conjugates x)."""
    return np.vecdot(x, y, axis=0)


def _jet(c: np.ndarray) -> Jet:
    """A jet on coefficients computed here (a float array already: no checks)."""
    jet = object.__new__(Jet)
    jet.c = c
    return jet


def _const(v):
    """A non-jet operand as a float or a float array (object arrays raise TypeError)."""
    if isinstance(v, float | int):
        return float(v)
    return np.asarray(v, dtype=float)


def _lift(c: np.ndarray, v) -> np.ndarray:
    """Coefficients c (K+1, *shape) with axes added so that c[k] broadcasts against v."""
    if isinstance(v, float):  # also numpy's 0-d float64
        return c
    extra = v.ndim + 1 - c.ndim
    return c.reshape(c.shape[:1] + (1,) * extra + c.shape[1:]) if extra > 0 else c


def _common(a: Jet, b: Jet) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of two jets at their common order, trailing shapes made broadcastable."""
    n = min(len(a.c), len(b.c))
    x, y = a.c[:n], b.c[:n]
    return (_lift(x, y[0]), _lift(y, x[0])) if x.ndim != y.ndim else (x, y)


def _linear(a: np.ndarray):
    """a_1 if a = a_0 + a_1 t exactly (then f(a)_k = f^(k)(a_0) a_1^k / k!), else None."""
    if len(a) > 2 and np.count_nonzero(a[2:]):
        return None
    return a[1] if len(a) > 1 else 0.0


def _shift(x: np.ndarray, v, fresh: bool = False) -> np.ndarray:
    """x + v for a constant v: only the value moves (x is copied unless fresh)."""
    if isinstance(v, float) or v.ndim == 0:
        c = x if fresh else x.copy()
    else:
        x = _lift(x, v)
        c = np.empty((len(x), *np.broadcast_shapes(x.shape[1:], v.shape)))
        c[...] = x
    c[0] += v
    return c


def _add(a, b, sign: float = 1.0):
    """a + sign b."""
    if isinstance(a, Jet) and isinstance(b, Jet):
        x, y = _common(a, b)
        return _jet(x + y if sign > 0 else x - y)
    if isinstance(a, Jet):
        return _jet(_shift(a.c, sign * _const(b)))
    return _jet(_shift(b.c, _const(a)) if sign > 0 else _shift(-b.c, _const(a), fresh=True))


def _sub(a, b):
    return _add(a, b, -1.0)


def _mul(a, b):
    if not isinstance(a, Jet):
        a, b = b, a
    elif isinstance(b, Jet):
        return _jet(_cmul(*_common(a, b)))
    v = _const(b)
    return _jet(_lift(a.c, v) * v)


def _div(a, b):
    if isinstance(b, Jet):
        if isinstance(a, Jet):
            return _jet(_cdiv(*_common(a, b)))
        v = _const(a)
        return _jet(_lift(_cdiv(None, b.c), v) * v)
    v = _const(b)
    return _jet(_lift(a.c, v) / v)


def _cmul(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Cauchy product (x y)_k = ∑_{j≤k} x_j y_{k-j}: the needed products at once, summed per k."""
    i, j, starts = _cauchy_pairs(len(x))
    return np.add.reduceat(x[i] * y[j], starts, axis=0)


def _cdiv(x: np.ndarray | None, y: np.ndarray) -> np.ndarray:
    """(x / y)_k = (x_k - ∑_{1≤j≤k} y_j q_{k-j}) / y_0; x = None stands for 1."""
    q0 = 1.0 / y[0]
    if x is None and (y1 := _linear(y)) is not None:  # 1 / (y_0 + y_1 t) = q_0 ∑ (-q_0 y_1 t)^k
        return q0 * (-q0 * y1) ** _k(len(y), y.ndim)
    ys = y * q0
    if x is None:
        q = np.zeros(y.shape)
        q[0] = q0
    else:
        q = x * q0
    for k in range(1, len(q)):
        q[k] -= _vecdot(ys[1 : k + 1], q[k - 1 :: -1])
    return q


def _exponential(a: np.ndarray, f0, factor: complex = 1.0) -> np.ndarray:
    """f with f(0) = f0 and f' = factor a' f, i.e. k f_k = factor ∑_{1≤j≤k} j a_j f_{k-j}."""
    n = len(a)
    if (a1 := _linear(a)) is not None:  # f = f_0 exp(factor a_1 t)
        return f0 * _taylor_exp(n, a.ndim, factor) * a1 ** _k(n, a.ndim)
    ja = a * _k(n, a.ndim)
    f = np.empty(a.shape, dtype=f0.dtype)
    f[0] = f0
    for k in range(1, n):
        np.multiply(_vecdot(ja[1 : k + 1], f[k - 1 :: -1]), factor / k, out=f[k, ...])
    return f


def _logarithm(a: np.ndarray, w) -> np.ndarray:
    """m_k = k l_k (k ≥ 1; m_0 unset) of l = log b, where b_k = s a_k for k ≥ 1 and w = s / b_0.

    From b l' = b': m_k = w (k a_k - ∑_{1≤j<k} a_{k-j} m_j), and m_k = -(-w a_1)^k for a linear
    a. With s = 1 this is log a, with s = i it is log(1 + i a) = log sqrt(1 + a²) + i arctan a.
    """
    ks = _k(len(a), a.ndim)
    if (a1 := _linear(a)) is not None:
        return -((-w * a1) ** ks)
    wa = a * w
    m = wa * ks
    if wa.dtype.kind == "c":
        wa = np.conj(wa)  # undo vecdot's conjugation
    for k in range(2, len(a)):
        m[k] -= _vecdot(wa[k - 1 : 0 : -1], m[1:k])
    return m


def _exp(a):
    return _jet(_exponential(a.c, np.exp(a.c[0])))


def _log(a):
    a = a.c
    m = _logarithm(a, 1.0 / a[0])
    m[1:] /= _k(len(a), a.ndim)[1:]
    m[0] = np.log(a[0])
    return _jet(m)


def _sincos(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sin a and cos a as the imaginary and real parts of z = e^{i a}: z' = i a' z."""
    z = _exponential(a, np.exp(1j * a[0]), 1j)
    return z.imag, z.real


def _sin(a):
    return _jet(_sincos(a.c)[0])


def _cos(a):
    return _jet(_sincos(a.c)[1])


def _tan(a):
    return _jet(_cdiv(*_sincos(a.c)))


def _arctan(a):
    a = a.c
    m = _logarithm(a, 1.0 / (a[0] - 1j)).imag  # arctan a = Im log(1 + i a): w = 1 / (a_0 - i)
    m[1:] /= _k(len(a), a.ndim)[1:]
    m[0] = np.arctan(a[0])
    return _jet(m)


def _sqrt(a):
    a = a.c
    s = np.empty(a.shape)
    s[0] = np.sqrt(a[0])
    h = 0.5 / s[0]
    for k in range(1, len(a)):  # 2 s_0 s_k = a_k - ∑_{1≤j<k} s_j s_{k-j}
        s[k] = (a[k] - _vecdot(s[1:k], s[k - 1 : 0 : -1])) * h
    return _jet(s)


def _abs(a):
    """|f| = sign(f) f; where f(θ) = 0, the sign of the first nonzero coefficient (right-sided)."""
    sign = np.zeros(a.shape)
    for ck in a.c:
        sign = np.where(sign == 0, np.sign(ck), sign)
    return _jet(sign * a.c)


def _power(a, b):
    if isinstance(b, Jet):  # a^b = exp(b log a)
        return _exp(_mul(b, _log(a) if isinstance(a, Jet) else np.log(_const(a))))
    r = _const(b)
    if getattr(r, "ndim", 0) == 0 and float(r).is_integer() and 0 <= r <= 64:  # exact at a = 0
        n, result, base = int(r), 1.0, a
        while n:
            if n & 1:
                result = _mul(base, result)
            n >>= 1
            if n:
                base = _mul(base, base)
        return result if isinstance(result, Jet) else _add(0.0 * a, 1.0)
    x = _lift(a.c, r)
    j = _k(len(x), x.ndim)
    p = np.empty((len(x), *np.broadcast_shapes(x.shape[1:], np.shape(r))))
    p[0] = x[0] ** r
    for k in range(1, len(x)):  # x_0 k p_k = ∑_{1≤j≤k} (r j - (k - j)) x_j p_{k-j}
        w = (r * j[1 : k + 1] - j[k - 1 :: -1]) * x[1 : k + 1]
        p[k] = _vecdot(w, p[k - 1 :: -1]) / (k * x[0])
    return _jet(p)


_UFUNCS = {
    np.add: _add,
    np.subtract: _sub,
    np.multiply: _mul,
    np.true_divide: _div,
    np.power: _power,
    np.negative: lambda a: -a,
    np.positive: lambda a: a,
    np.absolute: _abs,
    np.square: lambda a: _mul(a, a),
    np.reciprocal: lambda a: _div(1.0, a),
    np.exp: _exp,
    np.log: _log,
    np.sqrt: _sqrt,
    np.sin: _sin,
    np.cos: _cos,
    np.tan: _tan,
    np.arctan: _arctan,
}
SUPPORTED_UFUNCS = tuple(u.__name__ for u in _UFUNCS)
