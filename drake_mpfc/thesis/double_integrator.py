"""The double integrator (3.9) of Example 3.1: output trackability (Definition 3.1)."""

from __future__ import annotations

from pydrake.symbolic import Variable

from drake_mpfc.design.symbolic_systems import SymbolicSystem
from drake_mpfc.symbolic import ignore_fp_errors

__all__ = ["double_integrator_system"]


@ignore_fp_errors
def double_integrator_system() -> SymbolicSystem:
    """The double integrator (3.9) of Example 3.1, y = x1."""
    x, u = [Variable("x1"), Variable("x2")], [Variable("u")]
    return SymbolicSystem([x[1], u[0]], [x[0]], x, u, name="double integrator (3.9)")
