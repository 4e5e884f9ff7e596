"""The planar 2-DoF robot (5.21) of Section 5.2.2: prediction model and URDF plant.

The robot is a two-link arm with geared joint motors moving in a vertical plane
(Siciliano et al. 2009, Sec. 7.3.2). With x1 = q = (q1, q2) and x2 = q':

    x1' = x2,   x2' = B(x1)^-1 (u - C(x1, x2) x2 - g(x1))                  (5.21a)
    y = x1                                                                  (5.21b)
    B(q) = [[b1 + b2 cos q2, b3 + b4 cos q2], [b3 + b4 cos q2, b5]]         (5.21d)
    C(q, q') = [[h q2', h (q1' + q2')], [-h q1', 0]],  h = c1 sin q2         (5.21e)
    g(q) = (g1 cos q1 + g2 cos(q1 + q2), g2 cos(q1 + q2))                   (5.21f)
    y_ca = (a1 cos q1 + a2 cos(q1 + q2), a1 sin q1 + a2 sin(q1 + q2))       (5.21g)

Two corrections of the printed equations, both checked numerically against the
URDF's `MultibodyPlant` (see the tests):

- (5.21e) as printed, -c1 sin q2 [[q1', q1' + q2'], [-q1', 0]], is not the Coriolis
  matrix of the inertia B(q) (B' - 2C is not skew and C q' differs from the
  rigid-body bias term). The matrix above, with h = c1 sin q2 = -25 sin q2, is
  Siciliano's (7.83) and equals `MultibodyPlant.CalcBiasTerm` to round-off.
- (5.21g) uses the link lengths a1 = a2 = 1 m, not the centre-of-mass distances
  l1 = l2 = 0.5 m of Table 5.1; the URDF's `tool` frame sits at the tip of link 2.

Convention (URDF `models/two_link_arm.urdf`): the arm moves in the world x-z
plane, gravity is -z, both joints rotate about the world -y axis and q = 0 is
the arm stretched horizontally along +x; y_ca is the tool's world (x, z). The
joints are continuous (q and q + 2 pi are the same configuration), see
`wrap_to_branch`.

Bounds (5.22): |u|_inf <= 4000 N m, |q'|_inf <= 1.5 pi rad/s; q is unbounded.
"""

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from pydrake.geometry import MeshcatVisualizer, SceneGraph
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex, SpatialInertia

from drake_mpfc.bounds import Box, broadcast_pair, check_last_axis, check_parameters
from drake_mpfc.plants.base import PlantModel, selection_output, selection_output_jacobian

PACKAGE_NAME = "drake_mpfc"
"""The ROS package name under which `ConfigureParser` registers the robot descriptions."""

TWO_LINK_ARM_URL = "package://drake_mpfc/two_link_arm.urdf"

TOOL_TIP_OFFSET = (0.0, 0.09, 0.0)
"""The centre of the URDF's ``tool_tip`` visual in the frame ``tool`` [m]: link 2's visuals
lie 0.09 m off the arm's plane (world y), where its playback draws the tool's trace."""
"""The URDF of the robot of Section 5.2.2, resolvable after `ConfigureParser`."""

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class TwoLinkArmParams:
    """The parameters of (5.21) (Table 5.1, corrected link lengths) and the bounds (5.22)."""

    b1: float = 200.0
    """Inertia coefficient b1 of B(q) (5.21d) [kg m^2]."""
    b2: float = 50.0
    """Inertia coefficient b2 of B(q) (5.21d) [kg m^2]."""
    b3: float = 23.5
    """Inertia coefficient b3 of B(q) (5.21d) [kg m^2]."""
    b4: float = 25.0
    """Inertia coefficient b4 of B(q) (5.21d) [kg m^2]."""
    b5: float = 122.5
    """Inertia coefficient b5 of B(q) (5.21d) [kg m^2]."""
    c1: float = -25.0
    """Coriolis coefficient: h = c1 sin q2 in C(q, q') (5.21e, corrected) [kg m^2]."""
    g1: float = 784.8
    """Gravity coefficient g1 of g(q) (5.21f) [N m]."""
    g2: float = 245.3
    """Gravity coefficient g2 of g(q) (5.21f) [N m]."""
    a1: float = 1.0
    """Length of link 1 in the tool position (5.21g, corrected) [m]."""
    a2: float = 1.0
    """Length of link 2 in the tool position (5.21g, corrected) [m]."""
    torque_limit: float = 4000.0
    """Bound u_bar of (5.22a): |u_i| <= u_bar [N m]."""
    joint_speed_limit: float = 1.5 * math.pi
    """Bound q'_bar of (5.22b): |q'_i| <= q'_bar [rad/s]."""

    def __post_init__(self):
        check_parameters(self, positive=("a1", "a2", "b5", "torque_limit", "joint_speed_limit"))
        # B(q) is positive definite for all q iff it is at cos q2 = +-1: its diagonal
        # is affine and its determinant concave in cos q2.
        for c in (-1.0, 1.0):
            b11 = self.b1 + self.b2 * c
            b12 = self.b3 + self.b4 * c
            if b11 <= 0 or b11 * self.b5 - b12 * b12 <= 0:
                raise ValueError(
                    f"TwoLinkArmParams: B(q) (5.21d) is not positive definite at cos q2 = {c:+g} "
                    f"(b1..b5 = {self.b1}, {self.b2}, {self.b3}, {self.b4}, {self.b5})")


class TwoLinkArmModel(PlantModel):
    """The robot (5.21): x = (q1, q2, q1', q2') [rad, rad/s], u = joint torques [N m], y = q.

    ``f`` and ``jacobians`` are exact and vectorised over leading axes; ``h`` is the
    joint-space output (5.21b) in which the path (5.23) is stated, ``tool_position``
    the Cartesian output (5.21g). Bounds (5.22): |q'| <= 1.5 pi, |u| <= 4000.
    """

    nx = 4
    nu = 2
    ny = 2
    state_names = ("q1", "q2", "q1_dot", "q2_dot")
    input_names = ("u1", "u2")
    parameters_type = TwoLinkArmParams

    def __init__(self, params: TwoLinkArmParams | None = None):
        super().__init__(params)
        w, t = self.params.joint_speed_limit, self.params.torque_limit
        self.state_bounds = Box([-np.inf, -np.inf, -w, -w], [np.inf, np.inf, w, w])  # (5.22b)
        self.input_bounds = Box([-t, -t], [t, t])  # (5.22a)

    # ---------------------------------------------------------------- terms of (5.21)

    def mass_matrix(self, q) -> np.ndarray:
        """B(q) (5.21d), shape (..., 2, 2)."""
        q = check_last_axis(q, 2, "q")
        p = self.params
        c2 = np.cos(q[..., 1])
        b11 = p.b1 + p.b2 * c2
        b12 = p.b3 + p.b4 * c2
        b22 = np.full_like(c2, p.b5)
        return _mat2(b11, b12, b12, b22)

    def coriolis(self, q, qd) -> np.ndarray:
        """C(q, q') (5.21e, corrected: h = c1 sin q2), shape (..., 2, 2)."""
        q, qd = broadcast_pair(q, qd, 2, 2, "q", "qd")
        h = self.params.c1 * np.sin(q[..., 1])
        q1d, q2d = qd[..., 0], qd[..., 1]
        return _mat2(h * q2d, h * (q1d + q2d), -h * q1d, np.zeros_like(h))

    def gravity(self, q) -> np.ndarray:
        """g(q) (5.21f), shape (..., 2): the torques that hold the arm still at q."""
        q = check_last_axis(q, 2, "q")
        p = self.params
        c12 = np.cos(q[..., 0] + q[..., 1])
        return np.stack([p.g1 * np.cos(q[..., 0]) + p.g2 * c12, p.g2 * c12], axis=-1)

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """u = B(q) q'' + C(q, q') q' + g(q), the torques that give q'' (inverse of (5.21a))."""
        q = check_last_axis(q, 2, "q")
        qd = check_last_axis(qd, 2, "qd")
        qdd = check_last_axis(qdd, 2, "qdd")
        return (_matvec(self.mass_matrix(q), qdd) + _matvec(self.coriolis(q, qd), qd)
                + self.gravity(q))

    # ---------------------------------------------------------------- dynamics (5.21a)

    def f(self, x, u) -> np.ndarray:
        """(q', B(q)^-1 (u - C(q, q') q' - g(q))) (5.21a), shape (..., 4)."""
        x, u = broadcast_pair(x, u, self.nx, self.nu, "x", "u")
        i11, i12, i22, r1, r2 = self._inverse_and_residual(x, u)
        f = np.empty(x.shape)
        f[..., :2] = x[..., 2:]
        f[..., 2], f[..., 3] = i11 * r1 + i12 * r2, i12 * r1 + i22 * r2
        return f

    def jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """Exact (df/dx, df/du) of (5.21a), shapes (..., 4, 4) and (..., 4, 2)."""
        return self.linearize(x, u)[1:]

    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """f and its exact Jacobians (df/dx, df/du) of (5.21a), sharing B^-1 and q''.

        With r = u - C(q, q') q' - g(q) and q'' = B^-1 r, using d(B^-1) = -B^-1 dB B^-1:
        dq''/dq = B^-1 (dr/dq - dB/dq q''), dq''/dq' = B^-1 dr/dq', dq''/du = B^-1.
        Written entry by entry (2 x 2 blocks): this is the OCP's hot path.
        """
        x, u = broadcast_pair(x, u, self.nx, self.nu, "x", "u")
        p = self.params
        q1, q2, q1d, q2d = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
        i11, i12, i22, r1, r2 = self._inverse_and_residual(x, u)
        qdd1, qdd2 = i11 * r1 + i12 * r2, i12 * r1 + i22 * r2
        s1, s2, c2, s12 = np.sin(q1), np.sin(q2), np.cos(q2), np.sin(q1 + q2)
        dh, h = p.c1 * c2, p.c1 * s2
        # R = dr/dq - dB/dq2 q'' (B, C depend on q2 only); N = d(C q')/dq'.
        R11 = p.g1 * s1 + p.g2 * s12
        R21 = p.g2 * s12
        R12 = R21 - dh * (2.0 * q1d * q2d + q2d * q2d) + s2 * (p.b2 * qdd1 + p.b4 * qdd2)
        R22 = R21 + dh * q1d * q1d + p.b4 * s2 * qdd1
        N11, N12, N21 = 2.0 * h * q2d, 2.0 * h * (q1d + q2d), -2.0 * h * q1d
        lead = x.shape[:-1]
        f = np.empty(lead + (4,))
        f[..., 0], f[..., 1], f[..., 2], f[..., 3] = q1d, q2d, qdd1, qdd2
        A = np.zeros(lead + (4, 4))
        A[..., 0, 2] = A[..., 1, 3] = 1.0
        A[..., 2, 0] = i11 * R11 + i12 * R21
        A[..., 2, 1] = i11 * R12 + i12 * R22
        A[..., 3, 0] = i12 * R11 + i22 * R21
        A[..., 3, 1] = i12 * R12 + i22 * R22
        A[..., 2, 2] = -(i11 * N11 + i12 * N21)
        A[..., 2, 3] = -i11 * N12
        A[..., 3, 2] = -(i12 * N11 + i22 * N21)
        A[..., 3, 3] = -i12 * N12
        B = np.zeros(lead + (4, 2))
        B[..., 2, 0], B[..., 2, 1], B[..., 3, 0], B[..., 3, 1] = i11, i12, i12, i22
        return f, A, B

    def _inverse_and_residual(self, x, u):
        """Entries of B(q)^-1 and r = u - C(q, q') q' - g(q), for broadcast x and u."""
        p = self.params
        q1, q2, q1d, q2d = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
        c2 = np.cos(q2)
        b11 = p.b1 + p.b2 * c2
        b12 = p.b3 + p.b4 * c2
        det = b11 * p.b5 - b12 * b12
        h = p.c1 * np.sin(q2)
        c12 = np.cos(q1 + q2)
        r1 = u[..., 0] - h * (2.0 * q1d * q2d + q2d * q2d) - p.g1 * np.cos(q1) - p.g2 * c12
        r2 = u[..., 1] + h * q1d * q1d - p.g2 * c12
        return p.b5 / det, -b12 / det, b11 / det, r1, r2

    # ---------------------------------------------------------------- outputs

    def h(self, x) -> np.ndarray:
        """y = q (5.21b), shape (..., 2): the path (5.23) is stated in joint space."""
        return selection_output(x, (0, 1), self.nx)

    def output_jacobian(self, x) -> np.ndarray:
        """dy/dx = [I 0], shape (..., 2, 4)."""
        return selection_output_jacobian(x, (0, 1), self.nx)

    def tool_position(self, q) -> np.ndarray:
        """Tool position y_ca (5.21g, link lengths a1, a2), shape (..., 2).

        The world (x, z) of the URDF's ``tool`` frame at the tip of link 2.
        """
        q = check_last_axis(q, 2, "q")
        p = self.params
        q12 = q[..., 0] + q[..., 1]
        return np.stack([p.a1 * np.cos(q[..., 0]) + p.a2 * np.cos(q12),
                         p.a1 * np.sin(q[..., 0]) + p.a2 * np.sin(q12)], axis=-1)


class TwoLinkArmToolModel(TwoLinkArmModel):
    """The robot (5.21) with the Cartesian output y = y_ca (5.21g): the tool position in the
    arm's plane, for tool paths in Cartesian space. Dynamics and bounds as `TwoLinkArmModel`."""

    def h(self, x) -> np.ndarray:
        """y = y_ca(q) (5.21g), shape (..., 2)."""
        return self.tool_position(check_last_axis(x, self.nx, "x")[..., :2])

    def output_jacobian(self, x) -> np.ndarray:
        """∂y_ca/∂x = [J(q) 0], J the arm's Jacobian, shape (..., 2, 4)."""
        x = check_last_axis(x, self.nx, "x")
        p = self.params
        q12 = x[..., 0] + x[..., 1]
        s1, c1, s12, c12 = np.sin(x[..., 0]), np.cos(x[..., 0]), np.sin(q12), np.cos(q12)
        C = np.zeros(x.shape[:-1] + (2, 4))
        C[..., 0, 0], C[..., 0, 1] = -p.a1 * s1 - p.a2 * s12, -p.a2 * s12
        C[..., 1, 0], C[..., 1, 1] = p.a1 * c1 + p.a2 * c12, p.a2 * c12
        return C


def wrap_to_branch(q, q_ref) -> np.ndarray:
    """The angles q + 2 pi k (k integer, per entry) nearest to q_ref.

    The joints of the robot are continuous (q and q + 2 pi are one configuration), so a
    measured angle can be moved to the 2 pi-branch of the path before the first OCP.
    Example (Section 5.2.2): the measured q2 = 2.43 with p2(theta0) = -3.929 gives
    2.43 - 2 pi = -3.853. Broadcasts q against q_ref; ties round towards +inf.
    """
    q = np.asarray(q, dtype=float)
    q_ref = np.asarray(q_ref, dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(q_ref))):
        raise ValueError("wrap_to_branch needs finite angles q and q_ref")
    k = np.floor((q_ref - q) / _TWO_PI + 0.5)
    return q + _TWO_PI * k


# -------------------------------------------------------------------- URDF plant


def two_link_arm_models_dir() -> Path:
    """The directory holding ``package.xml`` and ``two_link_arm.urdf``.

    In an installed package it is ``drake_mpfc/models``; in a source tree (or an
    editable install) the repository's top-level ``models/``.
    """
    here = Path(__file__).resolve()
    candidates = (here.parents[1] / "models", here.parents[2] / "models")
    for directory in candidates:
        if (directory / "package.xml").is_file() and (directory / "two_link_arm.urdf").is_file():
            return directory
    raise FileNotFoundError(
        "the robot descriptions of drake_mpfc (package.xml, two_link_arm.urdf) are in none of "
        + ", ".join(str(d) for d in candidates))


def two_link_arm_urdf_path() -> Path:
    """The file path of ``two_link_arm.urdf`` (URL ``package://drake_mpfc/two_link_arm.urdf``)."""
    return two_link_arm_models_dir() / "two_link_arm.urdf"


def ConfigureParser(parser: Parser) -> Parser:
    """Register the package ``drake_mpfc`` with ``parser`` so ``package://drake_mpfc/...``
    URLs resolve (in a source tree and after an install). Returns ``parser``."""
    package_map = parser.package_map()
    models_dir = two_link_arm_models_dir()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(models_dir / "package.xml"))
    elif Path(package_map.GetPath(PACKAGE_NAME)).resolve() != models_dir:
        raise ValueError(f"the parser maps package {PACKAGE_NAME!r} to "
                         f"{package_map.GetPath(PACKAGE_NAME)}, not to {models_dir}")
    return parser


class TwoLinkArmHandles(NamedTuple):
    """What `AddTwoLinkArm` added to the builder."""

    plant: MultibodyPlant
    """The finalised plant; state (q1, q2, q1', q2'), actuation (u1, u2) in N m."""
    scene_graph: SceneGraph
    model_instance: ModelInstanceIndex
    visualizer: MeshcatVisualizer | None
    """The MeshcatVisualizer (for StartRecording/PublishRecording), or None."""


PAYLOAD_RADIUS = 0.05
"""Radius [m] of the solid sphere a payload is modelled as (its own inertia 2/5 m r²)."""


def AddTwoLinkArm(builder, time_step: float = 0.0, meshcat=None,
                  payload: float = 0.0) -> TwoLinkArmHandles:
    """Add the robot of Section 5.2.2 as a `MultibodyPlant` parsed from its URDF.

    Adds a plant ("plant") and scene graph ("scene_graph") with
    `AddMultibodyPlantSceneGraph`, parses ``package://drake_mpfc/two_link_arm.urdf``,
    finalises the plant and, if ``meshcat`` is given, adds a `MeshcatVisualizer`.
    ``payload`` [kg] > 0 adds a body "payload" welded to the ``tool`` frame at the tip
    of link 2, a solid sphere of radius `PAYLOAD_RADIUS` centred there (the models of
    (5.21) do not know it).
    ``time_step = 0`` gives a continuous-time plant. The plant's state output is
    x = (q1, q2, q1', q2') of (5.21a) and its actuation input is u (joint torques;
    the gear ratio only enters the reflected rotor inertias of B(q)).
    """
    time_step = float(time_step)
    if not (math.isfinite(time_step) and time_step >= 0.0):
        raise ValueError(f"time_step must be finite and >= 0, got {time_step}")
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=time_step)
    parser = ConfigureParser(Parser(plant))
    (model_instance,) = parser.AddModelsFromUrl(TWO_LINK_ARM_URL)
    payload = float(payload)
    if not (math.isfinite(payload) and payload >= 0.0):
        raise ValueError(f"payload must be a mass >= 0 [kg], got {payload}")
    if payload > 0.0:
        body = plant.AddRigidBody("payload", model_instance,
                                  SpatialInertia.SolidSphereWithMass(payload, PAYLOAD_RADIUS))
        plant.WeldFrames(plant.GetFrameByName("tool", model_instance), body.body_frame())
    plant.Finalize()
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    return TwoLinkArmHandles(plant, scene_graph, model_instance, visualizer)


# -------------------------------------------------------------------- array helpers


def _mat2(m11, m12, m21, m22) -> np.ndarray:
    """Stack entries of shape S into matrices of shape S + (2, 2)."""
    m11, m12, m21, m22 = np.broadcast_arrays(m11, m12, m21, m22)
    return np.stack([np.stack([m11, m12], axis=-1), np.stack([m21, m22], axis=-1)], axis=-2)


def _matvec(m, v) -> np.ndarray:
    return np.einsum("...ij,...j->...i", m, v)
