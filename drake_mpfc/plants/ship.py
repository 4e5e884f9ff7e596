"""Ship course model (4.6) of Example 4.1 and Section 5.2.3 [Wahl and Gilles 2003].

    x1' = w cos x3 - L w x4 sin x3
    x2' = w sin x3 + L w x4 cos x3
    x3' = x4
    x4' = (-x4 + K u) / τ                                               (4.6)

x1, x2 are the position in the plane [m], x3 the yaw angle [rad], x4 the yaw rate
[rad/s]; the input u is the rudder angle [rad]. The output is the position
y = (x1, x2): one input, two outputs (non-square).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import Box, check_parameters
from drake_mpfc.plants.base import (
    PlantModel,
    PlantSystem,
    selection_output,
    selection_output_jacobian,
)


@dataclass(frozen=True)
class ShipParameters:
    """Parameters of (4.6) from Example 4.1 and the rudder bound of Section 5.2.3."""

    w: float = 10.0
    """Forward speed [m/s]."""
    L: float = 3.92
    """Lever of the yaw rate on the lateral velocity [s] (L w x4 is a speed)."""
    K: float = -0.036
    """Rudder gain [1/s]."""
    tau: float = 22.32
    """Time constant τ of the yaw rate [s]."""
    u_max: float = 0.85
    """Largest rudder angle [rad]."""

    def __post_init__(self):
        check_parameters(self, positive=("w", "tau", "u_max"))
        if self.K == 0:
            raise ValueError("ShipParameters.K must be nonzero")


class ShipModel(PlantModel):
    """The ship (4.6): x = (x1, x2, x3, x4), u = (u,), y = (x1, x2).

    Bounds: states free, |u| <= 0.85 rad (Section 5.2.3).
    """

    nx = 4
    nu = 1
    ny = 2
    state_names = ("x1", "x2", "x3", "x4")
    input_names = ("u",)
    parameters_type = ShipParameters

    def __init__(self, params: ShipParameters | None = None):
        super().__init__(params)
        self.state_bounds = Box.unbounded(4)
        self.input_bounds = Box([-self.params.u_max], [self.params.u_max])

    def f(self, x, u) -> np.ndarray:
        """Right-hand side (4.6), shape (..., 4)."""
        x, u = self.broadcast(x, u)
        x3, x4, rudder = x[..., 2], x[..., 3], u[..., 0]
        p = self.params
        c, s = np.cos(x3), np.sin(x3)
        return np.stack([
            p.w * c - p.L * p.w * x4 * s,
            p.w * s + p.L * p.w * x4 * c,
            x4,
            (-x4 + p.K * rudder) / p.tau,
        ], axis=-1)

    def jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(∂f/∂x, ∂f/∂u) of (4.6), shapes (..., 4, 4) and (..., 4, 1)."""
        x, u = self.broadcast(x, u)
        x3, x4 = x[..., 2], x[..., 3]
        p = self.params
        c, s = np.cos(x3), np.sin(x3)
        A = np.zeros(x.shape[:-1] + (4, 4))
        A[..., 0, 2] = -p.w * s - p.L * p.w * x4 * c
        A[..., 0, 3] = -p.L * p.w * s
        A[..., 1, 2] = p.w * c - p.L * p.w * x4 * s
        A[..., 1, 3] = p.L * p.w * c
        A[..., 2, 3] = 1.0
        A[..., 3, 3] = -1.0 / p.tau
        B = np.zeros(x.shape[:-1] + (4, 1))
        B[..., 3, 0] = p.K / p.tau
        return A, B

    def h(self, x) -> np.ndarray:
        """Output y = (x1, x2), shape (..., 2)."""
        return selection_output(x, (0, 1), self.nx)

    def output_jacobian(self, x) -> np.ndarray:
        """∂h/∂x = [I 0], shape (..., 2, 4)."""
        return selection_output_jacobian(x, (0, 1), self.nx)


class Ship(PlantSystem):
    """The ship (4.6) as a continuous-time Drake system.

    @system
    name: Ship
    input_ports:
    - control
    output_ports:
    - state
    - output
    @endsystem

    ``control`` is the rudder angle u; ``state`` is (x1, x2, x3, x4); ``output`` is
    the position (x1, x2).
    """

    model_type = ShipModel
