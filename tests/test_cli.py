"""The command line, on a fake scenario registered for the test."""

from __future__ import annotations

import json
import subprocess
import sys
import types
from dataclasses import dataclass

import numpy as np
import pytest

from drake_mpfc import cli
from drake_mpfc.scenarios import SCENARIOS
from drake_mpfc.scenarios.base import Result, read_logs


@dataclass(frozen=True)
class FakeConfig:
    gain: float = 2.0
    steps: int = 3

    def __post_init__(self):
        if self.gain <= 0:
            raise ValueError(f"gain must be positive, got {self.gain}")


def make_fake_scenario(calls: list) -> types.ModuleType:
    module = types.ModuleType(
        "fake_cli_scenario", "A fake scenario for the command line tests.\n\nDetails.")
    module.THESIS_SECTION = "5.1.4"

    def build(config):
        return None

    def run(config, out_dir=None, duration=None, progress=True):
        calls.append({"config": config, "out_dir": out_dir, "duration": duration,
                      "progress": progress})
        t = np.linspace(0.0, 1.0, config.steps)
        written = []
        if out_dir is not None:
            written.append(out_dir / "fake.txt")
            written[0].write_text(f"{config.gain}")
        return Result(metrics={"gain": config.gain, "final": np.float64(config.gain * 2),
                               "missing": float("nan"), "solver": {"samples": config.steps}},
                      logs={"t": t, "x": config.gain * t}, figures=written)

    def figures(out_dir, config=None, duration=None):
        config = FakeConfig() if config is None else config
        calls.append({"figures": config, "out_dir": out_dir, "duration": duration})
        path = out_dir / "fake.txt"
        path.write_text(f"{config.gain * np.linspace(0.0, 1.0, config.steps)[-1]}")
        return [path]

    module.Config = FakeConfig
    module.build = build
    module.run = run
    module.figures = figures
    return module


@pytest.fixture
def fake(monkeypatch):
    calls = []
    module = make_fake_scenario(calls)
    monkeypatch.setitem(sys.modules, "fake_cli_scenario", module)
    monkeypatch.setitem(SCENARIOS, "fake", "fake_cli_scenario")
    return calls


def test_list_shows_name_section_and_summary(fake, capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    line = next(line for line in out.splitlines() if line.startswith("fake"))
    assert "§5.1.4" in line
    assert "A fake scenario for the command line tests." in line


def test_list_survives_a_broken_scenario(fake, monkeypatch, capsys):
    monkeypatch.setitem(SCENARIOS, "broken", "no_such_module_for_cli_tests")
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert "broken" in out and "cannot load" in out
    assert "fake" in out


def test_run_writes_metrics_config_logs_and_figures(fake, tmp_path, capsys):
    out_dir = tmp_path / "run"
    status = cli.main(["run", "fake", "--set", "gain=3", "--set", "steps=4",
                       "--duration", "0.5", "--out", str(out_dir), "--no-progress"])
    assert status == 0
    (call,) = fake
    assert call["config"] == FakeConfig(gain=3.0, steps=4)
    assert call["duration"] == 0.5 and call["progress"] is False
    assert call["out_dir"] == out_dir
    metrics = json.loads((out_dir / "metrics.json").read_text())
    assert metrics == {"gain": 3.0, "final": 6.0, "missing": None, "solver": {"samples": 4}}
    assert json.loads((out_dir / "config.json").read_text()) == {"gain": 3.0, "steps": 4}
    assert read_logs(out_dir)["x"].shape == (4,)
    assert (out_dir / "fake.txt").read_text() == "3.0"
    out = capsys.readouterr().out
    assert "gain = 3" in out and "solver.samples = 4" in out and "fake.txt" in out


def test_run_defaults_to_out_name(fake, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", "fake"]) == 0
    assert (tmp_path / "out" / "fake" / "metrics.json").exists()
    assert fake[0]["progress"] is True and fake[0]["duration"] is None


def test_figures_command_runs_and_draws(fake, tmp_path, capsys):
    out_dir = tmp_path / "run"
    assert cli.main(["run", "fake", "--out", str(out_dir)]) == 0
    assert cli.main(["figures", "fake", "--out", str(out_dir)]) == 0
    assert (out_dir / "fake.txt").exists()


def test_figures_command_takes_set_and_duration_like_run(fake, tmp_path, capsys):
    out_dir = tmp_path / "figures"
    assert cli.main(["figures", "fake", "--set", "gain=3", "--duration", "0.5",
                     "--out", str(out_dir)]) == 0
    (call,) = fake
    assert call == {"figures": FakeConfig(gain=3.0), "out_dir": out_dir, "duration": 0.5}
    assert (out_dir / "fake.txt").read_text() == "3.0"
    assert "fake.txt" in capsys.readouterr().out


@pytest.mark.parametrize("command", ["run", "figures"])
def test_figures_help_says_it_runs_the_closed_loops(command, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main([command, "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--set FIELD=JSON" in text and "--duration S" in text
    if command == "figures":
        assert "Run the closed loops" in text and "stored" not in text


@pytest.mark.parametrize("assignment, message", [
    ("gian=3", "unknown field 'gian' of FakeConfig; valid fields: gain, steps"),
    ("gain=fast", "gain: 'fast' is not valid JSON; expected float"),
    ("steps=1.5", "steps: expected int"),
    ("gain=-1", "gain must be positive"),
])
@pytest.mark.parametrize("command", ["run", "figures"])
def test_bad_set_exits_2_with_one_line(fake, tmp_path, capsys, assignment, message, command):
    status = cli.main([command, "fake", "--set", assignment, "--out", str(tmp_path)])
    assert status == 2
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert fake == []  # nothing ran


def test_unknown_scenario_exits_2(fake, capsys):
    assert cli.main(["run", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'nope'" in err and "fake" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize("command", ["run", "figures"])
def test_bad_duration_is_a_usage_error(fake, command):
    with pytest.raises(SystemExit) as info:
        cli.main([command, "fake", "--duration", "-1"])
    assert info.value.code == 2


def test_module_entry_point_runs():
    result = subprocess.run([sys.executable, "-m", "drake_mpfc", "run", "no-such-scenario"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.startswith("drake_mpfc: error: unknown scenario 'no-such-scenario'")
    result = subprocess.run([sys.executable, "-m", "drake_mpfc", "list"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0
