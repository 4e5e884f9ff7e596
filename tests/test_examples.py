"""Every script in examples/ runs: a short simulation without MeshCat, checked for progress.

Each example is loaded from its file (examples/ is not a package) and its ``main`` called
with a short ``--duration``; the MPFC must have moved along the path (θ grew, θ' >= 0)
and brought the path error below its initial value, without solver failures.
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
    assert {p.stem for p in EXAMPLES.glob("*.py")} == {"robot_mpfc", "car_mpfc", "custom_path"}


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
