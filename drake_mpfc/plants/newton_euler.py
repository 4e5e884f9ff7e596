"""The inverse dynamics of a `MultibodyPlant` tree and its exact Jacobian, over many nodes.

    ne = NewtonEuler(plant, context)
    tau, jac = ne.jacobian(x, a)        # ID(q, v, a) and ∂ID/∂x, x = (q, v): (P, nv), (P, nv, nx)

ID(q, v, a) = M(q) a + C(q, v) v - τ_g(q) + D v + diag(ρ² I_r) a is the recursive
Newton–Euler algorithm (RNEA) in world coordinates on the plant's revolute, prismatic and
weld joints: kinematics from the root outwards (body poses, spatial velocities and
accelerations, the base accelerated by -g), forces and moments from the leaves inwards,
the joint torque the projection on the joint axis; joint damping D and the actuators'
reflected inertias ρ² I_r added. Every quantity is vectorised over the nodes and carries
its tangent ∂/∂x (forward mode, `_Dual`: the lanes of x on a leading axis), so that the
Jacobian is exact and costs some hundred numpy operations on (nx, P, 3) arrays, not one
per scalar operation (compare `drake_mpfc.symbolic.NumpyFunction.columns_with_jacobian`).

Scope: `supports` says whether a plant is in it (joints revolute, prismatic or weld,
gravity the only force element, gravity on for every model instance); parameters are the
context's (e.g. the plant's defaults).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import ModelInstanceIndex

__all__ = ["NewtonEuler", "supports"]

JOINTS = ("revolute", "prismatic", "weld")


def supports(plant) -> bool:
    """Whether `NewtonEuler` covers the plant (see the module)."""
    joints = [plant.get_joint(i) for i in plant.GetJointIndices()]
    gravity = plant.gravity_field()
    return (all(j.type_name() in JOINTS for j in joints) and plant.num_force_elements() == 1
            and all(gravity.is_enabled(ModelInstanceIndex(m))
                    for m in range(plant.num_model_instances())))


class _Dual:
    """A value (P, ...) and its tangent (L, P, ...) (None: zero)."""

    __slots__ = ("v", "d")

    def __init__(self, v, d=None):
        self.v, self.d = v, d

    def __add__(self, other):
        other = _lift(other)
        return _Dual(self.v + other.v, _plus(self.d, other.d))

    def __sub__(self, other):
        other = _lift(other)
        return _Dual(self.v - other.v, _plus(self.d, None if other.d is None else -other.d))

    def __mul__(self, other):
        return _bilinear(np.multiply, self, other)


def _lift(x) -> _Dual:
    return x if isinstance(x, _Dual) else _Dual(np.asarray(x))


def _plus(a, b):
    return a if b is None else b if a is None else a + b


def _bilinear(op, a, b) -> _Dual:
    """op(a, b) of an operation linear in each argument, with the product rule."""
    a, b = _lift(a), _lift(b)
    da = None if a.d is None else op(a.d, b.v)
    db = None if b.d is None else op(a.v, b.d)
    return _Dual(op(a.v, b.v), _plus(da, db))


def _mv(R, x):
    return _bilinear(lambda m, y: np.einsum("...ij,...j->...i", m, y), R, x)


def _mm(A, B):
    return _bilinear(np.matmul, A, B)


def _cross(a, b):
    return _bilinear(np.cross, a, b)


def _dot(a, b):
    return _bilinear(lambda s, t: np.einsum("...i,...i->...", s, t)[..., None], a, b)


def _skew(k) -> np.ndarray:
    return np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])


class NewtonEuler:
    """The RNEA of a plant `supports` covers, with its parameters in ``context``."""

    def __init__(self, plant, context):
        self.nv = plant.num_velocities()
        world = plant.world_body().index()
        joints = [plant.get_joint(i) for i in plant.GetJointIndices()]
        outboard: dict = {}
        for joint in joints:
            outboard.setdefault(joint.parent_body().index(), []).append(joint)
        self._steps, queue = [], [world]
        while queue:  # from the root outwards
            for joint in outboard.get(queue.pop(0), []):
                self._steps.append(self._step(joint, context))
                queue.append(joint.child_body().index())
        self._root = world
        self._minus_g = -np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
        self._extra = np.zeros(self.nv)  # ρ² I_r on the diagonal of M
        for i in plant.GetJointActuatorIndices():
            actuator = plant.get_joint_actuator(i)
            self._extra[actuator.joint().velocity_start()] += actuator.default_reflected_inertia()

    @staticmethod
    def _step(joint, context) -> dict:
        X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        X_MB = joint.frame_on_child().GetFixedPoseInBodyFrame().inverse()
        kind = joint.type_name()
        step = dict(kind=kind, parent=joint.parent_body().index(),
                    child=joint.child_body().index(), R_PF=X_PF.rotation().matrix(),
                    p_PF=X_PF.translation(), R_MB=X_MB.rotation().matrix(),
                    p_MB=X_MB.translation())
        if kind == "weld":
            X_FM = joint.X_FM()
            step.update(R_FM=X_FM.rotation().matrix(), p_FM=X_FM.translation())
        else:
            axis = joint.revolute_axis() if kind == "revolute" else joint.translation_axis()
            step.update(axis=np.asarray(axis, dtype=float), index=joint.velocity_start(),
                        damping=float(joint.GetDampingVector(context)[0]))
            step.update(K=_skew(step["axis"]))
        M = joint.child_body().CalcSpatialInertiaInBodyFrame(context)
        step.update(mass=M.get_mass(), com=np.asarray(M.get_com(), dtype=float),
                    I=M.CalcRotationalInertia().CopyToFullMatrix3())
        return step

    def jacobian(self, x, a):
        """ID(q, v, a) (P, nv) and ∂ID/∂x (P, nv, nx) at the rows of x (P, nx), a (P, nv)."""
        nv, P = self.nv, len(x)
        lanes = np.eye(2 * nv)[:, None, :].repeat(P, axis=1)       # (L, P, nx)
        col = [_Dual(x[:, k, None], lanes[:, :, k, None]) for k in range(2 * nv)]
        zero = np.zeros(3)
        R, p = {self._root: np.eye(3)}, {self._root: zero}
        w, vel = {self._root: zero}, {self._root: zero}
        al, acc = {self._root: zero}, {self._root: self._minus_g}
        joint_point, axis = {}, {}
        for s in self._steps:
            P_, B = s["parent"], s["child"]
            R_WF, p_WF = _mm(R[P_], s["R_PF"]), _lift(p[P_]) + _mv(R[P_], s["p_PF"])
            if s["kind"] == "weld":
                R_WM, p_WM = _mm(R_WF, s["R_FM"]), p_WF + _mv(R_WF, s["p_FM"])
            else:
                i = s["index"]
                q, v = col[i], col[nv + i]
                h = _mv(R_WF, s["axis"])
                axis[B] = h
                if s["kind"] == "revolute":
                    sin = _Dual(np.sin(q.v)[..., None], (np.cos(q.v) * q.d)[..., None])
                    cos = _Dual(np.cos(q.v)[..., None], (-np.sin(q.v) * q.d)[..., None])
                    K = s["K"]
                    R_FM = sin * K + (_lift(1.0) - cos) * (K @ K) + np.eye(3)
                    R_WM, p_WM = _mm(R_WF, R_FM), p_WF
                else:
                    R_WM, p_WM = R_WF, p_WF + h * q
            R[B] = _mm(R_WM, s["R_MB"])
            p[B] = p_WM + _mv(R_WM, s["p_MB"])
            joint_point[B] = p_WM
            r = p[B] - p[P_]
            wP, alP = _lift(w[P_]), _lift(al[P_])
            v_B = _lift(vel[P_]) + _cross(wP, r)
            a_B = _lift(acc[P_]) + _cross(alP, r)
            w[B], al[B] = wP, alP
            if s["kind"] != "weld":
                hv, ha = h * v, h * a[:, i, None]
                dhv = _cross(wP, hv) + ha                                # d/dt (h v)
                if s["kind"] == "revolute":
                    w[B], al[B] = wP + hv, alP + dhv
                    d = p[B] - p_WM
                    v_rel = _cross(hv, d)
                    dv_rel = _cross(dhv, d) + _cross(hv, _cross(w[B], d))
                else:
                    v_rel, dv_rel = hv, dhv
                v_B, a_B = v_B + v_rel, a_B + dv_rel
            a_B = a_B + _cross(wP, v_B - _lift(vel[P_]))
            vel[B], acc[B] = v_B, a_B
        force, moment = {}, {}
        tau = [None] * nv
        for s in reversed(self._steps):
            B, P_ = s["child"], s["parent"]
            F, N = force.pop(B, _lift(zero)), moment.pop(B, _lift(zero))
            if s["mass"] > 0.0:
                m = s["mass"]
                c = _mv(R[B], s["com"])
                I_W = _mm(_mm(R[B], s["I"]), _transpose(R[B]))
                F = F + (acc[B] + _cross(al[B], c) + _cross(w[B], _cross(w[B], c))) * m
                N = N + _mv(I_W, al[B]) + _cross(w[B], _mv(I_W, w[B])) + _cross(c, acc[B]) * m
            if s["kind"] != "weld":
                i = s["index"]
                lever = _cross(p[B] - joint_point[B], F)
                t = _dot(axis[B], N + lever if s["kind"] == "revolute" else F)
                tau[i] = t + col[nv + i] * s["damping"] + self._extra[i] * a[:, i, None]
            force[P_] = F + force[P_] if P_ in force else F
            arm = _cross(p[B] - _lift(p[P_]), F)
            moment[P_] = (N + arm) + moment[P_] if P_ in moment else N + arm
        value = np.concatenate([t.v for t in tau], axis=-1)                 # (P, nv)
        jac = np.concatenate([t.d for t in tau], axis=-1)                   # (L, P, nv)
        return value, jac.transpose(1, 2, 0)


def _transpose(R: _Dual) -> _Dual:
    return _Dual(np.swapaxes(R.v, -1, -2), None if R.d is None else np.swapaxes(R.d, -1, -2))
