"""The UR5 draws a tilted circle at 0.2 m/s (output MPFC in 3-D with velocity assignment).

What must hold in a short closed loop (URDF plant, prediction by `MultibodyPlantModel`,
real-time iterations): the flange converges to the circle (error below 1 mm once
converged), moves at the reference speed (within 2 % one horizon later), θ' >= 0, the
URDF's effort limits at every sample and its joint position and speed limits at the
nodes, no failed solve.
"""

from __future__ import annotations

from importlib import metadata

import numpy as np
import pytest

try:
    metadata.distribution("example-robot-data")
except metadata.PackageNotFoundError:
    pytest.skip("the extra robots (example-robot-data) is not installed",
                allow_module_level=True)

from drake_mpfc.plants.robots import ur5_plant  # noqa: E402
from drake_mpfc.scenarios import get_scenario  # noqa: E402
from drake_mpfc.scenarios import ur5_path as ur  # noqa: E402


@pytest.fixture(scope="module")
def short_run():
    config = ur.Config(meshcat=False, duration=1.5)
    return config, ur.run(config, progress=False)


def test_the_flange_converges_to_the_circle_at_the_reference_speed(short_run,
                                                                  documented_metrics):
    config, result = short_run
    m, logs = result.metrics, result.logs
    documented_metrics(ur, m)
    assert m["tool_convergence_time"] < 0.5
    assert m["tool_error_max_converged"] < 1e-3
    assert m["speed_window"] > 0.5
    assert m["speed_error_max"] < 0.02
    theta_dot = logs["z"][:, 1]
    assert theta_dot.min() >= -1e-9 and theta_dot.max() <= config.theta_dot_max + 1e-9
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0


def test_the_urdf_limits_hold(short_run):
    config, result = short_run
    plant = ur5_plant()
    m, logs = result.metrics, result.logs
    torque = plant.GetEffortUpperLimits()
    assert np.all(np.abs(logs["sample_u"]) <= torque + 1e-6)
    speed = plant.GetVelocityUpperLimits()
    assert np.all(np.array(m["max_node_joint_speed"]) <= speed - config.speed_margin + 1e-6)
    assert np.all(np.array(m["max_node_joint_position"])
                  <= plant.GetPositionUpperLimits() + 1e-6)
    # between the nodes the plant stays near the limits (the start is 0.21 m off the path:
    # torques and speeds saturate while the flange gets there)
    assert np.all(np.array(m["max_joint_speed"]) <= speed + 1e-2)
    assert np.abs(logs["sample_u"]).max(axis=0)[0] > torque[0] - 1.0


def test_it_is_registered():
    assert get_scenario("ur5_path") is ur


@pytest.fixture(scope="module")
def playback(tmp_path_factory):
    """A 0.4 s run with an output directory: figures and the MeshCat page."""
    pytest.importorskip("matplotlib")
    import shutil

    if shutil.which("dot") is None:
        pytest.skip("graphviz's dot not installed")
    from pydrake.geometry import Meshcat

    meshcat, out = Meshcat(), tmp_path_factory.mktemp("ur5")
    result = ur.run(ur.Config(duration=0.4), out_dir=out, progress=False, meshcat=meshcat)
    return meshcat, out, result


def test_a_run_with_an_output_directory_writes_figures_and_the_meshcat_playback(playback):
    meshcat, out, result = playback
    names = sorted(p.name for p in result.figures)
    assert names == ["meshcat.html", "ur5_path_closed_loop.png"]
    assert all(meshcat.HasPath(p) for p in ("/path_following/path", "/path_following/trace/0",
                                          "/path_following/reference"))
    # the robot's visual meshes are in the scene
    assert (out / "meshcat.html").stat().st_size > 1_000_000


@pytest.mark.browser
def test_the_playback_shows_the_ur5_its_path_the_trace_and_the_reference(
        playback, screenshot, colour_pixels):
    """Headless Chromium: the UR5's (white) meshes, the path, the tool's trace and the
    reference marker in the scene, below the legend."""
    from matplotlib.image import imread

    from drake_mpfc.viz.meshcat import DESIRED, REFERENCE, TRACED

    png = screenshot(playback[1] / "meshcat.html", timeout=120.0)  # 11 MB of meshes
    colours = {name: (c.r(), c.g(), c.b()) for name, c in
               (("path", DESIRED), ("trace", TRACED), ("reference", REFERENCE))}
    scene = colour_pixels(png, colours, (slice(140, None), slice(None)))
    assert scene["path"] > 150 and scene["trace"] > 50 and scene["reference"] > 40, scene
    # the background is a grey-blue gradient below 0.8; the UR5's meshes are near white
    bright = imread(png)[140:, :, :3].min(axis=-1) > 0.88
    assert bright.sum() > 800, int(bright.sum())


@pytest.mark.parametrize("center, radius", [((1.5, 0.0, 0.4), 0.15), ((0.5, -0.35, 0.4), 0.4)])
def test_a_path_leaving_the_reach_is_refused_at_construction(center, radius):
    """Far away (the first sample already out of reach) and partly out of reach (the
    circle's start reachable, a later sample not): a clear error before anything runs."""
    with pytest.raises(ValueError, match="out of reach|cannot reach"):
        ur.problem(ur.Config(center=center, radius=radius))


def test_the_samples_of_the_default_path_are_reached_by_the_tool():
    model = ur.tool_model()
    config = ur.Config()
    path = ur.circle(config.center, config.radius, config.tilt)
    points = path(np.linspace(*path.domain, 9))
    q = model.check_reach(points, config.q0)
    x = np.hstack([q, np.zeros_like(q)])
    np.testing.assert_allclose(model.h(x), points, atol=1e-9)


@pytest.mark.slow
def test_a_full_lap_and_the_stop_at_the_end_of_the_circle():
    """The whole open circle (4.7 s at 0.2 m/s) and its end: the tool within 1 mm once
    converged and at the reference speed to 2 %, no failed solve, and θ brought to rest at
    θ = 0 by the braking speed reference without passing it (the reduced form is
    the 1.5 s run above)."""
    config = ur.Config(meshcat=False, duration=6.0)
    result = ur.run(config, progress=False)
    m, z = result.metrics, result.logs["z"]
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0
    assert m["tool_error_max_converged"] < 1e-3 and m["speed_error_max"] < 0.02
    assert z[:, 0].max() <= 1e-9 and z[:, 1].min() >= -1e-9
    assert abs(z[-1, 0]) < 1e-6 and abs(z[-1, 1]) < 1e-6


@pytest.mark.parametrize("q0", [
    (-0.3, -1.6, 2.0, -2.2, -1.4, 0.0),
    pytest.param((0.4, -1.0, 1.4, -1.9, -1.57, 0.3), marks=pytest.mark.slow),
])
def test_other_home_postures_converge_to_the_circle(q0):
    """From other postures at rest off the path: the tool within 1 mm once converged, at
    the reference speed to 2 %, no failed solve."""
    result = ur.run(ur.Config(meshcat=False, duration=1.5, q0=q0), progress=False)
    m = result.metrics
    assert m["tool_convergence_time"] < 0.5
    assert m["tool_error_max_converged"] < 1e-3 and m["speed_error_max"] < 0.02
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0
