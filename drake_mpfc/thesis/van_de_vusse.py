"""The Van de Vusse reactor of Section 4.4.2: the paths P1, P2 and the flat system (4.63).

- `vdv_path_p1`, `vdv_path_p2` are the paths P1 and P2 of Section 4.4.2 in the flat output.
- `VanDeVusseFlat` is the reactor (4.62) with the flat output (4.63) and the implicit
  parametrisation (4.64).
- `van_de_vusse_system` is (4.62) with the flat output (4.63) as a `SymbolicSystem`,
  `van_de_vusse_symbolic_model` `VanDeVusseModel` from it, a `SymbolicPlantModel`.
"""

from __future__ import annotations

import numpy as np

from drake_mpfc.design.flat_systems import FlatSystem, ImplicitEquation
from drake_mpfc.design.symbolic_systems import SymbolicSystem, plant_variables
from drake_mpfc.paths import FunctionPath
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.plants.van_de_vusse import VanDeVusseModel, VanDeVusseParameters
from drake_mpfc.symbolic import ignore_fp_errors

__all__ = ["vdv_path_p1", "vdv_path_p2", "VanDeVusseFlat", "van_de_vusse_system",
           "van_de_vusse_symbolic_model"]

_TABLE_4_1 = VanDeVusseParameters()


def vdv_path_p1(T=110.0, theta0=2.2, theta1=2.69) -> FunctionPath:
    """Van de Vusse P1 (4.4.2): θ ∈ [2.2, 2.69] ↦ (T, θ), flat output y = (T [°C], y2) (4.63)."""
    return FunctionPath(lambda th: (T, th), (theta0, theta1), dim=2, name="Van de Vusse P1")


def vdv_path_p2(
    theta0=110.0, theta1=114.21, c_in=_TABLE_4_1.c_in, k10=_TABLE_4_1.k10, k20=_TABLE_4_1.k20,
    E1=_TABLE_4_1.E1, E2=_TABLE_4_1.E2
) -> FunctionPath:
    """Van de Vusse P2 (4.4.2): θ ∈ [110, 114.21] °C ↦ (θ, 2 sqrt((k1(θ) + c_In k2(θ)) / k1(θ))).

    k_i(T) = k_i0 exp(-E_i / (T + 273.15)); mol/l units (c_In = 5.1 mol/l, k20 = 9.043e9
    l/(mol h)), the defaults from `VanDeVusseParameters`. E1 = 9758.3 K, not the 9578.3 of
    Table 4.1: only this value makes P2(110 °C) ≈ 2.696 meet the end 2.69 of P1.
    """
    T0 = _TABLE_4_1.T0

    def fn(th):
        k1 = k10 * np.exp(-E1 / (th + T0))
        k2 = k20 * np.exp(-E2 / (th + T0))
        return th, 2.0 * np.sqrt((k1 + c_in * k2) / k1)

    return FunctionPath(fn, (theta0, theta1), dim=2, name="Van de Vusse P2")


@ignore_fp_errors
def van_de_vusse_system(model: VanDeVusseModel | None = None) -> SymbolicSystem:
    """The reactor (4.62) with the flat output (4.63), from the parameters of a
    `VanDeVusseModel`:

        c_A' = r_A + (c_In - c_A) u1,  c_B' = r_B - c_B u1                    (4.62a, b)
        T'   = h + α (u2 - T) + (T_In - T) u1                                  (4.62c)
        r_A = -k1 c_A - k2 c_A²,  r_B = k1 (c_A - c_B),
        h = -δ (k1 (c_A H_AB + c_B H_BC) + k2 c_A² H_AD),  k_i = k_i0 exp(-E_i/(T + T_0)),
        y = (T, (c_In - c_A)/c_B)                                              (4.63)
    """
    model = VanDeVusseModel() if model is None else model
    p = model.params
    x, u = plant_variables(model)
    c_A, c_B, T = x
    u1, u2 = u
    k1 = p.k10 * np.exp(-p.E1 / (T + p.T0))
    k2 = p.k20 * np.exp(-p.E2 / (T + p.T0))
    r_A = -k1 * c_A - k2 * c_A**2
    r_B = k1 * (c_A - c_B)
    heat = -p.delta * (k1 * (c_A * p.H_AB + c_B * p.H_BC) + k2 * c_A**2 * p.H_AD)
    f = [r_A + (p.c_in - c_A) * u1,                                 # (4.62a)
         r_B - c_B * u1,                                            # (4.62b)
         heat + p.alpha * (u2 - T) + (p.T_in - T) * u1]             # (4.62c)
    return SymbolicSystem(f, [T, (p.c_in - c_A) / c_B], x, u, name="Van de Vusse (4.62)")


def van_de_vusse_symbolic_model(model: VanDeVusseModel | None = None) -> SymbolicPlantModel:
    """`VanDeVusseModel` from the expressions of `van_de_vusse_system`: (4.62) with the
    flat output (4.63), the bounds of Section 4.4.2 and the model's names."""
    model = VanDeVusseModel() if model is None else model
    return van_de_vusse_system(model).plant_model(model)


class VanDeVusseFlat(FlatSystem):
    """The Van de Vusse reactor (4.62) with the flat output y = (T, (c_In - c_A)/c_B) (4.63).

    y2' = -(r_A + y2 r_B)/c_B does not depend on u, so with c_A = c_In - y2 c_B (4.64b) c_B
    solves G(c_B; T, y2, y2') = y2' c_B + r_A + y2 r_B = 0 (4.64a), a quadratic whose branch
    through the steady states is taken (the smaller c_A). Differentiating G = 0 in time gives
    c_B', and c_B' = r_B - c_B u1 gives u1, affine in y2'' (4.64d); T' from (4.62c) gives u2
    (4.64e). Hence k = (1, 2), k̂ = 2 and the timing law θ''' = v. The parametrisation is
    singular where the quadratic has a double root (G_w = 0).
    """

    orders = (1, 2)
    validity_names = ("real root of (4.64a)", "c_B > 0", "c_A > 0")
    name = "Van de Vusse (4.63)"

    def __init__(self, model: VanDeVusseModel | None = None):
        self.model = VanDeVusseModel() if model is None else model
        self.implicit = ImplicitEquation(self._residual, self._solve, "c_B")

    def _rates(self, T):
        p = self.model.params
        k1 = p.k10 * np.exp(-p.E1 / (T + p.T0))
        k2 = p.k20 * np.exp(-p.E2 / (T + p.T0))
        return k1, k2

    def _residual(self, c_B, Y):
        T, y2, y2d = Y[0][0], Y[1][0], Y[1][1]
        k1, k2 = self._rates(T)
        c_A = self.model.params.c_in - y2 * c_B
        return y2d * c_B - k1 * c_A - k2 * c_A * c_A + y2 * k1 * (c_A - c_B)

    def _quadratic(self, Y):
        """β, the discriminant of k2 c_A² - β c_A + c_In (k1 - ω) = 0, ω = y2'/y2."""
        T, y2, y2d = Y[0][0], Y[1][0], Y[1][1]
        k1, k2 = self._rates(T)
        omega = y2d / y2
        beta = k1 * y2 - omega
        c_in = self.model.params.c_in
        return k1, k2, beta, beta * beta - 4.0 * k2 * c_in * (k1 - omega), omega

    def _solve(self, Y):
        k1, k2, beta, disc, omega = self._quadratic(Y)
        c_in = self.model.params.c_in
        # Smaller root in the cancellation-free form; a negative discriminant (outside the
        # domain) is clipped so that iterates stay finite, the margin reports it.
        c_A = 2.0 * c_in * (k1 - omega) / (beta + np.sqrt(np.maximum(disc, 0.0)))
        return (c_in - c_A) / Y[1][0]

    def validity(self, Y, c_B):
        k1, _, _, disc, _ = self._quadratic(Y)
        y2 = Y[1][0]
        return {"real root of (4.64a)": disc / ((k1 * y2) * (k1 * y2)), "c_B > 0": c_B,
                "c_A > 0": self.model.params.c_in - y2 * c_B}

    def state(self, Y, c_B):
        return (self.model.params.c_in - Y[1][0] * c_B, c_B, Y[0][0])  # (4.64a-c)

    def input(self, Y, c_B):
        p = self.model.params
        T, Td = Y[0][0], Y[0][1]
        y2, y2d, y2dd = Y[1][0], Y[1][1], Y[1][2]
        k1, k2 = self._rates(T)
        k1T = k1 * p.E1 / ((T + p.T0) * (T + p.T0))
        k2T = k2 * p.E2 / ((T + p.T0) * (T + p.T0))
        c_A = p.c_in - y2 * c_B
        G_cA = -k1 - 2.0 * k2 * c_A + y2 * k1  # ∂G/∂c_A with c_B, T, y2 fixed
        G_cB = (y2d - y2 * k1) - y2 * G_cA  # total, through c_A = c_In - y2 c_B
        G_y2 = k1 * (c_A - c_B) - c_B * G_cA
        G_T = -k1T * c_A - k2T * c_A * c_A + y2 * k1T * (c_A - c_B)
        c_Bd = -(G_T * Td + G_y2 * y2d + c_B * y2dd) / G_cB  # d/dt G = 0
        u1 = (k1 * (c_A - c_B) - c_Bd) / c_B  # (4.62b)
        h = -p.delta * (k1 * (c_A * p.H_AB + c_B * p.H_BC) + k2 * c_A * c_A * p.H_AD)
        u2 = T + (Td - h - (p.T_in - T) * u1) / p.alpha  # (4.62c)
        return (u1, u2)
