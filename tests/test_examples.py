"""Every script in examples/ runs: a short simulation without MeshCat, checked for progress.

Each example is loaded from its file (examples/ is not a package) and its ``main`` called
with a short ``--duration``; the MPFC must have moved along the path (θ grew, θ' >= 0)
and brought the path error below its initial value, without solver failures. The plant
of your own (own_plant) runs to the end of its path.
"""

import runpy
from pathlib import Path

import numpy as np
import pytest

from drake_mpfc.plants.two_link_arm import wrap_to_branch
from drake_mpfc.scenarios import car_mpfc, robot_mpfc

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def example_main(name):
    return runpy.run_path(str(EXAMPLES / f"{name}.py"), run_name=name)["main"]


def test_every_example_is_smoke_tested():
    assert {p.stem for p in EXAMPLES.glob("*.py")} == {"robot_mpfc", "car_mpfc", "custom_path",
                                                      "own_plant"}


@pytest.mark.parametrize("name, scenario, duration", [
    ("car_mpfc", car_mpfc, 0.2),
    ("robot_mpfc", robot_mpfc, 0.05),
])
def test_scenario_example_runs_and_approaches_the_path(name, scenario, duration, capsys):
    metrics = example_main(name)(["--duration", str(duration), "--no-meshcat"])
    assert f'"scenario": "{name}"' in capsys.readouterr().out  # the metrics are printed
    config = scenario.Config()
    pb = scenario.problem(config)
    y0 = np.asarray(config.x0) @ pb.output_constant_jacobian.T
    p0 = pb.path(config.theta0)
    if pb.periodic_states:  # the robot's joints: the controller picks the path's 2π-branch
        y0 = wrap_to_branch(y0, p0)
    assert metrics["sim_time"] == pytest.approx(duration)
    assert metrics["theta_final"] > config.theta0
    assert metrics["min_theta_dot"] >= 0.0
    assert metrics["final_path_error"] < np.linalg.norm(y0 - p0)
    assert metrics["solver"]["failures"] == 0


def test_custom_path_example_follows_the_users_spline(capsys):
    out = example_main("custom_path")(["--duration", "0.5"])
    assert "|x - p(θ)|" in capsys.readouterr().out
    path = out["path"]
    np.testing.assert_allclose(path(path.domain[1])[:2], [0.0, 0.0], atol=1e-12)  # last waypoint
    initial_error = np.linalg.norm(np.array([-20.0, 1.0, 0.0]) - path(path.domain[0]))
    assert path.domain[0] < out["theta"] < path.domain[1]
    assert out["path_error"] < 0.5 * initial_error


def test_own_plant_example_follows_its_path_to_the_end(tmp_path, capsys):
    out = example_main("own_plant")(["--out", str(tmp_path)])  # the whole run, 8 s
    assert "final path error" in capsys.readouterr().out
    logs, pb, metrics = out["logs"], out["problem"], out["metrics"]
    t, x, z = logs["t"], logs["x"], logs["z"]
    error = np.linalg.norm(x[:, :2] - pb.path(np.clip(z[:, 0], *pb.path.domain)), axis=1)
    assert error[0] == pytest.approx(0.8)  # started beside the path
    assert np.max(error[t >= 3.0]) < 1e-2  # converged after the transient ...
    assert error[-1] < 1e-3  # ... and stopped on it
    assert np.min(z[:, 1]) >= -1e-12 and np.min(logs["sample_z"][:, 1]) >= -1e-12  # θ' >= 0
    assert z[-1, 0] == pytest.approx(pb.path.domain[1], abs=1e-3)  # θ at the end of the path
    assert metrics["path_end_time"] is not None and metrics["path_end_time"] < t[-1]
    lower, upper = pb.plant.input_bounds.lower, pb.plant.input_bounds.upper
    for u in (logs["sample_u"], logs["u"]):  # every sample, as decided and as applied
        assert np.all((lower <= u) & (u <= upper))
    assert np.all((pb.v_bounds[0] <= logs["sample_v"]) & (logs["sample_v"] <= pb.v_bounds[1]))
    assert np.max(x[:, 3]) <= 1.5 + 1e-6  # the speed bound (soft in the OCP)
    assert not logs["fallback"].any() and logs["converged"].all()  # no failed solve
    assert metrics["solver"]["failures"] == 0
    assert (tmp_path / "metrics.json").exists() and (tmp_path / "own_plant.png").exists()
