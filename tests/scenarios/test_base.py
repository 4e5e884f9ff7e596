"""Scenario infrastructure: overrides, simulation, metrics, solver summaries."""

from __future__ import annotations

import enum
import io
import json
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Integrator

from drake_mpfc.controllers.status import SolverStatus
from drake_mpfc.scenarios import SCENARIOS, describe, get_scenario
from drake_mpfc.scenarios.base import (
    Result,
    apply_overrides,
    read_logs,
    simulate,
    solver_summary,
    write_logs,
    write_metrics,
)


class Penalty(enum.Enum):
    LINEAR = "E1"
    QUADRATIC = "E2"


@dataclass(frozen=True)
class Weights:
    q: float = 1.0
    r: float = 2.0

    def __post_init__(self):
        if self.q <= 0:
            raise ValueError(f"q must be positive, got {self.q}")


@dataclass(frozen=True)
class Config:
    horizon: float = 1.0
    nodes: int = 20
    meshcat: bool = False
    name: str = "car"
    x0: np.ndarray = field(default_factory=lambda: np.array([-30.0, 1.0, 0.0]))
    q_diag: tuple[float, ...] = (1e4, 1e5, 1e4)
    v_bounds: tuple[float, float] = (0.0, 6.0)
    penalty: Penalty = Penalty.LINEAR
    weights: Weights = field(default_factory=Weights)
    seed: int | None = None

    def __post_init__(self):
        if self.horizon <= 0:
            raise ValueError(f"horizon must be positive, got {self.horizon}")
        if self.v_bounds[0] > self.v_bounds[1]:
            raise ValueError("v_bounds inverted")
        object.__setattr__(self, "x0", np.asarray(self.x0, dtype=float))


@dataclass
class PlainConfig:
    gain = 1.0  # not a field (no annotation)
    steps: int = 3
    scale: float = 1.5


def test_overrides_of_scalar_fields():
    config = apply_overrides(Config(), ["horizon=2.5", "nodes=30", "meshcat=true",
                                        'name="ship"'])
    assert config.horizon == 2.5 and isinstance(config.horizon, float)
    assert config.nodes == 30 and isinstance(config.nodes, int)
    assert config.meshcat is True
    assert config.name == "ship"
    # Integers are fine for floats, integral floats for ints, a bare word for str.
    config = apply_overrides(Config(), ["horizon=3", "nodes=40.0", "name=robot"])
    assert config.horizon == 3.0 and isinstance(config.horizon, float)
    assert config.nodes == 40 and isinstance(config.nodes, int)
    assert config.name == "robot"
    # The original is untouched and an empty list is the identity.
    assert Config().horizon == 1.0
    base = Config()
    assert apply_overrides(base, []) is base


def test_overrides_of_arrays_tuples_and_optionals():
    config = apply_overrides(Config(), ["x0=[-20, 0.5, 0.1]", "q_diag=[1, 2]",
                                        "v_bounds=[1, 5]", "seed=7"])
    assert isinstance(config.x0, np.ndarray)
    np.testing.assert_array_equal(config.x0, [-20.0, 0.5, 0.1])
    assert config.q_diag == (1.0, 2.0) and all(isinstance(q, float) for q in config.q_diag)
    assert config.v_bounds == (1.0, 5.0)
    assert config.seed == 7
    assert apply_overrides(config, ["seed=null"]).seed is None


def test_overrides_of_enum_fields_by_name_or_value():
    assert apply_overrides(Config(), ["penalty=QUADRATIC"]).penalty is Penalty.QUADRATIC
    assert apply_overrides(Config(), ['penalty="E2"']).penalty is Penalty.QUADRATIC
    assert apply_overrides(Config(), ["penalty=quadratic"]).penalty is Penalty.QUADRATIC
    with pytest.raises(ValueError, match=r"penalty.*one of: LINEAR, QUADRATIC"):
        apply_overrides(Config(), ["penalty=CUBIC"])


def test_overrides_of_nested_dataclass_fields():
    config = apply_overrides(Config(), ["weights.q=5", "weights.r=0.5"])
    assert config.weights == Weights(q=5.0, r=0.5)
    config = apply_overrides(Config(), ['weights={"r": 3}'])
    assert config.weights == Weights(q=1.0, r=3.0)
    with pytest.raises(ValueError, match=r"unknown field 'weights.s'.*valid fields: q, r"):
        apply_overrides(Config(), ["weights.s=1"])
    with pytest.raises(ValueError, match="q must be positive"):
        apply_overrides(Config(), ["weights.q=-1"])
    with pytest.raises(ValueError, match="no members"):
        apply_overrides(Config(), ["horizon.x=1"])


def test_plain_dataclass_is_supported():
    config = apply_overrides(PlainConfig(), ["steps=5", "scale=2"])
    assert (config.steps, config.scale) == (5, 2.0)
    with pytest.raises(ValueError, match="unknown field 'gain'"):
        apply_overrides(PlainConfig(), ["gain=2"])


def test_unknown_field_is_refused_with_the_valid_fields():
    with pytest.raises(ValueError) as info:
        apply_overrides(Config(), ["horizn=2"])
    message = str(info.value)
    assert "horizn" in message
    assert "valid fields: horizon, nodes, meshcat, name, x0" in message


@pytest.mark.parametrize("assignment, expected", [
    ("horizon=fast", r"horizon.*not valid JSON.*float"),
    ("horizon=[1, 2", r"horizon.*not valid JSON"),
    ("horizon=true", r"horizon: expected float"),
    ('horizon="2"', r"horizon: expected float"),
    ("nodes=2.5", r"nodes: expected int"),
    ("meshcat=1", r"meshcat: expected bool"),
    ("name=3", r"name: expected str"),
    ("x0=[[1, 2, 3]]", r"x0: expected array"),
    ('x0=["a", "b"]', r"x0: expected array"),
    ("v_bounds=[1, 2, 3]", r"v_bounds: expected tuple\[float, float\]"),
    ("q_diag=3", r"q_diag: expected tuple"),
    ("seed=1.5", r"seed: expected int \| None"),
])
def test_bad_values_are_refused_naming_field_and_type(assignment, expected):
    with pytest.raises(ValueError, match=expected):
        apply_overrides(Config(), [assignment])


@pytest.mark.parametrize("assignment", ["horizon", "=2", "  =2"])
def test_malformed_assignments_are_refused(assignment):
    with pytest.raises(ValueError, match="FIELD=JSON"):
        apply_overrides(Config(), [assignment])


def test_post_init_validation_runs_on_the_result():
    with pytest.raises(ValueError, match=r"horizon.*invalid Config.*horizon must be positive"):
        apply_overrides(Config(), ["horizon=-1"])
    with pytest.raises(ValueError, match="v_bounds inverted"):
        apply_overrides(Config(), ["v_bounds=[6, 0]"])
    # All assignments are validated together, so intermediate states do not matter.
    config = apply_overrides(Config(), ["v_bounds=[7, 8]"])
    assert config.v_bounds == (7.0, 8.0)


def test_overrides_refuse_non_dataclasses_and_a_single_string():
    with pytest.raises(TypeError):
        apply_overrides({"horizon": 1.0}, ["horizon=2"])
    with pytest.raises(TypeError):
        apply_overrides(Config(), "horizon=2")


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


def test_describe_reads_docstring_and_section():
    import types

    module = types.ModuleType("m", "Car MPFC with end penalties (Section 5.1.4).\n\nMore.")
    assert describe(module) == ("Car MPFC with end penalties (Section 5.1.4).", "5.1.4")
    module.THESIS_SECTION = "5.2.2"
    assert describe(module)[1] == "5.2.2"
    assert describe(types.ModuleType("n")) == ("", None)
