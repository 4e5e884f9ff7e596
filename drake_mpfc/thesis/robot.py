"""The two-link robot of Example 4.2 and Section 5.2.2: path (5.23), systems, exact inputs.

- `robot_path` is (5.23) in joint space, `symbolic_robot_path` the same formula as a
  `SymbolicPath`.
- `two_link_arm_system` is (4.31)/(5.21) with y = q as a `SymbolicSystem`,
  `TwoLinkArmFlat` the same robot as a flat system (y = q, Ψ the inverse dynamics);
  `two_link_arm_symbolic_model` is `TwoLinkArmModel` from it, a `SymbolicPlantModel`.
- `two_link_arm_path_input` is the exact path-following torque (4.34) of Example 4.2.
- `URDF_G2` and `PLANT_PARAMS`: the parameters of the simulated arm of Section 5.2.2.
- `robot_terminal_region` is Appendix F's terminal region (5.25) with the settings of
  Section 5.2.2 (`ROBOT_THETA_DOT_MAX`, `ROBOT_V_BOUND`, `ROBOT_K1`; the thesis's radius
  `ROBOT_TERMINAL_RADIUS`), built by the generic
  `drake_mpfc.design.terminal_regions.terminal_region`.
"""

from __future__ import annotations

import functools

import numpy as np

from drake_mpfc.design.flat_systems import FlatSystem
from drake_mpfc.design.symbolic_systems import SymbolicPath, SymbolicSystem, plant_variables
from drake_mpfc.design.terminal_regions import TerminalRegion, terminal_region
from drake_mpfc.paths import FunctionPath, Path
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel, TwoLinkArmParams
from drake_mpfc.symbolic import ignore_fp_errors

__all__ = [
    "URDF_G2",
    "PLANT_PARAMS",
    "ROBOT_THETA_DOT_MAX",
    "ROBOT_V_BOUND",
    "ROBOT_K1",
    "ROBOT_TERMINAL_RADIUS",
    "robot_terminal_region",
    "robot_path",
    "symbolic_robot_path",
    "two_link_arm_system",
    "two_link_arm_symbolic_model",
    "TwoLinkArmFlat",
    "two_link_arm_path_input",
]

URDF_G2 = 245.25
"""g2 = m2 l2 g = 25 kg * 9.81 m/s^2 * 1 m = 245.25 N m from the URDF's link masses; the data
sheet (Table 5.1, and `TwoLinkArmParams`' default) rounds it to 245.3."""
PLANT_PARAMS = TwoLinkArmParams(g2=URDF_G2)
"""The simulated arm's parameters (the prediction model uses the plant's value)."""
ROBOT_THETA_DOT_MAX = 0.4
"""θ'_max of E_z (F.4)."""
ROBOT_V_BOUND = 50.0
"""|v| <= 50: the virtual input's bounds."""
ROBOT_K1 = -0.1
"""k1 of the path-parameter feedback K_η (F.3)."""
ROBOT_TERMINAL_RADIUS = 1.59
"""The thesis's level c of (5.25) (c^2 = 2.53)."""


def robot_path(omega1=5.0, omega2=0.6, theta0=-5.3) -> FunctionPath:
    """(5.23): p(θ) = (θ - π/3, ω1 cos(ω2 (θ - π/3))), θ ∈ [θ0, 0], in joint space (q1, q2)."""

    def fn(th):
        s = th - np.pi / 3.0
        return s, omega1 * np.cos(omega2 * s)

    return FunctionPath(fn, (theta0, 0.0), dim=2, name="robot (5.23)")


@functools.lru_cache(maxsize=8)
def symbolic_robot_path(**kwargs) -> SymbolicPath:
    """(5.23) from `robot_path` (same formula, same keyword arguments)."""
    return SymbolicPath.from_function_path(robot_path(**kwargs))


@ignore_fp_errors
def two_link_arm_system(model: TwoLinkArmModel | None = None) -> SymbolicSystem:
    """The robot (4.31)/(5.21) with y = q (corrected Coriolis matrix, see plants.two_link_arm)."""
    model = TwoLinkArmModel() if model is None else model
    p = model.params
    x, u = plant_variables(model)
    q1, q2, q1d, q2d = x
    c2 = np.cos(q2)
    b11, b12 = p.b1 + p.b2 * c2, p.b3 + p.b4 * c2
    det = b11 * p.b5 - b12 * b12
    hc = p.c1 * np.sin(q2)
    c12 = np.cos(q1 + q2)
    r1 = u[0] - hc * (2.0 * q1d * q2d + q2d * q2d) - p.g1 * np.cos(q1) - p.g2 * c12
    r2 = u[1] + hc * q1d * q1d - p.g2 * c12
    f = [q1d, q2d, (p.b5 * r1 - b12 * r2) / det, (b11 * r2 - b12 * r1) / det]
    return SymbolicSystem(f, x[:2], x, u, name="two-link arm (4.31)")


def two_link_arm_symbolic_model(model: TwoLinkArmModel | None = None, h=None
                                ) -> SymbolicPlantModel:
    """`TwoLinkArmModel` from the expressions of `two_link_arm_system`: (5.21a) with the
    output y = q (5.21b), the bounds (5.22) and the model's names.

    ``h``: another output, a function of the state variables x = (q1, q2, q1', q2')
    returning expressions (e.g. the tool position (5.21g)).
    """
    model = TwoLinkArmModel() if model is None else model
    return two_link_arm_system(model).plant_model(model, h=h)


class TwoLinkArmFlat(FlatSystem):
    """The robot (5.21) with the flat output y = q: Φ = (q, q'), Ψ = B(q) q'' + C(q, q') q'
    + g(q), the inverse dynamics (fully actuated, so flat everywhere)."""

    orders = (2, 2)
    name = "two-link arm (5.21)"

    def __init__(self, model: TwoLinkArmModel | None = None):
        self.model = TwoLinkArmModel() if model is None else model

    def state(self, Y, w):
        return (Y[0][0], Y[1][0], Y[0][1], Y[1][1])

    def input(self, Y, w):
        p = self.model.params
        (q1, q1d, q1dd), (q2, q2d, q2dd) = Y
        c2 = np.cos(q2)
        b11, b12 = p.b1 + p.b2 * c2, p.b3 + p.b4 * c2
        h = p.c1 * np.sin(q2)
        g12 = p.g2 * np.cos(q1 + q2)
        u1 = b11 * q1dd + b12 * q2dd + h * (2.0 * q1d * q2d + q2d * q2d) + p.g1 * np.cos(q1) + g12
        u2 = b12 * q1dd + p.b5 * q2dd - h * q1d * q1d + g12
        return (u1, u2)


def two_link_arm_path_input(x, z, model: TwoLinkArmModel | None = None, path=None) -> np.ndarray:
    """(4.34): u_P = B(q)(p''(θ) θ'² + p'(θ) θ'') + C(q, q') q' + g(q) for z = (θ, θ', θ'').

    The robot's torque that gives q'' = d²p(θ(t))/dt²; from a point with e = e' = 0 it keeps
    e ≡ 0 for every timing v (Example 4.2). Written in x, not in (ξ, η): the printed Φ^-1 and
    (4.34) carry sign slips (x1 = ξ1 + p(η1), and C multiplies q' = ξ2 + p'η2). The Coriolis
    matrix is the corrected one of `TwoLinkArmModel`.
    """
    model = TwoLinkArmModel() if model is None else model
    path = symbolic_robot_path() if path is None else path
    x, z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
    if x.ndim == 0 or x.shape[-1] != 4 or z.ndim == 0 or z.shape[-1] < 3:
        raise ValueError(f"x must have shape (..., 4) and z (..., >= 3), got {x.shape}, {z.shape}")
    d = path.derivatives(z[..., 0], 2)
    qdd = d[2] * z[..., 1, None] ** 2 + d[1] * z[..., 2, None]
    return model.inverse_dynamics(x[..., :2], x[..., 2:], qdd)


def robot_terminal_region(model, path: Path, *, K_eta=None,
                          theta_dot_max: float = ROBOT_THETA_DOT_MAX,
                          virtual_input_bounds=(-ROBOT_V_BOUND, ROBOT_V_BOUND), Q_xi=None,
                          R_xi=None, torque_limit: float | None = None,
                          joint_speed_limit: float | None = None,
                          grid_points: int = 73) -> TerminalRegion:
    """The terminal region E (F.10) and laws (F.3), (F.6) of Appendix F (`terminal_region`).

    Defaults are the thesis's (Section 5.2.2): θ'_max = 0.4, v ∈ [-50, 50], Q_ξ = I,
    R_ξ = I and K_η = `path_parameter_gain` (θ0, θ'_max, k1 = -0.1) = (-0.1, -1.325), the
    (F.3) limit: the thesis prints it as -1.33, but its normal (-0.78, -0.63) of E_z
    is that of k2 = -1.325 ((-0.7796, -0.6263); k2 = -1.33 gives (-0.7809, -0.6247)).
    ū and q̄' default to the model's bounds
    (|u| <= 4000 N m, |q'| <= 1.5π rad/s for `TwoLinkArmModel`), θ ∈ path.domain.

    For Section 5.2.2 this gives c = 2.65 (c^2 = 7.03), (F.9b) binding; the thesis's
    c = 1.59 (c^2 = 2.53) is smaller, so its region lies inside:
    ``with_radius(ROBOT_TERMINAL_RADIUS)``.
    """
    return terminal_region(model, path, theta_dot_max=theta_dot_max,
                           virtual_input_bounds=virtual_input_bounds, K_eta=K_eta,
                           k1=ROBOT_K1, Q_xi=Q_xi, R_xi=R_xi, torque_limit=torque_limit,
                           joint_speed_limit=joint_speed_limit, grid_points=grid_points)
