"""`python -m drake_mpfc show NAME`: every Config field and every metrics key of a scenario."""

import dataclasses
from dataclasses import dataclass

import pytest

from drake_mpfc import cli
from drake_mpfc.scenarios import get_scenario, scenario_names
from drake_mpfc.scenarios.fields import config_fields


@pytest.mark.parametrize("name", scenario_names())
def test_show_lists_every_field_with_its_documentation(name, capsys):
    module = get_scenario(name)
    assert cli.main(["show", name]) == 0
    out = capsys.readouterr().out
    config_part, metrics_part = out.split("metrics.json keys")
    rows = {line.split()[0]: line for line in config_part.splitlines()[4:] if line.strip()}
    names = [f.name for f in dataclasses.fields(module.Config)]
    assert list(rows) == names  # every field, in order, nothing else
    for f in config_fields(module.Config):
        assert f.meaning, f"{name}.Config.{f.name} has no field docstring"
        assert f.meaning in rows[f.name] and f.type in rows[f.name]
    for key in module.METRICS:
        assert f"  {key}  " in metrics_part


def test_unknown_scenario_is_one_line_and_status_2(capsys):
    assert cli.main(["show", "no_such_scenario"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown scenario 'no_such_scenario'" in err
    assert "car_mpfc" in err  # names the known ones


@dataclass(frozen=True)
class _Example:
    step: float = 0.5
    """Step size [s]. More text that is not the meaning."""
    window: tuple[float, float] = (-0.2, 0.2)
    """V = [-0.2, 0.2] on v [m/s²] (Fig. 4.4)."""
    count: int = 3
    undocumented: bool = False


def test_units_and_meanings_come_from_the_field_docstrings():
    step, window, count, undocumented = config_fields(_Example)
    assert (step.unit, step.meaning, step.default) == ("s", "Step size [s].", "0.5")
    assert window.unit == "m/s²"  # an interval of numbers is not a unit
    assert window.meaning == "V = [-0.2, 0.2] on v [m/s²] (Fig. 4.4)."
    assert (count.type, count.unit, undocumented.meaning) == ("int", "", "")
    assert window.type == "tuple[float, float]"
