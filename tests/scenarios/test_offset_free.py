"""Model mismatch and offset-free MPFC in the closed loops of the ship and the robot.

- ``plant_params`` change the simulated plant only (the controller keeps the nominal
  model), are validated by name and recorded in metrics.json; the robot's ``payload`` is
  a mass at the tool of the URDF plant.
- The ship with a rudder gain K = -0.030 (the model's -0.036) keeps an offset from the
  path without ``offset_free`` (tens of metres); with it the estimated rudder gain makes
  the prediction right and the path error falls below 1 m, every solve converged.
- The arm with 15 kg at the tool: without ``offset_free`` the path error at the path's
  end stays at the payload's gravity torque over the loop's stiffness (about 8e-4 rad);
  with it the estimated torque offset removes it, and the joint speeds keep their bound
  while the arm swings at it.
"""

import json

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from drake_mpfc import cli
from drake_mpfc.plants.two_link_arm import AddTwoLinkArm
from drake_mpfc.scenarios import robot_mpfc, ship_mpfc
from drake_mpfc.thesis.robot import robot_path

SHIP_K = {"K": -0.030}
SHIP_RUN = 900.0  # s: the offset-free error is below 1 m after ≈ 700 s (IC 1)
ARM_SPEED_LIMIT = 1.5 * np.pi


@pytest.fixture(scope="module")
def ship_runs():
    """IC 1 with K = -0.030 for 900 s, without and with offset_free (≈ 5 s each)."""
    return {of: ship_mpfc.run(ship_mpfc.Config(plant_params=SHIP_K, offset_free=of),
                              duration=SHIP_RUN, progress=False)
            for of in (False, True)}


def test_plant_params_are_validated_by_name(capsys, tmp_path):
    with pytest.raises(ValueError, match="unknown parameter 'Q'; valid: w, L, K, tau, u_max"):
        ship_mpfc.Config(plant_params={"Q": 1.0})
    with pytest.raises(ValueError, match="must be a number"):
        ship_mpfc.Config(plant_params={"K": "a"})
    with pytest.raises(ValueError, match="tau must be positive"):
        ship_mpfc.Config(plant_params={"tau": -1.0})
    with pytest.raises(ValueError, match="payload"):
        robot_mpfc.Config(payload=-1.0)
    with pytest.raises(ValueError, match="'gain' or 'offset'"):
        ship_mpfc.Config(disturbance="bias")
    assert ship_mpfc.controller(ship_mpfc.Config(offset_free=True)).problem.plant.gain
    assert not ship_mpfc.controller(ship_mpfc.Config(
        offset_free=True, disturbance="offset")).problem.plant.gain
    code = cli.main(["run", "ship_mpfc", "--set", 'plant_params={"Kx": 1}', "--duration", "60",
                     "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "valid: w, L, K, tau, u_max" in err


def test_plant_params_change_the_simulated_ship_only(ship_runs):
    mismatch = ship_runs[False]
    h = ship_mpfc.build(ship_mpfc.Config(plant_params=SHIP_K))
    assert h.plant.model.params.K == -0.030
    assert h.loop.controller.problem.plant.params.K == -0.036
    assert mismatch.metrics["faults"]["plant_params"] == SHIP_K
    assert mismatch.metrics["faults"]["offset_free"] is False


def test_the_ship_keeps_an_offset_under_a_rudder_gain_mismatch(ship_runs):
    m = ship_runs[False].metrics
    assert m["solver"]["failures"] == 0
    assert m["final_path_error"] > 1.0 and m["max_error_window"] > 10.0


def test_offset_free_mpfc_brings_the_ship_to_the_path(ship_runs):
    m, logs = ship_runs[True].metrics, ship_runs[True].logs
    assert m["solver"]["failures"] == 0 and m["solver"]["converged"] == m["solver"]["samples"]
    # the estimated rudder gain is the plant's: u (1 + d) with 1 + d = K / K_nom
    assert m["faults"]["disturbance_estimate"][0] == pytest.approx(0.030 / 0.036 - 1, abs=1e-4)
    assert m["final_path_error"] < 1.0
    e = ship_mpfc.path_error(logs["x"], logs["z"], ship_mpfc.Config())
    assert np.max(e[logs["t"] >= SHIP_RUN - 200.0]) < 1.0
    assert m["final_path_error"] < 0.1 * ship_runs[False].metrics["final_path_error"]
    theta = logs["z"][:, 0]
    assert np.all((theta >= 0) & (theta <= ship_mpfc.Config().path_end))
    assert np.max(np.abs(logs["u"])) <= 0.85 + 1e-9


def test_a_payload_adds_its_gravity_torque_at_the_tool():
    """τ_g(payload) - τ_g(none) = -m g J_tool(q)ᵀ e_z, J of the tool at the tip of link 2:
    m g (a1 cos q1 + a2 cos(q1 + q2), a2 cos(q1 + q2)) with a1 = a2 = 1 m."""
    q = np.array([0.4, -1.1])
    tau = []
    for payload in (0.0, 15.0):
        builder = DiagramBuilder()
        arm = AddTwoLinkArm(builder, payload=payload)
        ctx = arm.plant.CreateDefaultContext()
        arm.plant.SetPositions(ctx, q)
        tau.append(-arm.plant.CalcGravityGeneralizedForces(ctx))
    c1, c12 = np.cos(q[0]), np.cos(q.sum())
    np.testing.assert_allclose(tau[1] - tau[0], 15.0 * 9.81 * np.array([c1 + c12, c12]),
                               rtol=1e-12)
    with pytest.raises(ValueError, match="payload"):
        AddTwoLinkArm(DiagramBuilder(), payload=np.nan)


def _near_end(**kw):
    """From θ = -0.3 on the path at rest with 15 kg at the tool (real-time iterations)."""
    x0 = tuple(np.r_[robot_path()(-0.3), 0.0, 0.0].tolist())
    return robot_mpfc.run(robot_mpfc.Config(x0=x0, theta0=-0.3, payload=15.0, meshcat=False,
                                            mode=robot_mpfc.Mode.RTI, **kw), progress=False)


def test_offset_free_mpfc_removes_the_arms_payload_offset_at_the_path_end():
    without = _near_end(duration=1.2).metrics
    m = _near_end(offset_free=True, duration=2.0).metrics
    assert without["path_end_time"] is not None and without["final_path_error"] > 2e-4
    assert m["path_end_time"] is not None and m["theta_final"] <= 0.0
    assert m["solver"]["failures"] == 0
    assert m["final_path_error"] < 1e-5  # the target: below 1e-3 rad
    # at rest at p(0) the estimated torque offset is minus the payload's gravity torque
    # there (what the plant needs beyond the nominal g(q))
    q = robot_path()(0.0)
    c1, c12 = np.cos(q[0]), np.cos(q.sum())
    np.testing.assert_allclose(m["faults"]["disturbance_estimate"],
                               -15.0 * 9.81 * np.array([c1 + c12, c12]), rtol=2e-2)
    assert m["faults"]["payload"] == 15.0 and m["faults"]["offset_free"] is True


def test_offset_free_mpfc_keeps_the_joint_speed_bound_with_a_payload():
    """The thesis's start: the arm swings at |q'| = 1.5π within the first second."""
    config = robot_mpfc.Config(payload=15.0, offset_free=True, mode=robot_mpfc.Mode.RTI,
                               meshcat=False, duration=1.0)
    m = robot_mpfc.run(config, progress=False).metrics
    assert m["solver"]["failures"] == 0 and "error" not in m
    assert ARM_SPEED_LIMIT - 0.05 < m["max_joint_speed"] <= ARM_SPEED_LIMIT + 1e-2
    assert json.dumps(m["faults"])  # recorded as JSON
