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
        k = np.array([factorial(i) for i in range(self.order + 1)], dtype=float)
        return self.c * k.reshape((-1,) + (1,) * (self.c.ndim - 1))

    def derivative(self) -> Jet:
        """The jet of f' (order K-1)."""
        if self.order < 1:
            raise ValueError("the derivative of an order-0 jet is unknown")
        k = np.arange(1, self.order + 1, dtype=float).reshape((-1,) + (1,) * len(self.shape))
        return Jet(k * self.c[1:])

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
        return Jet(-self.c)

    def __pos__(self):
        return self

    def __abs__(self):
        return _abs(self)


def derivative(x) -> Jet | float:
    """d/dθ of a jet (order drops by one); 0 for a constant."""
    return x.derivative() if isinstance(x, Jet) else 0.0 * np.asarray(x, dtype=float)


def _pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Coefficient arrays of a and b at their common order, trailing shapes made broadcastable."""
    orders = [x.order for x in (a, b) if isinstance(x, Jet)]
    order = min(orders)
    out = []
    for x in (a, b):
        if isinstance(x, Jet):
            out.append(x.c[: order + 1])
        else:
            v = np.asarray(x, dtype=float)
            if v.dtype == object:
                raise TypeError("a jet cannot be combined with an object array")
            c = np.zeros((order + 1, *v.shape))
            c[0] = v
            out.append(c)
    nd = max(c.ndim for c in out)
    return tuple(c.reshape(c.shape[:1] + (1,) * (nd - c.ndim) + c.shape[1:]) for c in out)


def _add(a, b):
    x, y = _pair(a, b)
    return Jet(x + y)


def _sub(a, b):
    x, y = _pair(a, b)
    return Jet(x - y)


def _cmul(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Cauchy product (x y)_k = ∑_{j≤k} x_j y_{k-j}."""
    x, y = np.broadcast_arrays(x, y)
    return np.stack([sum(x[j] * y[k - j] for j in range(k + 1)) for k in range(len(x))])


def _cdiv(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(x / y)_k = (x_k - ∑_{1≤j≤k} y_j q_{k-j}) / y_0."""
    x, y = np.broadcast_arrays(x, y)
    q = np.empty_like(x)
    for k in range(len(x)):
        q[k] = (x[k] - sum(y[j] * q[k - j] for j in range(1, k + 1))) / y[0]
    return q


def _mul(a, b):
    return Jet(_cmul(*_pair(a, b)))


def _div(a, b):
    return Jet(_cdiv(*_pair(a, b)))


def _integrate(a: np.ndarray, h: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """Coefficients of f with f(0) = f0 and f' = h a' (k f_k = ∑_{1≤j≤k} j a_j h_{k-j})."""
    f = np.empty_like(a)
    f[0] = f0
    for k in range(1, len(a)):
        f[k] = sum(j * a[j] * h[k - j] for j in range(1, k + 1)) / k
    return f


def _exp(a):
    a = a.c
    e = np.empty_like(a)
    e[0] = np.exp(a[0])
    for k in range(1, len(a)):
        e[k] = sum(j * a[j] * e[k - j] for j in range(1, k + 1)) / k
    return Jet(e)


def _log(a):
    a = a.c
    one = np.zeros_like(a)
    one[0] = 1.0
    return Jet(_integrate(a, _cdiv(one, a), np.log(a[0])))


def _sincos(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s, c = np.empty_like(a), np.empty_like(a)
    s[0], c[0] = np.sin(a[0]), np.cos(a[0])
    for k in range(1, len(a)):
        s[k] = sum(j * a[j] * c[k - j] for j in range(1, k + 1)) / k
        c[k] = -sum(j * a[j] * s[k - j] for j in range(1, k + 1)) / k
    return s, c


def _sin(a):
    return Jet(_sincos(a.c)[0])


def _cos(a):
    return Jet(_sincos(a.c)[1])


def _tan(a):
    s, c = _sincos(a.c)
    return Jet(_cdiv(s, c))


def _arctan(a):
    a = a.c
    one = np.zeros_like(a)
    one[0] = 1.0
    return Jet(_integrate(a, _cdiv(one, one + _cmul(a, a)), np.arctan(a[0])))


def _sqrt(a):
    a = a.c
    s = np.empty_like(a)
    s[0] = np.sqrt(a[0])
    for k in range(1, len(a)):
        s[k] = (a[k] - sum(s[j] * s[k - j] for j in range(1, k))) / (2.0 * s[0])
    return Jet(s)


def _abs(a):
    """|f| = sign(f) f; where f(θ) = 0, the sign of the first nonzero coefficient (right-sided)."""
    sign = np.zeros(a.shape)
    for ck in a.c:
        sign = np.where(sign == 0, np.sign(ck), sign)
    return Jet(sign * a.c)


def _power(a, b):
    if isinstance(b, Jet):  # a^b = exp(b log a)
        return _exp(_mul(b, _log(a) if isinstance(a, Jet) else np.log(np.asarray(a, float))))
    r = np.asarray(b, dtype=float)
    if r.ndim == 0 and float(r).is_integer() and 0 <= r <= 64:  # exact, also where a = 0
        n, result, base = int(r), 1.0, a
        while n:
            if n & 1:
                result = _mul(base, result)
            base, n = _mul(base, base), n >> 1
        return result if isinstance(result, Jet) else _add(0.0 * a, 1.0)
    x, r = _pair(a, r)
    r = r[0]
    p = np.empty(np.broadcast_shapes(x.shape, r.shape))
    p[0] = x[0] ** r
    for k in range(1, len(x)):  # x_0 k p_k = ∑_{1≤j≤k} (r j - (k - j)) x_j p_{k-j}
        p[k] = sum((r * j - (k - j)) * x[j] * p[k - j] for j in range(1, k + 1)) / (k * x[0])
    return Jet(p)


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
