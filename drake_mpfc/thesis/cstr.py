"""The CSTR of Section 3.5.5: the set-point change and the weights of the tracking design.

- `cstr_reference` is the reference of Section 3.5.5 by system inversion: c_A from
  `CSTR_C_A_START` to `CSTR_C_A_END` mol/l in `CSTR_TRANSITION` min (Fig. 3.4).
- `CSTR_Q_F`, `CSTR_R_F` are the stage-cost weights, also Q~ of (3.29) and R of (3.21);
  `cstr_riccati` is the design (3.21)-(3.29) with them.
- `cstr_system` is (3.53) with y = x as a `SymbolicSystem`, `cstr_symbolic_model`
  `CstrModel` from it, a `SymbolicPlantModel`.
"""

from __future__ import annotations

import numpy as np

from drake_mpfc.design.reference import FlatOutputTransition, Reference, Smoothstep
from drake_mpfc.design.riccati import RiccatiDesign, design_riccati
from drake_mpfc.design.symbolic_systems import SymbolicSystem, plant_variables
from drake_mpfc.plants.cstr import CstrModel
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.symbolic import ignore_fp_errors

__all__ = ["CSTR_C_A_START", "CSTR_C_A_END", "CSTR_TRANSITION", "CSTR_Q_F", "CSTR_R_F",
           "cstr_reference", "cstr_riccati", "cstr_system", "cstr_symbolic_model"]

CSTR_C_A_START = 0.6
"""c_A before the set-point change [mol/l] (steady, T = 344.4 K)."""
CSTR_C_A_END = 0.45
"""c_A after the set-point change [mol/l] (steady, T = 352.8 K)."""
CSTR_TRANSITION = 18.0
"""Length of the set-point change [min]."""
CSTR_Q_F = np.array([[60.7, -6.5], [-6.5, 2.5]])
"""Stage-cost weight Q_F of Section 3.5.5, also Q~ of (3.29)."""
CSTR_R_F = np.array([[1e-3]])
"""Stage-cost weight R_F of Section 3.5.5, also R of (3.21)."""


def cstr_reference(model: CstrModel | None = None, c_A_start: float = CSTR_C_A_START,
                   c_A_end: float = CSTR_C_A_END, duration: float = CSTR_TRANSITION,
                   degree: int = 7) -> Reference:
    """The set-point change of Section 3.5.5: c_A from 0.6 to 0.45 mol/l in 18 min.

    Both ends are steady states, (c_A, T) = (0.6, 344.4) with T_C = 301.7 K and
    (0.45, 352.8) with T_C = 299.2 K. The thesis does not give its transition (only
    Fig. 3.4); any smooth one works, and the default degree-7 smoothstep makes c_A C³,
    so x_r is C² and u_r C¹. Time in minutes.
    """
    model = CstrModel() if model is None else model
    if not isinstance(model, CstrModel):
        raise TypeError(f"model must be a CstrModel, got {type(model).__name__}")
    p = model.params
    dilution = model.dilution

    def inverse(y):
        return model.flat_inverse(y[0, ..., 0], y[1, ..., 0], y[2, ..., 0])

    def state_map(y):
        # (3.53a) gives k = q/V (c_Af - c_A) - c_A', the Arrhenius law then T.
        c_A, c_A_dot = y[0][..., 0], y[1][..., 0]
        k = dilution * (p.c_f - c_A) - c_A_dot
        return [c_A, p.E_over_R / np.log(p.k0 * c_A / k)]

    transition = FlatOutputTransition(c_A_start, c_A_end, duration, Smoothstep(degree))
    return Reference(model, transition, inverse, state_map, order=2)


def cstr_riccati(reference: Reference | None = None, dt: float = 1e-3) -> RiccatiDesign:
    """The design of Section 3.5.5: Q~ = Q_F, R = R_F along the CSTR reference."""
    reference = cstr_reference() if reference is None else reference
    return design_riccati(reference, CSTR_Q_F, CSTR_R_F, dt=dt)


@ignore_fp_errors
def cstr_system(model: CstrModel | None = None) -> SymbolicSystem:
    """The CSTR (3.53) with the output y = x = (c_A, T), from the parameters of a `CstrModel`:

        c_A' = q/V (c_Af - c_A) - k(c_A, T)                                     (3.53a)
        T'   = q/V (T_f - T) + (-ΔH)/(ρ C_p) k(c_A, T) + UA/(V ρ C_p) (T_C - T)  (3.53b)
        k(c_A, T) = k0 exp(-E/(R T)) c_A
    """
    model = CstrModel() if model is None else model
    p = model.params
    x, u = plant_variables(model)
    c_A, T = x
    k = p.k0 * np.exp(-p.E_over_R / T) * c_A
    f = [model.dilution * (p.c_f - c_A) - k,                                    # (3.53a)
         model.dilution * (p.T_f - T) + model.heat_of_reaction * k
         + model.heat_transfer * (u[0] - T)]                                    # (3.53b)
    return SymbolicSystem(f, x, x, u, name="CSTR (3.53)")


def cstr_symbolic_model(model: CstrModel | None = None) -> SymbolicPlantModel:
    """`CstrModel` from the expressions of `cstr_system`: (3.53), y = x, the bounds of
    Section 3.5.5 and the model's names."""
    model = CstrModel() if model is None else model
    return cstr_system(model).plant_model(model)
