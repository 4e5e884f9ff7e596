"""Velocity assignment and the posture term in the MPFC residual: values and exact
derivatives (Jacobian, curvature) against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from drake_mpfc.paths import FunctionPath
from drake_mpfc.problems import (
    MPFCProblem,
    SpeedReference,
    braking_speed_reference,
    tool_speed_reference,
)
from drake_mpfc.problems.mpfc import PathErrorResidual, mpfc_ocp
from drake_mpfc.scenarios import arm_cartesian as arm
from drake_mpfc.timing import IntegratorChainTimingLaw


def ellipse():
    def fn(th):
        return 1.0 + 0.3 * np.cos(th), -0.6 + 0.15 * np.sin(th)
    return FunctionPath(fn, (-2 * np.pi, 0.0), dim=2, name="ellipse")


def fd(f, theta, eps=1e-5):
    return (f(theta + eps) - f(theta - eps)) / (2 * eps)


@pytest.mark.parametrize("ref", [
    tool_speed_reference(ellipse(), 0.25),
    SpeedReference(lambda th: 0.2 + 0.05 * np.sin(2 * th)),
    SpeedReference(0.4),
    braking_speed_reference(tool_speed_reference(ellipse(), 0.25), ellipse(), 0.5),
])
def test_speed_reference_derivatives_are_exact(ref):
    theta = np.linspace(-6.0, -0.3, 7)
    d = ref.derivatives(theta, 2)
    np.testing.assert_allclose(d[0], ref(theta), atol=0)
    np.testing.assert_allclose(d[1], fd(ref, theta), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(d[2], fd(lambda t: ref.derivatives(t, 1)[1], theta),
                               rtol=1e-6, atol=1e-7)


def test_the_braking_reference_comes_to_rest_at_the_end_within_the_deceleration():
    """φ(θ_end) = 0, the reference is kept away from the end, and the stop along it needs
    at most half the deceleration a (θ'' = θ'_ref dθ'_ref/dθ along the reference)."""
    path, a = ellipse(), 5.0  # ℓ = (0.25 / 0.15)² / 5 = 0.56
    ref = tool_speed_reference(path, 0.25)
    braking = braking_speed_reference(ref, path, a)
    assert braking(0.0) == 0.0
    far = np.linspace(-6.0, -3.0, 5)
    np.testing.assert_allclose(braking(far), ref(far), rtol=1e-3)
    theta = np.linspace(-2.0, 0.0, 801)
    d = braking.derivatives(theta, 1)
    assert np.max(np.abs(d[0] * d[1])) <= 0.5 * a
    with pytest.raises(ValueError, match="deceleration"):
        braking_speed_reference(ref, path, 0.0)


def test_the_tool_speed_reference_gives_the_speed_along_the_path():
    path = ellipse()
    ref = tool_speed_reference(path, 0.25)
    theta = np.linspace(*path.domain, 50)
    speed = ref(theta) * np.linalg.norm(path.derivatives(theta, 1)[1], axis=1)
    np.testing.assert_allclose(speed, 0.25, rtol=1e-12)


def problem(posture=True):
    base = arm.problem(arm.Config(speed_reference=0.3))
    path = ellipse()
    fields = {k: getattr(base, k) for k in (
        "plant", "timing", "Q", "R", "u_offset", "error_derivative", "periodic_states")}
    fields.update(path=path, speed_reference=tool_speed_reference(path, 0.3))
    if posture:
        fields.update(posture=[-0.9, 1.3], posture_weight=[1e-2, 2e-2])
    return MPFCProblem(horizon=0.5, intervals=10, **fields)


def points(n=5, seed=2):
    rng = np.random.default_rng(seed)
    xa = np.c_[rng.normal(size=(n, 4)), rng.uniform(-6.0, -0.3, size=(n, 1)),
               rng.uniform(0, 0.5, size=(n, 1))]
    ua = np.c_[rng.normal(scale=100.0, size=(n, 2)), rng.normal(size=(n, 1))]
    return xa, ua


def test_the_residual_has_the_speed_and_posture_rows_with_exact_jacobians():
    pb = problem()
    res = PathErrorResidual(pb)
    xa, ua = points()
    r, rx, ru = res(xa, ua, None)
    assert r.shape == (5, 2 + 2 + 1 + 3 + 2)
    np.testing.assert_allclose(r, res.value(xa, ua, None), atol=1e-12)
    np.testing.assert_allclose(r[:, 4], xa[:, 5] - pb.speed_reference(xa[:, 4]))
    np.testing.assert_allclose(r[:, 8:], xa[:, :2] - [-0.9, 1.3])
    eps = 1e-6
    for j in range(xa.shape[1]):
        d = np.zeros_like(xa)
        d[:, j] = eps
        num = (res.value(xa + d, ua, None) - res.value(xa - d, ua, None)) / (2 * eps)
        np.testing.assert_allclose(rx[:, :, j], num, rtol=1e-6, atol=1e-5)
    ocp, _ = mpfc_ocp(pb)
    W = ocp.stage_cost.weights
    np.testing.assert_allclose(np.diag(W)[-2:], [1e-2, 2e-2])
    assert W[4, 4] == pb.Q[-1, -1]


def test_the_curvature_includes_the_speed_references_second_derivative():
    pb = problem(posture=False)
    res = PathErrorResidual(pb)
    xa, ua = points()
    lam = np.random.default_rng(5).normal(size=(5, res.size))
    Hxx, _, _ = res.curvature(xa, ua, None, lam)
    eps = 1e-6

    def weighted(x):
        return np.einsum("ni,nij->nj", lam, res(x, ua, None)[1])

    d = np.zeros_like(xa)
    d[:, 4] = eps
    num = (weighted(xa + d) - weighted(xa - d)) / (2 * eps)
    np.testing.assert_allclose(Hxx[:, 4, 4], num[:, 4], rtol=1e-5, atol=1e-4)


def test_a_speed_reference_needs_theta_dot_as_a_state_and_postures_are_checked():
    pb = problem(posture=False)
    fields = {k: getattr(pb, k) for k in ("plant", "path", "Q", "R", "error_derivative")}
    with pytest.raises(ValueError, match="θ' as a state"):
        MPFCProblem(timing=IntegratorChainTimingLaw(1), speed_reference=0.3, horizon=0.5,
                    intervals=5, **{**fields, "error_derivative": False,
                                    "Q": np.diag([1.0, 1.0, 1.0])})
    with pytest.raises(ValueError, match="posture must be"):
        MPFCProblem(timing=pb.timing, posture=np.zeros(9), horizon=0.5, intervals=5, **fields)
    with pytest.raises(TypeError, match="a number or a callable"):
        SpeedReference("fast")
