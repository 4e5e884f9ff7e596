"""The UR5 of example-robot-data (extra ``robots``) as a 6-DoF `MultibodyPlantModel`: its
dynamics and their Jacobians are the plant's, and an output MPFC OCP along a small circle
solves."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cmeel", reason="the extra robots (example-robot-data) is not installed")

from drake_mpfc.bounds import Box  # noqa: E402
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver  # noqa: E402
from drake_mpfc.paths import FunctionPath  # noqa: E402
from drake_mpfc.plants.multibody import MultibodyPlantModel  # noqa: E402
from drake_mpfc.plants.robots import ur5_plant  # noqa: E402
from drake_mpfc.problems import MPFCProblem  # noqa: E402
from drake_mpfc.problems.mpfc import mpfc_ocp  # noqa: E402
from drake_mpfc.timing import IntegratorChainTimingLaw  # noqa: E402

Q0 = np.array([0.0, -1.2, 1.6, -1.97, -1.57, 0.0])
"""An elbow-up configuration with the flange about 0.6 m in front of the base."""


@pytest.fixture(scope="module")
def ur5():
    plant = ur5_plant()
    return plant, MultibodyPlantModel(plant, "tool0")


def test_the_ur5_model_is_the_plants_dynamics(ur5):
    plant, model = ur5
    assert (model.nx, model.nu, model.ny) == (12, 6, 3)
    np.testing.assert_array_equal(model.input_bounds.upper, [150, 150, 150, 28, 28, 28])
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    x = np.c_[rng.uniform(-3, 3, (4, 6)), rng.uniform(-3, 3, (4, 6))]
    u = rng.uniform(-20, 20, (4, 6))
    f = model.f(x, u)
    for k in range(len(x)):
        plant.SetPositionsAndVelocities(context, x[k])
        plant.get_actuation_input_port().FixValue(context, u[k])
        xd = plant.EvalTimeDerivatives(context).CopyToVector()
        np.testing.assert_allclose(f[k], xd, rtol=0, atol=1e-9 * (1 + np.abs(xd).max()))
        p = plant.CalcPointsPositions(context, plant.GetFrameByName("tool0"),
                                      np.zeros((3, 1)), plant.world_frame())[:, 0]
        np.testing.assert_allclose(model.h(x[k]), p, atol=1e-12)


def test_the_ur5_jacobians_are_autodiff_of_the_plant(ur5):
    """∂f/∂x and ∂f/∂u against AutoDiffXd: the UR5's massless ee_link and tool0, welded to
    wrist_3_link, share its inertia in the symbolic inverse dynamics."""
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    plant, model = ur5
    ad = plant.ToAutoDiffXd()
    context = ad.CreateDefaultContext()
    rng = np.random.default_rng(1)
    x = np.c_[rng.uniform(-3, 3, (2, 6)), rng.uniform(-3, 3, (2, 6))]
    u = rng.uniform(-20, 20, (2, 6))
    _, A, B = model.linearize(x, u)
    for k in range(len(x)):
        w = InitializeAutoDiff(np.r_[x[k], u[k]])[:, 0]
        ad.SetPositionsAndVelocities(context, w[:12])
        ad.get_actuation_input_port().FixValue(context, w[12:])
        d = ExtractGradient(ad.EvalTimeDerivatives(context).CopyToVector())
        np.testing.assert_allclose(np.c_[A[k], B[k]], d, rtol=0,
                                   atol=1e-9 * (1 + np.abs(d).max()))


def test_an_output_mpfc_ocp_along_a_small_circle_solves(ur5):
    """A circle of radius 0.15 m in the y-z plane through the flange at Q0, from rest on
    the path: the SQP converges, the path error stays small, the torques in bounds."""
    _, model = ur5
    x0 = np.r_[Q0, np.zeros(6)]
    rho = 0.15
    c = model.h(x0) - [0.0, rho, 0.0]

    def fn(th):
        return c[0] + 0.0 * th, c[1] + rho * np.cos(th / rho), c[2] + rho * np.sin(th / rho)

    path = FunctionPath(fn, (-2 * np.pi * rho, 0.0), dim=3, name="UR5 circle")
    gravity = -model.mass_matrix(Q0) @ model.f(x0, np.zeros(6))[6:]
    pb = MPFCProblem(
        plant=model, path=path, timing=IntegratorChainTimingLaw(2),
        Q=np.diag([1e4] * 3 + [10.0] * 3 + [5.0]), R=np.diag([1e-3] * 7), horizon=0.5,
        intervals=30, u_offset=gravity, error_derivative=True, v_bounds=(-10.0, 10.0),
        z_bounds=Box([path.domain[0], 0.0], [0.0, 0.3]), hard_state_bounds=True)
    ocp, _ = mpfc_ocp(pb)
    sol = SQPSolver(ocp, SQPOptions(max_iterations=50)).solve(np.r_[x0, path.domain[0], 0.0])
    assert sol.converged and sol.success
    theta = sol.x[:, 12]
    assert np.all(np.diff(theta) >= -1e-9) and theta[-1] > path.domain[0] + 0.05
    error = model.h(sol.x[:, :12]) - path(np.clip(theta, *path.domain))
    assert np.abs(error).max() < 5e-3
    assert np.all(np.abs(sol.u[:, :6]) <= model.input_bounds.upper + 1e-6)
