"""Kinematic car (4.61)/(5.13), the autonomous robot of Example 4.3 and Section 5.1.4.

    x1' = u1 cos x3,    x2' = u1 sin x3,    x3' = u1 tan u2              (5.13)

x1, x2 are the position in the plane [m], x3 the yaw angle [rad], u1 the speed
[m/s] and u2 the steering angle [rad]. The output is the state: the path (5.14)
lives in the state space (state-space path following of Section 5.1.4); the flat
output of Example 4.3 is (x1, x2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import Box, check_parameters
from drake_mpfc.plants.base import PlantModel, PlantSystem


@dataclass(frozen=True)
class CarParameters:
    """Input bounds of (4.61): u1 in [0, û1], u2 in [-ũ2, ũ2]; defaults of Section 5.1.4."""

    u1_max: float = 6.0
    """Top speed û1 [m/s]."""
    u2_max: float = 0.63
    """Largest steering angle ũ2 [rad], below π/2."""

    def __post_init__(self):
        check_parameters(self, positive=("u1_max", "u2_max"))
        if not self.u2_max < np.pi / 2:
            raise ValueError(f"CarParameters.u2_max must lie in (0, π/2), got {self.u2_max}")


class CarModel(PlantModel):
    """The kinematic car (5.13): x = (x1, x2, x3), u = (u1, u2), y = x.

    Bounds: states free, u1 in [0, 6] m/s, u2 in [-0.63, 0.63] rad (Section 5.1.4).
    """

    nx = 3
    nu = 2
    ny = 3
    state_names = ("x1", "x2", "x3")
    input_names = ("u1", "u2")
    parameters_type = CarParameters

    def __init__(self, params: CarParameters | None = None):
        super().__init__(params)
        self.state_bounds = Box.unbounded(3)
        self.input_bounds = Box([0.0, -self.params.u2_max],
                                [self.params.u1_max, self.params.u2_max])

    def f(self, x, u) -> np.ndarray:
        """Right-hand side (5.13), shape (..., 3)."""
        x, u = self.broadcast(x, u)
        x3, u1, u2 = x[..., 2], u[..., 0], u[..., 1]
        return np.stack([u1 * np.cos(x3), u1 * np.sin(x3), u1 * np.tan(u2)], axis=-1)

    def jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(∂f/∂x, ∂f/∂u) of (5.13), shapes (..., 3, 3) and (..., 3, 2)."""
        x, u = self.broadcast(x, u)
        x3, u1, u2 = x[..., 2], u[..., 0], u[..., 1]
        c, s, t = np.cos(x3), np.sin(x3), np.tan(u2)
        A = np.zeros(x.shape[:-1] + (3, 3))
        A[..., 0, 2] = -u1 * s
        A[..., 1, 2] = u1 * c
        B = np.zeros(x.shape[:-1] + (3, 2))
        B[..., 0, 0] = c
        B[..., 1, 0] = s
        B[..., 2, 0] = t
        B[..., 2, 1] = u1 * (1.0 + t**2)
        return A, B


class Car(PlantSystem):
    """The kinematic car (5.13) as a continuous-time Drake system.

    @system
    name: Car
    input_ports:
    - control
    output_ports:
    - state
    - output
    @endsystem

    ``control`` is (u1, u2); ``state`` and ``output`` are (x1, x2, x3).
    """

    model_type = CarModel
