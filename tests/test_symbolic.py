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
