"""Taylor arithmetic against closed forms and finite differences."""

from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from drake_mpfc.jets import Jet, derivative

THETA = np.linspace(0.2, 1.3, 7)


def _fd_check(fn, theta=THETA, order=4, h=1e-5):
    """Each derivative k of fn equals the central difference of derivative k-1."""
    d = fn(Jet.variable(theta, order)).derivatives()
    dp = fn(Jet.variable(theta + h, order)).derivatives()
    dm = fn(Jet.variable(theta - h, order)).derivatives()
    fd = (dp[:-1] - dm[:-1]) / (2 * h)
    scale = 1.0 + np.abs(d[1:]).max(axis=-1, keepdims=True)
    np.testing.assert_array_less(np.abs(fd - d[1:]), np.broadcast_to(1e-6 * scale, fd.shape))
    return d


@pytest.mark.parametrize(
    "fn",
    [
        lambda t: t * t - 3.0 * t + 2.0,
        lambda t: np.exp(np.sin(t)),
        lambda t: np.log(1.0 + t * t) / (2.0 + np.cos(t)),
        lambda t: np.tan(t) + np.arctan(3.0 * t),
        lambda t: np.sqrt(t) * t**2.5 - t**-2 + (1.0 + t) ** (-0.5),
        lambda t: t**t + 2.0**t,
        lambda t: np.abs(t - 2.0) + np.square(t) + np.reciprocal(t) - (+t) + (-t),
    ],
)
def test_derivatives_against_finite_differences(fn):
    _fd_check(fn)


def test_closed_forms():
    t = THETA
    d = np.exp(Jet.variable(t, 5)).derivatives()
    np.testing.assert_allclose(d, np.broadcast_to(np.exp(t), d.shape), rtol=1e-14)
    d = np.sin(2.0 * Jet.variable(t, 4)).derivatives()
    s, c = np.sin(2 * t), np.cos(2 * t)
    np.testing.assert_allclose(d, [s, 2 * c, -4 * s, -8 * c, 16 * s], rtol=1e-12, atol=1e-12)
    d = (Jet.variable(t, 4) ** 3).derivatives()
    np.testing.assert_allclose(d, [t**3, 3 * t**2, 6 * t, 6 + 0 * t, 0 * t], atol=1e-14)


def test_integer_power_exact_at_zero():
    d = (Jet.variable(0.0, 4) ** 3).derivatives()
    np.testing.assert_array_equal(d, [0.0, 0.0, 0.0, 6.0, 0.0])
    d = (Jet.variable(np.zeros(2), 2) ** 0).derivatives()
    np.testing.assert_array_equal(d, [[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])


def test_abs_at_zero_is_right_sided():
    np.testing.assert_array_equal(np.abs(Jet.variable(0.0, 2)).derivatives(), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(np.abs(-Jet.variable(0.0, 2)).derivatives(), [0.0, 1.0, 0.0])


def test_derivative_lowers_order_and_mixing_truncates():
    x = Jet.variable(THETA, 4)
    r = np.sin(x)
    dr = derivative(r)
    assert dr.order == 3
    np.testing.assert_allclose(dr.derivatives(), r.derivatives()[1:], rtol=1e-14)
    assert (r + dr).order == 3
    assert np.all(derivative(2.0) == 0.0)
    with pytest.raises(ValueError):
        Jet.variable(1.0, 0).derivative()


def test_shapes_broadcast_and_indexing():
    x = Jet.variable(np.ones((2, 3)), 2)
    y = x * np.arange(3.0) + np.array([[1.0], [2.0]])
    assert y.shape == (2, 3) and y.c.shape == (3, 2, 3)
    assert x[1].shape == (3,) and x[:, 0].shape == (2,)
    assert (np.float64(2.0) * x).shape == (2, 3)


def test_unsupported_ufunc_raises_type_error():
    with pytest.raises(TypeError):
        np.arcsin(Jet.variable(0.1, 2))
    with pytest.raises(ValueError):
        Jet(np.zeros((0, 3)))


# --- exactness against algorithmic differentiation ------------------------------------------

ORDER = 6


def _reference_derivatives(fn, theta=THETA, order=ORDER):
    """f, f', ..., f^(order) at θ by CasADi's repeated differentiation of fn on a symbol."""
    t = ca.SX.sym("t")
    d = [fn(t)]
    for _ in range(order):
        d.append(ca.jacobian(d[-1], t))
    f = ca.Function("f", [t], d)
    return np.array([[float(v) for v in f(float(th))] for th in theta]).T


def _assert_exact(jet, fn, rtol=1e-12):
    d, ref = jet.derivatives(), _reference_derivatives(fn)
    scale = np.abs(ref).max(axis=1, keepdims=True)  # per order: rounding, not truncation
    np.testing.assert_array_less(np.abs(d - ref), np.broadcast_to(rtol * scale + 1e-300, d.shape))


ARGUMENTS = {  # a linear argument takes the closed forms, a nonlinear one the recurrences
    "linear": lambda t: 0.7 * t + 0.4,
    "nonlinear": lambda t: 0.3 * t * t - 0.2 * t + 0.6,
}
FUNCTIONS = {  # f on jets, f on CasADi symbols
    "exp": (np.exp, ca.exp),
    "log": (np.log, ca.log),
    "sqrt": (np.sqrt, ca.sqrt),
    "sin": (np.sin, ca.sin),
    "cos": (np.cos, ca.cos),
    "tan": (np.tan, ca.tan),
    "arctan": (np.arctan, ca.atan),
    "reciprocal": (np.reciprocal, lambda e: 1.0 / e),
    "square": (np.square, lambda e: e * e),
    "power 2.5": (lambda x: x**2.5, lambda e: e**2.5),
    "power -3": (lambda x: x**-3, lambda e: e**-3),
    "power 5": (lambda x: x**5, lambda e: e**5),
    "2 to the": (lambda x: 2.0**x, lambda e: 2.0**e),
}


@pytest.mark.parametrize("argument", list(ARGUMENTS))
@pytest.mark.parametrize("function", list(FUNCTIONS))
def test_functions_exact_against_algorithmic_differentiation(function, argument):
    f, f_ref = FUNCTIONS[function]
    a = ARGUMENTS[argument]
    _assert_exact(f(a(Jet.variable(THETA, ORDER))), lambda t: f_ref(a(t)))


@pytest.mark.parametrize(
    "fn",
    [
        lambda t, m: (0.7 * t + 0.4) * m.sin(t) - m.cos(t) / (1.5 + t * t),
        lambda t, m: (t * t + 1.0) ** (0.5 * t) + 3.0 / m.exp(t),
        lambda t, m: m.log(2.0 - m.cos(t)) * m.arctan(t - 0.5) ** 2 - (1.0 - 2.0 * t) * t,
    ],
)
def test_compositions_exact_against_algorithmic_differentiation(fn):
    ops = SimpleNamespace(sin=ca.sin, cos=ca.cos, exp=ca.exp, log=ca.log, arctan=ca.atan)
    _assert_exact(fn(Jet.variable(THETA, ORDER), np), lambda t: fn(t, ops))
