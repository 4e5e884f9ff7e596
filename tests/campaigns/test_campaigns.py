"""Campaigns on Dask: rows of every run (those that raise, hang or die included), the same
table for the same seed, resuming, and grids refused before anything runs."""

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from drake_mpfc.campaigns import (
    OUTCOMES,
    Campaign,
    CampaignError,
    columns,
    is_timing_column,
    outcomes,
    read_results,
)
from drake_mpfc.campaigns.grid import run_seed
from drake_mpfc.campaigns.progress import Progress
from drake_mpfc.cli import main
from drake_mpfc.scenarios.base import flatten_metrics, to_jsonable

from .conftest import SCENARIO_MODULE

FAULTS = ["none", "raise", "hang", "exit"]


@pytest.fixture(scope="module")
def faulty(scenario_path, tmp_path_factory):
    """A campaign of the test scenario on a LocalCluster of 2 workers, through the CLI:
    x0[0] in {0, 1, 2} times the four faults (x0[1] = 0.5), 2 s per run at most."""
    out = tmp_path_factory.mktemp("faulty")
    status = main(["sweep", SCENARIO_MODULE, "--grid", "x0[0]=linspace(0, 2, 3)", "--grid",
                   f"fault={json.dumps(FAULTS)}", "--grid", "x0[1]=[0.5]", "--set", "noise=0.5",
                   "--set", "seed=4", "--timeout", "2",
                   "--workers", "2", "--no-progress", "--out", str(out)])
    return status, out


def _without_timing(table):
    return {name: table.column(name).to_pylist() for name in table.column_names
            if not is_timing_column(name)}


def test_every_run_has_a_row_those_that_raise_hang_or_die_as_errors(faulty):
    status, out = faulty
    assert status == 0
    rows = read_results(out).to_pylist()
    assert [r["run_id"] for r in rows] == list(range(12))
    for row in rows:
        assert row["x0[0]"] == [0.0, 1.0, 2.0][row["run_id"] // 4]
        assert row["fault"] == FAULTS[row["run_id"] % 4]
        if row["fault"] == "none":
            assert row["status"] == "ok" and row["error"] is None
            noise = 0.5 * np.random.default_rng(4).normal()  # --set seed: not derived
            assert row["final_path_error"] == pytest.approx(math.hypot(row["x0[0]"], 0.5)
                                                            + noise)
            assert row["solver.failures"] == int(row["x0[0]"] > 0.5)
        else:
            assert row["status"] == "error" and row["final_path_error"] is None
    messages = {r["fault"]: r["error"] for r in rows if r["fault"] != "none"}
    assert "RuntimeError: deliberate failure" in messages["raise"]
    assert messages["hang"].startswith("timed out after 2 s")
    assert messages["exit"] == "the run's process died (exit status 3)"
    assert not list((out / "parts").glob("*.parquet"))  # compacted


def test_outcomes_and_figures_of_the_campaign(faulty, tmp_path):
    pytest.importorskip("matplotlib")
    _, out = faulty
    cols = columns(read_results(out))
    code = outcomes(cols)
    ok = cols["status"] == "ok"
    assert np.all(code[~ok] == OUTCOMES.index("error"))
    # x0 = (0, 0.5): no failure, the end at 1.5 but the final error 0.5 > 1e-2: slow;
    # x0[0] = 1, 2: solver.failures = 1, the final error > 1e-2
    assert np.all(code[ok & (cols["x0[0]"] == 0.0)] == OUTCOMES.index("slow"))
    assert np.all(code[ok & (cols["x0[0]"] > 0.5)] == OUTCOMES.index("failed solves"))
    # at the end within 1e-2, without and with failed solves; not at the end, no failure
    four = {"run_id": np.arange(4), "status": np.array(["ok"] * 4, dtype=object),
            "final_path_error": np.array([1e-3, 1e-3, 1e-3, 1e-3]),
            "path_end_time": np.array([2.0, 2.0, np.nan, np.nan]),
            "solver.failures": np.array([0.0, 3.0, 0.0, 3.0])}
    assert [OUTCOMES[k] for k in outcomes(four)] == ["reached", "recovered", "slow",
                                                     "failed solves"]
    status = main(["figures", "robot_mpfc", "--campaign", str(out), "--out", str(tmp_path)])
    assert status == 0
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["campaign_histograms.png", "campaign_path_end_time.png",
                     "robot_fig_5_8_region.png"]


def test_progress_line_reports_done_failed_rate_and_time_left():
    line = Progress(10, enabled=False).line(4, 1, 8.0)
    assert "4/10 runs" in line and "1 failed" in line
    assert "0.50 runs/s" in line and "0:12 left" in line  # 6 runs at 0.5 runs/s


def test_timing_columns_are_those_the_machine_decides():
    for name in ("wall_time", "solver.solve_ms_median", "solver.feedback_ms_p99",
                 "solver.deadline_misses", "solver.time_limited"):
        assert is_timing_column(name), name
    for name in ("solver.failures", "solver.converged", "final_path_error", "x0[1]"):
        assert not is_timing_column(name), name


def test_car_campaign_rows_are_the_runs_and_repeat_for_a_seed(dask_cluster, tmp_path):
    from drake_mpfc.scenarios import car_mpfc
    from drake_mpfc.scenarios.overrides import apply_overrides

    args = dict(grid=["x0[1]=[0.5, 1.0]"], overrides=["measurement_noise=[0.01, 0.01, 0.001]"],
                duration=0.2, seed=7)
    tables = []
    for k in range(2):
        campaign = Campaign("car_mpfc", **args)
        summary = campaign.run(tmp_path / str(k), scheduler=dask_cluster, progress=False)
        assert (summary.ran, summary.failed) == (2, 0)
        tables.append(read_results(tmp_path / str(k)))
    assert _without_timing(tables[0]) == _without_timing(tables[1])
    rows = tables[0].to_pylist()
    assert [r["faults.seed"] for r in rows] == [run_seed(7, 0), run_seed(7, 1)]
    # the row of run 1 is what `run` gives for its Config
    config = apply_overrides(car_mpfc.Config(), list(campaign.tasks[1].assignments))
    assert config.x0[1] == 1.0 and config.seed == run_seed(7, 1)
    direct = dict(flatten_metrics(to_jsonable(car_mpfc.run(config, duration=0.2,
                                                           progress=False).metrics)))
    for name, value in direct.items():
        if not is_timing_column(name):
            assert rows[1][name] == value, name


def test_resume_runs_only_the_missing_rows(dask_cluster, tmp_path):
    grid = ["x0[0]=[0, 1]", "x0[1]=[0, 1]"]
    first = Campaign(SCENARIO_MODULE, grid=grid).run(tmp_path, scheduler=dask_cluster,
                                                     progress=False)
    assert (first.ran, first.skipped) == (4, 0)
    table = read_results(tmp_path)
    kept = table.filter(np.isin(table.column("run_id").to_numpy(), [0, 3]))
    pq.write_table(kept, tmp_path / "results.parquet")  # as if stopped after two runs
    again = Campaign(SCENARIO_MODULE, grid=grid).run(tmp_path, scheduler=dask_cluster,
                                                     resume=True, progress=False)
    assert (again.total, again.ran, again.skipped) == (4, 2, 2)
    rows = read_results(tmp_path).to_pylist()
    assert [r["run_id"] for r in rows] == [0, 1, 2, 3]
    old = {r["run_id"]: r for r in kept.to_pylist()}
    assert rows[0] == old[0] and rows[3] == old[3]  # not run again (same wall_time)
    with pytest.raises(CampaignError, match="holds another campaign"):
        Campaign(SCENARIO_MODULE, grid=["x0[0]=[0, 2]"]).run(tmp_path, resume=True)
    with pytest.raises(CampaignError, match="already holds a campaign"):
        Campaign(SCENARIO_MODULE, grid=grid).run(tmp_path)


def test_random_draws_derive_from_seed_and_index(scenario_path):
    def points(seed, samples):
        return Campaign(SCENARIO_MODULE, random=["x0[0]=uniform(-1, 1)"], samples=samples,
                        seed=seed).points

    assert points(3, 4)[:2] == points(3, 2)
    assert points(3, 2) != points(4, 2)
    assert all(-1 <= p["x0[0]"] <= 1 for p in points(3, 4))


@pytest.mark.parametrize("grid, message", [
    ("speed[0]=[1, 2]", "unknown field 'speed' of Config; valid fields: x0, fault"),
    ("x0[2]=[1, 2]", "index 2 out of range; x0 has 2 components"),
    ("noise[0]=[1]", "noise has no components"),
    ("x0[0]=[]", "the list of values is empty"),
    ("x0[0]=linspace(0, 1)", "linspace(a, b, n) needs two numbers and a count"),
    ("x0[0]=[0, 1", "is neither a JSON list nor linspace"),
    ("x0 = 1", "expected a list of values"),
    ('fault=["none", "melt"]', "run 1 (fault=\"melt\"): --set fault"),
])
def test_bad_grids_are_refused_before_anything_runs(scenario_path, tmp_path, capsys, grid,
                                                    message):
    out = tmp_path / "out"
    assert main(["sweep", SCENARIO_MODULE, "--grid", grid, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_bad_random_axes_and_samples_are_refused(scenario_path, capsys, tmp_path):
    for extra, message in ((["--random", "x0[0]=uniform(1, 0)"], "lo < hi"),
                           (["--random", "x0[0]=normal(0, 1)"], "expected uniform(lo, hi)"),
                           (["--random", "x0[0]=uniform(0, 1)"], "needs --samples"),
                           (["--samples", "3", "--grid", "x0[0]=[1]"], "needs at least one")):
        assert main(["sweep", SCENARIO_MODULE, *extra, "--out", str(tmp_path / "x")]) == 2
        assert message in capsys.readouterr().err
