"""Expressions compiled to numpy: `NumpyFunction` against Drake's own evaluation."""

import numpy as np
import pydrake.symbolic as sym
import pytest
from pydrake.symbolic import Variable

from drake_mpfc.symbolic import NumpyFunction


def test_numpy_function_equals_drake_evaluate():
    a, b = Variable("a"), Variable("b")
    exprs = np.array([[sym.sin(a) * b ** 2 - sym.atan2(a, b) / (1 + a * a),
                       sym.sqrt(1 + b * b) * sym.exp(-a) + sym.abs(a - b) + sym.cos(a) ** 3],
                      [sym.tanh(a) * sym.log(2 + b * b), sym.min(a, b) + sym.max(a, 2 * b)]])
    fn = NumpyFunction(exprs, [a, b])
    w = np.random.default_rng(1).normal(size=(3, 5, 2))
    out = fn(w)
    assert out.shape == (3, 5, 2, 2)
    for idx in np.ndindex(3, 5):
        env = {a: w[idx][0], b: w[idx][1]}
        np.testing.assert_allclose(out[idx], sym.Evaluate(exprs, env), rtol=1e-14, atol=1e-14)
    with pytest.raises(ValueError, match="shape"):
        fn(np.zeros(3))
    with pytest.raises(ValueError, match="depends on"):
        NumpyFunction([a + b], [a])


def test_value_and_jacobian_differentiates_the_compiled_program_exactly():
    """Forward mode on the program equals the compiled symbolic Jacobian, for every
    operation the compiler emits (constants, repeated subexpressions, x⁻¹, x², √x)."""
    from pydrake.symbolic import asin, atan, atan2, cos, cosh, exp, log, sin, sinh, sqrt, tan, tanh
    from pydrake.symbolic import pow as spow

    from drake_mpfc.symbolic import jacobian

    x, y, z = (Variable(n) for n in "xyz")
    es = [x * y + 3.0, x / y - z, sin(x) * cos(y * z), exp(x) * log(y * y + 1.0),
          sqrt(y * y + 2.0) * x, atan2(y, x + 3.0), tanh(z) ** 3, spow(y * y + 1.0, x),
          asin(0.3 * x), atan(x * z), tan(0.5 * z) + sinh(x) - cosh(y), 2.0 + 0.0 * x,
          (x + y) ** 2, -x, 1.0 / (x * y), sin(x) * sin(x) - sin(x)]
    fn = NumpyFunction(np.array(es, dtype=object).reshape(4, 4), [x, y, z])
    exact = NumpyFunction(jacobian(es, [x, y, z]).reshape(4, 4, 3), [x, y, z])
    w = np.random.default_rng(0).uniform(0.2, 1.5, (2, 5, 3))
    value, jac = fn.value_and_jacobian(w)
    assert value.shape == (2, 5, 4, 4) and jac.shape == (2, 5, 4, 4, 3)
    np.testing.assert_array_equal(value, fn(w))
    np.testing.assert_allclose(jac, exact(w), rtol=1e-13, atol=1e-13)


def test_the_jacobian_with_respect_to_some_variables_picks_their_lanes():
    """``wrt`` picks the derivative lanes of the full Jacobian, in its order; an output
    that depends on none of them has exact zeros; a negative base to a constant power is
    differentiated (the exponent's partial, with its logarithm, is not used)."""
    x, y, m = (Variable(n) for n in "xym")
    es = [x * y * m + sym.sin(x), m * m - y / (1.0 + x * x), 2.0 + 0.0 * x, m ** 3, x ** 3]
    fn = NumpyFunction(es, [x, y, m])
    w = np.random.default_rng(2).uniform(-1.5, 1.5, (7, 3))
    value, full = fn.value_and_jacobian(w)
    np.testing.assert_array_equal(value, fn(w))
    value, part = fn.value_and_jacobian(w, wrt=[1, 0])
    assert part.shape == (7, 5, 2)
    np.testing.assert_array_equal(part, full[..., [1, 0]])
    np.testing.assert_array_equal(part[:, 3], 0.0)
    np.testing.assert_allclose(full[:, 4, 0], 3 * w[:, 0] ** 2, rtol=1e-14)
    with pytest.raises(ValueError, match="distinct indices"):
        fn.value_and_jacobian(w, wrt=[0, 0])
