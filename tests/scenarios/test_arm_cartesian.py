"""The arm's Cartesian tool path: output MPFC (5.19) with the nonlinear output y_ca (5.21g).

What must hold in closed loop (URDF plant, prediction from the symbolic model): the tool
converges to the figure (error below 1 mm once converged), θ' >= 0, θ reaches the end
of the path without passing it, torque bounds (5.22a) exact at every sample, joint-speed
bounds (5.22b) at the nodes, no failed solve anywhere (the end of the path included).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from drake_mpfc.scenarios import arm_cartesian as arm
from drake_mpfc.scenarios.path_following import Mode
from drake_mpfc.thesis.robot import PLANT_PARAMS

TORQUE = PLANT_PARAMS.torque_limit
SPEED = PLANT_PARAMS.joint_speed_limit


def check_closed_loop(result, config):
    logs, m = result.logs, result.metrics
    # the torque and virtual-input bounds hold exactly at every sample (hard in the QP)
    assert np.all(np.abs(logs["sample_u"]) <= TORQUE + 1e-6)
    assert np.all(np.abs(logs["sample_v"]) <= config.v_bound + 1e-6)
    # joint speeds: hard at the nodes (with the margin), and in the plant near the bound
    assert m["max_node_joint_speed"] <= SPEED - config.speed_margin + 1e-6
    assert m["max_joint_speed"] <= SPEED + 1e-2
    # forward motion, the end of the path reached and never passed
    theta, theta_dot = logs["z"][:, 0], logs["z"][:, 1]
    assert theta_dot.min() >= -1e-9
    assert theta_dot.max() <= config.theta_dot_max + 1e-9
    assert np.all(np.diff(theta) >= -1e-12)
    assert theta.max() <= 1e-9
    assert abs(theta[-1]) < 1e-3 and np.isfinite(m["path_end_time"])
    # the tool converges to the path and stays within 1 mm of it
    assert m["tool_convergence_time"] < 2.0
    after = logs["t"] >= m["tool_convergence_time"]
    assert np.all(logs["tool_error"][after] < 1e-3)
    assert m["tool_error_final"] < 1e-6
    # at rest at the end of the path
    assert np.max(np.abs(logs["x"][-1, 2:])) < 1e-2
    # no failed solve, no fallback, anywhere (the end of the path included)
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0


@pytest.fixture(scope="module")
def default_run():
    config = arm.Config(meshcat=False)
    return config, arm.run(config, progress=False)


def test_the_default_start_converges_to_the_circle(default_run, documented_metrics):
    config, result = default_run
    documented_metrics(arm, result.metrics)
    check_closed_loop(result, config)
    # every sample's solve converged (KKT residual <= 1e-6), or, on at most 1 % of them,
    # stopped where no step could decrease the merit within rounding, its residual within
    # 1.5 times the tolerance (a step of ~4e-8, scaled, moves the merit by ~1e-14)
    converged = np.asarray(result.logs["converged"], dtype=bool)
    assert np.all(converged | (np.asarray(result.logs["kkt"]) <= 1.5e-6))
    assert np.count_nonzero(~converged) <= 0.01 * converged.size
    # the start is 0.25 m off the path: the torques saturate while the tool gets there
    assert np.abs(result.logs["sample_u"]).max() > TORQUE - 1.0


def test_the_error_is_the_forward_kinematics_of_the_urdf_plant(default_run):
    """The model's output map is the URDF's tool frame: h(q) = (x, z) of frame `tool`."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from drake_mpfc.plants.two_link_arm import ConfigureParser

    _, result = default_run
    plant = MultibodyPlant(0.0)
    ConfigureParser(Parser(plant)).AddModelsFromUrl("package://drake_mpfc/two_link_arm.urdf")
    plant.Finalize()
    context = plant.CreateDefaultContext()
    model = arm.tool_model()
    for x in result.logs["x"][::50]:
        plant.SetPositions(context, x[:2])
        p = plant.GetFrameByName("tool").CalcPoseInWorld(context).translation()
        np.testing.assert_allclose(model.h(x), p[[0, 2]], atol=1e-9)


@pytest.mark.parametrize("x0", arm.INITIAL_CONDITIONS[1:])
def test_other_starts_converge_with_real_time_iterations(x0):
    config = arm.Config(x0=x0, mode=Mode.RTI, meshcat=False)
    check_closed_loop(arm.run(config, progress=False), config)


def test_the_lemniscate_converges_too():
    config = arm.Config(figure=arm.Figure.LEMNISCATE, meshcat=False, duration=6.0)
    check_closed_loop(arm.run(config, progress=False), config)


def test_the_zero_path_error_terminal_constraint_holds_in_every_prediction():
    """terminal=True: e = h(q) - p(θ) = 0 and e' = J(q) q' - p'(θ) θ' = 0 at t_k + T_p, in
    the whole closed loop (a QP Clarabel fails on numerically is solved once more with a
    stronger regularisation: no failed solve remains)."""
    from drake_mpfc.scenarios.path_following import path_following_metrics, simulate_robot_loop

    config = arm.Config(terminal=True, meshcat=False)
    h, logs, error = simulate_robot_loop(arm.build, config, config.x0, None, None, False,
                                         None, "arm_cartesian")
    assert error is None
    pb = h.loop.controller.problem
    log = h.loop.decisions
    assert np.all(log.column("success"))
    for x_end in log.column("x_end"):
        x, z = x_end[:4], x_end[4:]
        e = pb.plant.h(x) - pb.path(z[0])
        e_dot = pb.plant.output_rate(x, pb.u_offset)[0] - pb.path.derivatives(
            np.array([z[0]]), 1)[1, 0] * z[1]
        assert np.abs(e).max() < 1e-6 and np.abs(e_dot).max() < 1e-6
    metrics = path_following_metrics("arm_cartesian", h.loop.controller, logs)
    assert metrics["final_path_error"] < 1e-6 and np.isfinite(metrics["path_end_time"])
    assert metrics["solver"]["failures"] == 0 and metrics["solver"]["fallbacks"] == 0


@pytest.mark.parametrize("kind", [arm.PredictionModel.HAND_WRITTEN,
                                  arm.PredictionModel.MULTIBODY])
def test_symbolic_hand_written_and_multibody_models_give_the_same_closed_loop(kind):
    config = arm.Config(meshcat=False, duration=0.5)
    a = arm.run(config, progress=False)
    b = arm.run(replace(config, model=kind), progress=False)
    for key in ("x", "z", "sample_u", "sample_v"):
        np.testing.assert_allclose(a.logs[key], b.logs[key], rtol=1e-6, atol=1e-6)
    for key in ("tool_error_final", "max_joint_speed", "max_node_joint_speed"):
        np.testing.assert_allclose(a.metrics[key], b.metrics[key], rtol=1e-6, atol=1e-8)
    assert a.metrics["solver"]["failures"] == b.metrics["solver"]["failures"] == 0


@pytest.mark.parametrize("kwargs, message", [
    (dict(center=(0.02, 0.0), size=0.05), "leaves the workspace"),
    (dict(size=1.5), "leaves the workspace"),
    (dict(figure="square"), "figure must be one of"),
    (dict(model="fast"), "model must be one of"),
    (dict(x0=(0.0, 1.0, 9.0, 0.0)), "joint speeds"),
    (dict(x0=(0.0, np.nan, 0.0, 0.0)), "finite"),
    (dict(size=-0.1), "size > 0"),
])
def test_config_refuses_nonsense(kwargs, message):
    with pytest.raises(ValueError, match=message):
        arm.Config(**kwargs)


def test_inverse_kinematics_inverts_the_tool_map():
    model = arm.tool_model()
    for y in ([1.2, -0.5], [0.7, -1.0], [1.5, 0.2]):
        for elbow in (1.0, -1.0):
            q = arm.inverse_kinematics(y, elbow)
            assert np.sign(q[1]) == elbow
            np.testing.assert_allclose(model.h(np.r_[q, 0.0, 0.0]), y, atol=1e-12)
    with pytest.raises(ValueError, match="cannot reach"):
        arm.inverse_kinematics([3.0, 0.0])


def test_a_run_with_an_output_directory_writes_figures_and_the_meshcat_playback(tmp_path):
    pytest.importorskip("matplotlib")
    import shutil

    if shutil.which("dot") is None:
        pytest.skip("graphviz's dot not installed")
    from pydrake.geometry import Meshcat

    meshcat = Meshcat()
    result = arm.run(arm.Config(duration=0.1), out_dir=tmp_path, progress=False,
                     meshcat=meshcat)
    names = sorted(p.name for p in result.figures)
    assert names == ["arm_cartesian_closed_loop.png", "meshcat.html"]
    # the Cartesian path, the traced tool path and the reference marker are in the scene
    assert all(meshcat.HasPath(p) for p in ("/path_following/path", "/path_following/trace/0",
                                          "/path_following/reference"))
    assert (tmp_path / "meshcat.html").stat().st_size > 100_000
    assert (tmp_path / "diagram.svg").stat().st_size > 1000


def check_speed_run(result, config):
    logs, m = result.logs, result.metrics
    assert np.all(np.abs(logs["sample_u"]) <= TORQUE + 1e-6)
    assert np.all(np.abs(logs["sample_v"]) <= config.v_bound + 1e-6)
    assert m["max_node_joint_speed"] <= SPEED - config.speed_margin + 1e-6
    theta_dot = logs["z"][:, 1]
    assert theta_dot.min() >= -1e-9 and theta_dot.max() <= config.theta_dot_max + 1e-9
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0
    after = logs["t"] >= m["tool_convergence_time"]
    assert m["tool_convergence_time"] < 1.0
    assert np.all(logs["tool_error"][after] < 1e-3)


def test_velocity_assignment_moves_the_tool_at_the_reference_speed():
    """speed_reference = 0.3 m/s: once the tool is on the circle (and a horizon before its
    end) |J(q) q'| stays within 2 % of 0.3 m/s."""
    config = arm.Config(meshcat=False, speed_reference=0.3, mode=Mode.RTI, duration=2.5)
    result = arm.run(config, progress=False)
    check_speed_run(result, config)
    m = result.metrics
    assert m["speed_window"] > 2.0
    assert m["speed_error_max"] < 0.02 and m["speed_error_mean"] < 0.005


def test_an_infeasible_speed_reference_is_followed_as_fast_as_the_bounds_allow():
    """0.8 m/s is above the bound θ' <= 0.5: the tool goes slower, every bound holds."""
    config = arm.Config(meshcat=False, speed_reference=0.8, mode=Mode.RTI, duration=1.5)
    result = arm.run(config, progress=False)
    check_speed_run(result, config)
    after = result.logs["t"] > 0.8
    assert np.all(result.logs["z"][after, 1] > config.theta_dot_max - 0.02)
