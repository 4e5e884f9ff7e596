"""Output trackability (Definition 3.1): Example 3.1, Remark 3.1."""

import pytest
from pydrake.symbolic import Variable

from drake_mpfc.design.symbolic_systems import SymbolicPath, SymbolicSystem
from drake_mpfc.design.trackability import output_trackable
from drake_mpfc.thesis.double_integrator import double_integrator_system


def test_output_trackability_example_3_1():
    system = double_integrator_system()
    t = Variable("t")
    ramp = SymbolicPath([t], t)
    report = output_trackable(system, ramp, 1.0, [1.0, 0.0])
    assert not report and report.relative_degree == (2,)
    assert report.mismatches == ((0, 1, 0.0, 1.0),)
    assert "y1' = 0 ≠ y_r1' = 1" in report.message
    report = output_trackable(system, ramp, 1.0, [1.0, 1.0])
    assert report and report.input == pytest.approx([0.0])
    parabola = SymbolicPath([t * t], t)                       # y_r'' = 2 needs u = 2
    report = output_trackable(system, parabola, 1.0, [1.0, 2.0])
    assert report and report.input == pytest.approx([2.0])
    assert not output_trackable(system, ramp, 1.0, [0.5, 1.0])      # y ≠ y_r


def test_output_trackability_with_an_input_nonlinearity():
    """x' = u + u^3, y = x, y_r = 2t: u + u^3 = 2 has the root u = 1 (Newton's method)."""
    x, u, t = Variable("x"), Variable("u"), Variable("t")
    system = SymbolicSystem([u + u ** 3], [x], [x], [u])
    report = output_trackable(system, SymbolicPath([2 * t], t), 0.0, [0.0])
    assert report and report.input == pytest.approx([1.0], abs=1e-10)
