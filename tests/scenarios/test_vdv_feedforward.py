"""The vdv_feedforward scenario (Section 4.4.2): minimum-time feedforward applied to Drake's
simulation of the reactor (4.62) keeps the output on the paths and meets every constraint."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from drake_mpfc.cli.overrides import apply_overrides
from drake_mpfc.plants.van_de_vusse import VanDeVusseModel
from drake_mpfc.scenarios import describe, get_scenario
from drake_mpfc.scenarios.base import read_metrics, write_logs, write_metrics
from drake_mpfc.scenarios.vdv_feedforward import PATHS, Config, run, simulate_feedforward, solve
from drake_mpfc.thesis.van_de_vusse import vdv_path_p1, vdv_path_p2

FAST = Config(intervals=24, samples_per_interval=50, hold=0.01)


@pytest.fixture(scope="module")
def solved():
    return solve(FAST)


@pytest.fixture(scope="module")
def fast_run(solved):
    return simulate_feedforward(FAST, solved)


def test_registered_with_its_section():
    module = get_scenario("vdv_feedforward")
    summary, section = describe(module)
    assert section == "4.4.2" and "Van de Vusse" in summary


def test_transition_times_against_the_thesis(fast_run, documented_metrics):
    """P1 in < 0.2 h, P2 in ≈ 0.06 h, total ≈ 0.26 h or less, against the heuristic's 1.0 h."""
    documented_metrics(get_scenario("vdv_feedforward"), fast_run.metrics)
    times = fast_run.metrics["transition_times"]
    assert set(times) == {"P1", "P2", "total"}
    assert times["P1"] < 0.2 and 0.04 < times["P2"] < 0.07
    assert times["total"] == pytest.approx(times["P1"] + times["P2"])
    assert times["total"] < 0.3 < fast_run.metrics["thesis_transition_times"]["heuristic"]
    assert set(fast_run.metrics["steady_state_consistency"].values()) == {"strong"}


def test_simulated_output_stays_on_the_path(fast_run):
    """Drake integrates (4.62) under the sampled u(t): h(x(t)) = p(θ(t)) up to the sampling
    of u (first-order hold) and the integrator's accuracy."""
    m, logs = fast_run.metrics, fast_run.logs
    assert m["max_path_error"] < 1e-5
    assert m["max_path_error"] == max(m["path_error"].values())
    model = VanDeVusseModel()
    for name, path in zip(PATHS, (vdv_path_p1(), vdv_path_p2())):
        t, x = logs[f"{name}_t"], logs[f"{name}_x"]
        T = m["transition_times"][name]
        assert t[0] == 0.0 and t[-1] > T
        # at rest at the path's end: the steady state with output p(θ1), and it stays there
        end = t >= T
        xs, _ = model.steady_state(path(path.domain[1]))
        assert np.max(np.abs(x[end] - xs)) < 1e-5
        assert np.max(np.abs(model.f(x[end][-1], logs[f"{name}_u"][-1]))) < 1e-3


def test_path_error_is_the_sampling_of_u_only(solved):
    """Halving the sampling step of the first-order hold quarters the path error: the
    feedforward Ψ(z(t)) itself is exact, what remains is the interpolation of u."""
    errors = [simulate_feedforward(replace(FAST, samples_per_interval=s), solved)
              .metrics["max_path_error"] for s in (10, 20)]
    assert 3.5 < errors[0] / errors[1] < 4.5


def test_every_constraint_holds_in_simulation_and_between_the_nodes(fast_run):
    m = fast_run.metrics
    assert m["max_input_violation"] == 0.0 and m["max_state_violation"] == 0.0
    for check in m["fine_grid"].values():
        assert check["max_input_violation"] == 0.0 and check["max_state_violation"] == 0.0
        assert check["min_path_speed"] > -1e-10 and check["end_state_error"] < 1e-9
    # some constraint is active (minimum time presses against a bound)
    x, u = fast_run.logs["P1_plan_x"], fast_run.logs["P1_plan_u"]
    assert min(x[:, 0].min() - 2.0, u[:, 1].min() - 106.2) < 1e-3
    assert 115.0 - fast_run.logs["P2_plan_u"][:, 1].max() < 1e-3


def test_solver_report(fast_run):
    for s in fast_run.metrics["solver"].values():
        assert s["status"] == "converged" and s["kkt_residual"] < 1e-6
        assert s["iterations"] > 0 and s["v_max"] == 1e6
    assert fast_run.metrics["junction_gap_y2"] == pytest.approx(0.0064, abs=2e-4)


def test_diagram_feeds_each_reactor_from_its_steady_state(fast_run):
    """At t = 0 each reactor sits at the steady state of p(θ0) and its feedforward source
    gives the stationary input there (Lemma 4.2 ii: a consistent initial condition)."""
    diagram, model = fast_run.diagram, VanDeVusseModel()
    context = diagram.CreateDefaultContext()
    for name, path in zip(PATHS, (vdv_path_p1(), vdv_path_p2())):
        xs, us = model.steady_state(path(path.domain[0]))
        reactor = diagram.GetSubsystemByName(f"reactor_{name}")
        source = diagram.GetSubsystemByName(f"feedforward_{name}")
        x0 = reactor.get_state_output_port().Eval(
            reactor.GetMyContextFromRoot(context))
        u0 = source.get_output_port().Eval(source.GetMyContextFromRoot(context))
        np.testing.assert_allclose(x0, xs, rtol=1e-12)
        np.testing.assert_allclose(u0, us, rtol=1e-9)


def test_metrics_and_figures_are_written(fast_run, tmp_path):
    pytest.importorskip("matplotlib")
    write_metrics(fast_run.metrics, tmp_path)
    write_logs(fast_run.logs, tmp_path)
    stored = read_metrics(tmp_path)
    assert stored["transition_times"]["total"] == pytest.approx(
        fast_run.metrics["transition_times"]["total"])
    paths = get_scenario("vdv_feedforward").figures(tmp_path, config=FAST)
    assert sorted(p.name for p in paths) == ["vdv_fig_4_6.png", "vdv_fig_4_7.png",
                                            "vdv_fig_4_8.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_config_is_validated():
    with pytest.raises(ValueError, match="v_max"):
        apply_overrides(Config(), ["v_max_p1=0"])
    with pytest.raises(ValueError, match="intervals"):
        Config(intervals=2)
    assert apply_overrides(Config(), ["v_max_p2=2e6"]).v_max_p2 == 2e6


@pytest.mark.slow
def test_default_run_matches_the_thesis():
    result = run(Config(), progress=False)
    times = result.metrics["transition_times"]
    assert times["P1"] < 0.2 and times["P2"] == pytest.approx(0.06, abs=0.01)
    assert times["total"] < 0.26
    assert result.metrics["max_path_error"] < 1e-5
    assert result.metrics["max_input_violation"] == 0.0
    assert result.metrics["max_state_violation"] == 0.0
