"""Henson–Seborg CSTR (3.53), the trajectory-tracking example of Section 3.5.5.

An exothermic, irreversible reaction A -> B in a continuously stirred tank reactor:

    c_A' = q/V (c_Af - c_A) - k(c_A, T)                                     (3.53a)
    T'   = q/V (T_f - T) + (-ΔH)/(ρ C_p) k(c_A, T) + UA/(V ρ C_p) (T_C - T)  (3.53b)
    k(c_A, T) = k0 exp(-E/(R T)) c_A

with state x = (c_A, T), input u = T_C (coolant temperature) and time in minutes.
c_A is a flat output: c_A, c_A' give k and hence T, and T' then gives T_C
(`CstrModel.flat_inverse`); this is how the reference of Fig. 3.4 is computed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import Box, check_parameters
from drake_mpfc.plants.base import PlantModel, PlantSystem


@dataclass(frozen=True)
class CstrParameters:
    """The parameters of Table 3.1."""

    q: float = 100.0
    """Feed flow rate [l/min]."""
    V: float = 100.0
    """Reactor volume [l]."""
    c_f: float = 1.0
    """Feed concentration c_Af of A [mol/l]."""
    T_f: float = 350.0
    """Feed temperature [K]."""
    rho: float = 1000.0
    """Density ρ [g/l]."""
    C_p: float = 0.239
    """Heat capacity [J/(g K)]."""
    Delta_H: float = -5e4
    """Heat of reaction ΔH [J/mol] (negative: exothermic; Table 3.1 lists -ΔH = 5e4)."""
    E_over_R: float = 8750.0
    """Activation energy over gas constant E/R [K]."""
    k0: float = 7.2e10
    """Pre-exponential factor [1/min]."""
    UA: float = 5e4
    """Heat transfer coefficient times area [J/(min K)]."""

    def __post_init__(self):
        check_parameters(self, positive=("q", "V", "c_f", "T_f", "rho", "C_p", "E_over_R",
                                         "k0", "UA"))


class CstrModel(PlantModel):
    """The CSTR (3.53): x = (c_A [mol/l], T [K]), u = (T_C [K]), y = x; time in minutes.

    Bounds from Section 3.5.5: 0.1 <= c_A <= 0.9, 300 <= T <= 400, 270 <= T_C <= 350.
    """

    nx = 2
    nu = 1
    ny = 2
    state_names = ("c_A", "T")
    input_names = ("T_C",)
    parameters_type = CstrParameters

    def __init__(self, params: CstrParameters | None = None):
        super().__init__(params)
        self.state_bounds = Box([0.1, 300.0], [0.9, 400.0])
        self.input_bounds = Box([270.0], [350.0])

    # Groups of parameters that appear in (3.53).
    @property
    def dilution(self) -> float:
        """q/V [1/min]."""
        return self.params.q / self.params.V

    @property
    def heat_of_reaction(self) -> float:
        """(-ΔH)/(ρ C_p) [K l/mol]."""
        p = self.params
        return -p.Delta_H / (p.rho * p.C_p)

    @property
    def heat_transfer(self) -> float:
        """UA/(V ρ C_p) [1/min]."""
        p = self.params
        return p.UA / (p.V * p.rho * p.C_p)

    def rate(self, c_A, T) -> np.ndarray:
        """Reaction rate k(c_A, T) = k0 exp(-E/(R T)) c_A [mol/(l min)]."""
        p = self.params
        return p.k0 * np.exp(-p.E_over_R / np.asarray(T, dtype=float)) * c_A

    def f(self, x, u) -> np.ndarray:
        """Right-hand side (3.53), shape (..., 2)."""
        x, u = self.broadcast(x, u)
        c_A, T, T_C = x[..., 0], x[..., 1], u[..., 0]
        p = self.params
        k = self.rate(c_A, T)
        dc_A = self.dilution * (p.c_f - c_A) - k  # (3.53a)
        dT = (self.dilution * (p.T_f - T) + self.heat_of_reaction * k
              + self.heat_transfer * (T_C - T))  # (3.53b)
        return np.stack([dc_A, dT], axis=-1)

    def jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(∂f/∂x, ∂f/∂u) of (3.53), shapes (..., 2, 2) and (..., 2, 1)."""
        x, u = self.broadcast(x, u)
        c_A, T = x[..., 0], x[..., 1]
        p = self.params
        k_c = p.k0 * np.exp(-p.E_over_R / T)  # ∂k/∂c_A
        k_T = k_c * c_A * p.E_over_R / T**2  # ∂k/∂T
        A = np.empty(x.shape[:-1] + (2, 2))
        A[..., 0, 0] = -self.dilution - k_c
        A[..., 0, 1] = -k_T
        A[..., 1, 0] = self.heat_of_reaction * k_c
        A[..., 1, 1] = -self.dilution + self.heat_of_reaction * k_T - self.heat_transfer
        B = np.zeros(x.shape[:-1] + (2, 1))
        B[..., 1, 0] = self.heat_transfer
        return A, B

    def flat_inverse(self, c_A, c_A_dot=0.0, c_A_ddot=0.0) -> tuple[np.ndarray, np.ndarray]:
        """State and input along a flat-output trajectory c_A(t) by inversion of (3.53).

        From (3.53a), k = q/V (c_Af - c_A) - c_A'; the Arrhenius law gives
        T = (E/R) / ln(k0 c_A / k); differentiating ln k = ln k0 - E/(R T) + ln c_A,
        T' = T^2/(E/R) (k'/k - c_A'/c_A) with k' = -q/V c_A' - c_A''; (3.53b) then
        gives T_C. Vectorised over the arguments' common shape S; returns x of shape
        S + (2,) and u of shape S + (1,). Raises ValueError where no such state exists
        (k <= 0 or T <= 0).
        """
        c_A, c_A_dot, c_A_ddot = np.broadcast_arrays(
            np.asarray(c_A, dtype=float), np.asarray(c_A_dot, dtype=float),
            np.asarray(c_A_ddot, dtype=float))
        p = self.params
        if np.any(~np.isfinite(c_A)) or np.any(c_A <= 0):
            raise ValueError("c_A must be positive and finite for the inversion of (3.53)")
        k = self.dilution * (p.c_f - c_A) - c_A_dot
        if np.any(k <= 0):
            raise ValueError("no state with k(c_A, T) > 0 realises this c_A trajectory "
                             "(needs c_A' < q/V (c_Af - c_A))")
        log_ratio = np.log(p.k0 * c_A / k)
        if np.any(log_ratio <= 0):
            raise ValueError("no positive temperature realises this c_A trajectory")
        T = p.E_over_R / log_ratio
        k_dot = -self.dilution * c_A_dot - c_A_ddot
        T_dot = T**2 / p.E_over_R * (k_dot / k - c_A_dot / c_A)
        T_C = T + (T_dot - self.dilution * (p.T_f - T) - self.heat_of_reaction * k) \
            / self.heat_transfer
        return np.stack([c_A, T], axis=-1), T_C[..., None]

    def steady_state(self, c_A) -> tuple[np.ndarray, np.ndarray]:
        """Steady-state temperature T and coolant temperature T_C for a given c_A.

        The inversion `flat_inverse` with c_A' = c_A'' = 0; vectorised, returns
        (T, T_C) of the shape of c_A. Table 3.1 gives (344.4, 301.7) K at
        c_A = 0.6 mol/l and (352.8, 299.2) K at c_A = 0.45 mol/l.
        """
        x, u = self.flat_inverse(c_A)
        return x[..., 1], u[..., 0]


class Cstr(PlantSystem):
    """The CSTR (3.53) as a continuous-time Drake system (time in minutes).

    @system
    name: Cstr
    input_ports:
    - control
    output_ports:
    - state
    - output
    @endsystem

    ``control`` is T_C [K]; ``state`` and ``output`` are (c_A, T). The default
    initial state is the steady state at c_A = 0.6 mol/l.
    """

    model_type = CstrModel

    @staticmethod
    def default_state(model: CstrModel) -> np.ndarray:
        """The steady state at c_A = 0.6 mol/l (Table 3.1)."""
        T, _ = model.steady_state(0.6)
        return np.array([0.6, float(T)])
