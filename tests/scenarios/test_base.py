"""Scenario infrastructure: simulation, metrics, solver summaries, the registry."""

from __future__ import annotations

import enum
import io
import json
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Integrator

from drake_mpfc.controllers.status import SolverStatus
from drake_mpfc.ocp.sqp import SQPStatus
from drake_mpfc.scenarios import SCENARIOS, describe, get_scenario
from drake_mpfc.scenarios.base import (
    Result,
    read_logs,
    simulate,
    solver_summary,
    write_logs,
    write_metrics,
)


class Penalty(enum.Enum):
    LINEAR = "E1"
    QUADRATIC = "E2"


def integrator_diagram():
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("rate", ConstantVectorSource([2.0]))
    integrator = builder.AddNamedSystem("integrator", Integrator(1))
    builder.Connect(source.get_output_port(), integrator.get_input_port())
    return builder.Build(), integrator


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_simulate_runs_silently_without_a_terminal():
    diagram, integrator = integrator_diagram()
    stream = io.StringIO()
    simulator = simulate(diagram, None, 1.5, progress=True, stream=stream)
    context = integrator.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_allclose(integrator.get_output_port().Eval(context), [3.0])
    assert stream.getvalue() == ""


def test_simulate_draws_progress_on_a_terminal_and_continues_a_simulator():
    diagram, integrator = integrator_diagram()
    simulator = Simulator(diagram)
    stream = FakeTerminal()
    simulate(diagram, simulator, 1.0, progress=True, chunks=4, label="demo", stream=stream)
    simulate(diagram, simulator, 1.0, progress=False, stream=stream)
    assert simulator.get_context().get_time() == pytest.approx(2.0)
    text = stream.getvalue()
    assert "demo [" in text and "100%" in text and text.endswith("\n")
    context = integrator.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_allclose(integrator.get_output_port().Eval(context), [4.0])


def test_simulate_accepts_a_context_and_refuses_bad_arguments():
    diagram, _ = integrator_diagram()
    context = diagram.CreateDefaultContext()
    simulator = simulate(diagram, context, 0.5, progress=False)
    assert simulator.get_context().get_time() == pytest.approx(0.5)
    with pytest.raises(ValueError, match="duration"):
        simulate(diagram, None, -1.0)
    with pytest.raises(ValueError, match="duration"):
        simulate(diagram, None, math.nan)
    other, _ = integrator_diagram()
    with pytest.raises(ValueError, match="does not simulate"):
        simulate(diagram, Simulator(other), 1.0)
    with pytest.raises(TypeError):
        simulate(diagram, "context", 1.0)


def test_write_metrics_converts_numpy_and_nan(tmp_path):
    metrics = {
        "cost": np.float64(1.5),
        "samples": np.int64(3),
        "ok": np.bool_(True),
        "final_error": np.array([0.1, np.nan]),
        "worst": math.inf,
        "penalty": Penalty.QUADRATIC,
        "solver": {"median_ms": np.float32(2.5)},
        "pair": (1, 2),
    }
    path = write_metrics(metrics, tmp_path / "run")
    assert path == tmp_path / "run" / "metrics.json"
    data = json.loads(path.read_text())
    assert data == {"cost": 1.5, "samples": 3, "ok": True, "final_error": [0.1, None],
                    "worst": None, "penalty": "QUADRATIC", "solver": {"median_ms": 2.5},
                    "pair": [1, 2]}
    with pytest.raises(TypeError, match=r"metrics\['bad'\]"):
        write_metrics({"bad": object()}, tmp_path)


def test_logs_round_trip(tmp_path):
    logs = {"t": np.linspace(0, 1, 5), "x": np.ones((5, 3))}
    write_logs(logs, tmp_path)
    back = read_logs(tmp_path)
    assert set(back) == {"t", "x"}
    np.testing.assert_array_equal(back["x"], logs["x"])
    with pytest.raises(FileNotFoundError):
        read_logs(tmp_path / "missing")


def test_solver_summary():
    statuses = [SolverStatus(True, False, 3, 1e-9, 0.002, converged=True),
                SolverStatus(False, False, 1, 1e-3, 0.001, message="max_iterations"),
                SolverStatus(False, False, 5, 1e-9, 0.004, converged=True),  # soft bound missed
                SolverStatus(False, True, 50, 1e-2, 0.010, message="qp_failed")]
    summary = solver_summary(statuses)
    assert summary["samples"] == 4
    assert summary["failures"] == summary["fallbacks"] == 1
    assert summary["converged"] == 2 and summary["solved"] == 1
    assert summary["unconverged"] == 1  # applied at its iteration limit
    assert summary["solve_ms_median"] == pytest.approx(3.0)
    assert summary["solve_ms_p99"] == pytest.approx(np.percentile([1.0, 2.0, 4.0, 10.0], 99))
    assert summary["iterations_mean"] == pytest.approx(59 / 4)
    as_dicts = [{"success": True, "converged": True, "fallback": False, "solve_time": 0.001,
                 "iterations": 2}]
    assert solver_summary(as_dicts)["solve_ms_median"] == pytest.approx(1.0)
    empty = solver_summary([])
    assert empty["samples"] == 0 and math.isnan(empty["solve_ms_median"])
    assert summary["feedback_ms_median"] == summary["solve_ms_median"]
    assert summary["preparation_ms_median"] == 0.0  # no record has a preparation phase
    prepared = [SolverStatus(False, False, 1, 1e-3, 0.001, preparation_time=p)
                for p in (0.002, 0.004, 0.003)]
    assert solver_summary(prepared)["preparation_ms_median"] == pytest.approx(3.0)
    assert solver_summary(prepared)["feedback_ms_p99"] == pytest.approx(1.0)
    # the loop's rate: feedback + preparation against δ, the first sample (a converged
    # start) apart; samples the SQP's time limit stopped
    timed = [SolverStatus(True, False, 1, 0.0, t, converged=True, preparation_time=p)
             for t, p in ((0.2, 0.0), (0.002, 0.001), (0.001, 0.0005), (0.004, 0.0))]
    assert solver_summary(timed, period=0.0025)["deadline_misses"] == 2
    assert solver_summary(timed)["deadline_misses"] is None
    limited = SolverStatus(False, False, 2, 1e-3, 0.004, outcome=SQPStatus.TIME_LIMIT)
    assert limited.time_limited and not statuses[1].time_limited
    assert solver_summary([limited, *statuses])["time_limited"] == 1
    assert summary["time_limited"] == 0
    with pytest.raises(TypeError, match="no field 'solve_time'"):
        solver_summary([{"success": True, "converged": True, "fallback": False,
                         "iterations": 1}])


def test_result_defaults():
    result = Result(metrics={"a": 1})
    assert result.logs == {} and result.diagram is None


def test_registry_refuses_unknown_names_listing_the_known(monkeypatch):
    monkeypatch.setitem(SCENARIOS, "alpha", "drake_mpfc.scenarios.base")
    with pytest.raises(ValueError, match=r"unknown scenario 'beta'.*alpha"):
        get_scenario("beta")
    # base is not a scenario: it lacks Config, build, run, figures.
    with pytest.raises(TypeError, match="lacks Config"):
        get_scenario("alpha")


def test_registry_refuses_figures_without_config_and_duration(monkeypatch):
    import sys
    import types

    module = types.ModuleType("old_style_scenario", "An old-style scenario.")
    module.Config, module.build, module.run = object, None, None
    module.figures = lambda out_dir: []
    monkeypatch.setitem(sys.modules, "old_style_scenario", module)
    monkeypatch.setitem(SCENARIOS, "old_style", "old_style_scenario")
    with pytest.raises(TypeError, match=r"figures must take \(out_dir, config=None"):
        get_scenario("old_style")
    module.figures = lambda out_dir, config=None, duration=None: []
    assert get_scenario("old_style") is module


def test_describe_reads_docstring_and_section():
    import types

    module = types.ModuleType("m", "Car MPFC with end penalties (Section 5.1.4).\n\nMore.")
    assert describe(module) == ("Car MPFC with end penalties (Section 5.1.4).", "5.1.4")
    module.THESIS_SECTION = "5.2.2"
    assert describe(module)[1] == "5.2.2"
    assert describe(types.ModuleType("n")) == ("", None)


def test_progress_notes_go_to_a_terminal_only():
    from drake_mpfc.scenarios.base import progress_note, with_progress

    terminal, log = FakeTerminal(), io.StringIO()
    assert list(with_progress("ab", "loop", str.upper, stream=terminal)) == ["a", "b"]
    progress_note("drawing", stream=terminal)
    assert terminal.getvalue() == "loop 1/2: A\nloop 2/2: B\ndrawing\n"
    assert list(with_progress([1], "loop", stream=log)) == [1]
    progress_note("drawing", stream=log)
    assert log.getvalue() == ""

