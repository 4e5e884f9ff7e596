"""Van de Vusse CSTR (4.62), the feedforward path-following example of Section 4.4.2.

Reactions A -> B -> C and 2A -> D in a stirred tank:

    c_A' = r_A(c_A, T) + (c_In - c_A) u1                                (4.62a)
    c_B' = r_B(c_A, c_B, T) - c_B u1                                    (4.62b)
    T'   = h(c_A, c_B, T) + α (u2 - T) + (T_In - T) u1                  (4.62c)

    r_A = -k1(T) c_A - k2(T) c_A^2,    r_B = k1(T) (c_A - c_B),
    h   = -δ (k1(T) (c_A H_AB + c_B H_BC) + k2(T) c_A^2 H_AD),
    k_i(T) = k_i0 exp(-E_i / (T + T_0)),

with state x = (c_A, c_B) [mol/l] and T [°C], input u = (u1, u2) (normalised flow
rate [1/h], cooling-jacket temperature [°C]), time in hours. The output is the flat
output y = (T, (c_In - c_A)/c_B) (4.63).

Table 4.1 is used with two corrections: E1 = 9758.3 K (the table's 9578.3 is a
typo; only 9758.3 makes P2(110 °C) = 2.696 meet the end 2.69 of P1), and the third
enthalpy is H_AD (the table lists H_AB twice). Concentrations are in mol/l, so
c_In = 5.1 mol/l, k20 = 9.043e9 l/(mol h) and δ = 0.3522 l K/kJ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import Box, check_last_axis, check_parameters
from drake_mpfc.plants.base import PlantModel, PlantSystem


@dataclass(frozen=True)
class VanDeVusseParameters:
    """The parameters of Table 4.1 (corrected), in mol/l, hours and °C."""

    alpha: float = 30.828
    """Heat transfer to the jacket α [1/h]."""
    delta: float = 0.3522
    """δ = 1/(ρ C_p) [l K/kJ] (Table 4.1: 3.522e-4 m^3 K/kJ)."""
    T_in: float = 104.9
    """Feed temperature T_In [°C]."""
    c_in: float = 5.1
    """Feed concentration of A, c_In [mol/l] (Table 4.1: 5.1e3 mol/m^3)."""
    k10: float = 1.287e12
    """Pre-exponential factor of A -> B and B -> C [1/h]."""
    k20: float = 9.043e9
    """Pre-exponential factor of 2A -> D [l/(mol h)] (Table 4.1: 9.043e6 m^3/(mol h))."""
    E1: float = 9758.3
    """Activation temperature of k1 [K] (Table 4.1 misprints 9578.3)."""
    E2: float = 8560.0
    """Activation temperature of k2 [K]."""
    T0: float = 273.15
    """Offset from °C to K [K]."""
    H_AB: float = 4.2
    """Reaction enthalpy of A -> B [kJ/mol]."""
    H_BC: float = -11.0
    """Reaction enthalpy of B -> C [kJ/mol]."""
    H_AD: float = -41.85
    """Reaction enthalpy of 2A -> D [kJ/mol] (Table 4.1 labels it H_AB a second time)."""

    def __post_init__(self):
        check_parameters(self, positive=("alpha", "delta", "c_in", "k10", "k20", "E1", "E2",
                                         "T0"))


class VanDeVusseModel(PlantModel):
    """The Van de Vusse CSTR (4.62) with the flat output (4.63).

    x = (c_A, c_B [mol/l], T [°C]), u = (u1 [1/h], u2 [°C]), y = (T, (c_In - c_A)/c_B);
    time in hours. Bounds from Section 4.4.2: 2 <= c_A <= 10 (c_B and T free),
    u1 >= 0, 106.2 <= u2 <= 115.
    """

    nx = 3
    nu = 2
    ny = 2
    state_names = ("c_A", "c_B", "T")
    input_names = ("u1", "u2")
    parameters_type = VanDeVusseParameters

    def __init__(self, params: VanDeVusseParameters | None = None):
        super().__init__(params)
        self.state_bounds = Box([2.0, -np.inf, -np.inf], [10.0, np.inf, np.inf])
        self.input_bounds = Box([0.0, 106.2], [np.inf, 115.0])

    def k1(self, T) -> np.ndarray:
        """Rate constant k1(T) = k10 exp(-E1/(T + T0)) [1/h], T in °C."""
        p = self.params
        return p.k10 * np.exp(-p.E1 / (np.asarray(T, dtype=float) + p.T0))

    def k2(self, T) -> np.ndarray:
        """Rate constant k2(T) = k20 exp(-E2/(T + T0)) [l/(mol h)], T in °C."""
        p = self.params
        return p.k20 * np.exp(-p.E2 / (np.asarray(T, dtype=float) + p.T0))

    def f(self, x, u) -> np.ndarray:
        """Right-hand side (4.62), shape (..., 3)."""
        x, u = self.broadcast(x, u)
        c_A, c_B, T = x[..., 0], x[..., 1], x[..., 2]
        u1, u2 = u[..., 0], u[..., 1]
        p = self.params
        k1, k2 = self.k1(T), self.k2(T)
        r_A = -k1 * c_A - k2 * c_A**2
        r_B = k1 * (c_A - c_B)
        h = -p.delta * (k1 * (c_A * p.H_AB + c_B * p.H_BC) + k2 * c_A**2 * p.H_AD)
        return np.stack([
            r_A + (p.c_in - c_A) * u1,  # (4.62a)
            r_B - c_B * u1,  # (4.62b)
            h + p.alpha * (u2 - T) + (p.T_in - T) * u1,  # (4.62c)
        ], axis=-1)

    def jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(∂f/∂x, ∂f/∂u) of (4.62), shapes (..., 3, 3) and (..., 3, 2)."""
        x, u = self.broadcast(x, u)
        c_A, c_B, T = x[..., 0], x[..., 1], x[..., 2]
        u1 = u[..., 0]
        p = self.params
        k1, k2 = self.k1(T), self.k2(T)
        k1_T = k1 * p.E1 / (T + p.T0) ** 2  # dk1/dT
        k2_T = k2 * p.E2 / (T + p.T0) ** 2  # dk2/dT
        A = np.empty(x.shape[:-1] + (3, 3))
        A[..., 0, 0] = -k1 - 2.0 * k2 * c_A - u1
        A[..., 0, 1] = 0.0
        A[..., 0, 2] = -k1_T * c_A - k2_T * c_A**2
        A[..., 1, 0] = k1
        A[..., 1, 1] = -k1 - u1
        A[..., 1, 2] = k1_T * (c_A - c_B)
        A[..., 2, 0] = -p.delta * (k1 * p.H_AB + 2.0 * k2 * c_A * p.H_AD)
        A[..., 2, 1] = -p.delta * k1 * p.H_BC
        A[..., 2, 2] = (-p.delta * (k1_T * (c_A * p.H_AB + c_B * p.H_BC)
                                    + k2_T * c_A**2 * p.H_AD) - p.alpha - u1)
        B = np.zeros(x.shape[:-1] + (3, 2))
        B[..., 0, 0] = p.c_in - c_A
        B[..., 1, 0] = -c_B
        B[..., 2, 0] = p.T_in - T
        B[..., 2, 1] = p.alpha
        return A, B

    def h(self, x) -> np.ndarray:
        """Flat output y = (T, (c_In - c_A)/c_B) (4.63), shape (..., 2)."""
        x = check_last_axis(x, self.nx, "x")
        c_A, c_B, T = x[..., 0], x[..., 1], x[..., 2]
        return np.stack([T, (self.params.c_in - c_A) / c_B], axis=-1)

    def output_jacobian(self, x) -> np.ndarray:
        """∂h/∂x of (4.63), shape (..., 2, 3)."""
        x = check_last_axis(x, self.nx, "x")
        c_A, c_B = x[..., 0], x[..., 1]
        C = np.zeros(x.shape[:-1] + (2, 3))
        C[..., 0, 2] = 1.0
        C[..., 1, 0] = -1.0 / c_B
        C[..., 1, 1] = -(self.params.c_in - c_A) / c_B**2
        return C

    def steady_state(self, y) -> tuple[np.ndarray, np.ndarray]:
        """The steady state (x, u) with output y = (T, y2), f(x, u) = 0.

        With c_A = c_In - y2 c_B (4.64b), c_B' = 0 gives u1 = k1 (c_A - c_B)/c_B, and
        c_A' = 0 reduces to k2 c_A^2 - y2 k1 c_A + k1 c_In = 0, whose smaller root is
        the one with c_B > 0 in the operating range; T' = 0 gives u2. Real roots need
        y2 >= 2 sqrt(c_In k2/k1). Vectorised over y of shape (..., 2); returns x of
        shape (..., 3) and u of shape (..., 2). Raises ValueError where no real
        steady state with c_B > 0 exists.
        """
        y = check_last_axis(y, self.ny, "y")
        T, y2 = y[..., 0], y[..., 1]
        p = self.params
        k1, k2 = self.k1(T), self.k2(T)
        discriminant = (y2 * k1) ** 2 - 4.0 * k2 * k1 * p.c_in
        if np.any(~np.isfinite(y)) or np.any(y2 <= 0) or np.any(discriminant < 0):
            raise ValueError("no steady state of (4.62) has this output; "
                             "need y2 >= 2 sqrt(c_In k2(T)/k1(T))")
        # Smaller root in the cancellation-free form 2c/(b + sqrt(b^2 - 4ac)).
        c_A = 2.0 * k1 * p.c_in / (y2 * k1 + np.sqrt(discriminant))
        c_B = (p.c_in - c_A) / y2
        u1 = k1 * (c_A - c_B) / c_B
        h = -p.delta * (k1 * (c_A * p.H_AB + c_B * p.H_BC) + k2 * c_A**2 * p.H_AD)
        u2 = T - (h + (p.T_in - T) * u1) / p.alpha
        return np.stack([c_A, c_B, T], axis=-1), np.stack([u1, u2], axis=-1)


class VanDeVusse(PlantSystem):
    """The Van de Vusse CSTR (4.62) as a continuous-time Drake system (time in hours).

    @system
    name: VanDeVusse
    input_ports:
    - control
    output_ports:
    - state
    - output
    @endsystem

    ``control`` is (u1, u2); ``state`` is (c_A, c_B, T); ``output`` is the flat
    output (4.63). The default initial state is the steady state at the set point
    y_SP1 = (110 °C, 2.2) where P1 starts.
    """

    model_type = VanDeVusseModel

    @staticmethod
    def default_state(model: VanDeVusseModel) -> np.ndarray:
        """The steady state at the set point y_SP1 = (110 °C, 2.2)."""
        return model.steady_state([110.0, 2.2])[0]
