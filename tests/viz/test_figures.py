"""The thesis's figures: drawn by drake_mpfc.viz.figures from the scenarios' runs.

The layering: viz/ imports nothing from drake_mpfc.scenarios (the scenarios call it),
matplotlib is not imported with the package, and drawing selects no backend (figures
are `matplotlib.figure.Figure` objects, pyplot is never imported). The `figures`
command of every path-following scenario runs its closed loops (shortened with
--duration) and writes the thesis's figure files.
"""

from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from drake_mpfc import cli
from drake_mpfc.scenarios import scenario_names

VIZ = Path(__file__).resolve().parents[2] / "drake_mpfc" / "viz"


def imported_modules(path: Path) -> set[str]:
    """Absolute names of the modules ``path`` imports (relative imports resolved)."""
    package = ".".join(path.relative_to(VIZ.parents[1]).with_suffix("").parts[:-1])
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(p for p in (base, node.module or "") if p)
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


@pytest.mark.parametrize("path", sorted(VIZ.rglob("*.py")), ids=lambda p: p.name)
def test_viz_imports_nothing_from_the_scenarios(path):
    upward = {n for n in imported_modules(path)
              if n.startswith(("drake_mpfc.scenarios", "drake_mpfc.cli"))}
    assert not upward, f"{path.relative_to(VIZ.parents[1])} imports {sorted(upward)}"


def test_matplotlib_is_not_imported_with_the_package():
    modules = ["drake_mpfc.cli", "drake_mpfc.viz.plots"]
    modules += [f"drake_mpfc.scenarios.{name}" for name in scenario_names()]
    modules += [f"drake_mpfc.viz.figures.{p.stem}" for p in (VIZ / "figures").glob("*.py")
                if p.stem != "__init__"]
    code = (f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=300, check=True)
    assert result.stdout.strip() == "[]"


def test_drawing_selects_no_backend_and_imports_no_pyplot(tmp_path):
    """`car_mpfc.figures` leaves the backend alone and, on a terminal (stderr here a
    stand-in whose isatty is true), reports each closed loop with its progress bar and
    the drawing, a line each."""
    pytest.importorskip("matplotlib")
    code = ("import io, json, sys\nimport matplotlib\n"
            "backend = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
            "class Terminal(io.StringIO):\n"
            "    def isatty(self):\n"
            "        return True\n"
            "sys.stderr = terminal = Terminal()\n"
            "from drake_mpfc.scenarios import car_mpfc\n"
            f"car_mpfc.figures({str(tmp_path)!r}, duration=0.1)\n"
            "print('matplotlib.pyplot' in sys.modules, "
            "dict.__getitem__(matplotlib.rcParams, 'backend') == backend)\n"
            "print(json.dumps(terminal.getvalue()))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=600, check=True)
    flags, progress = result.stdout.splitlines()
    assert flags.split() == ["False", "True"]
    assert (tmp_path / "car_plane.png").stat().st_size > 10_000
    lines = [line.split("\r")[-1] for line in json.loads(progress).split("\n")[:-1]]
    assert lines[0] == "car_mpfc figures: closed loop 1/2: end penalty E1"
    assert lines[2] == "car_mpfc figures: closed loop 2/2: end penalty E2"
    assert "car_mpfc [" in lines[1] and "100%" in lines[1] and "100%" in lines[3]
    assert lines[4:] == ["car_mpfc figures: drawing"]


def test_importing_the_package_and_every_module_selects_no_backend():
    """A notebook keeps its backend: ``import drake_mpfc`` and every module of it (the
    scenarios and the figure modules included) neither set matplotlib's backend nor
    import pyplot."""
    pytest.importorskip("matplotlib")
    code = ("import importlib, pkgutil, sys\nimport matplotlib\n"
            "backend = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
            "import drake_mpfc\n"
            "names = [m.name for m in pkgutil.walk_packages(drake_mpfc.__path__, "
            "'drake_mpfc.') if m.name != 'drake_mpfc.__main__']\n"
            "for name in names:\n"
            "    try:\n"
            "        importlib.import_module(name)\n"
            "    except ImportError as exc:  # an optional extra that is not installed\n"
            "        print('skipped', name, exc, file=sys.stderr)\n"
            "print(len(names), 'matplotlib.pyplot' in sys.modules, "
            "dict.__getitem__(matplotlib.rcParams, 'backend') == backend)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=600, check=True)
    count, pyplot, same_backend = result.stdout.split()
    assert int(count) > 50  # the walk found the subpackages' modules
    assert (pyplot, same_backend) == ("False", "True")


@pytest.mark.parametrize("name, arguments, files", [
    ("car_mpfc", ["--duration", "0.2"],
     ["car_fig_5_3.png", "car_fig_5_4.png", "car_plane.png", "car_signals.png"]),
    ("robot_mpfc", ["--duration", "0.05"], ["robot_fig_5_7.png", "robot_fig_5_8.png"]),
    ("arm_cartesian", ["--duration", "0.05"],
     ["arm_cartesian_closed_loop.png", "arm_cartesian_initial_conditions.png"]),
    ("ship_mpfc", ["--duration", "120", "--set", "window=60"],
     ["ship_fig_5_10.png", "ship_fig_5_11.png", "ship_fig_5_9.png"]),
])
def test_figures_command_writes_the_thesis_figures(name, arguments, files, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    if name in ("robot_mpfc", "arm_cartesian") and shutil.which("dot") is None:
        pytest.skip("graphviz's dot not installed")  # the closed loop's run draws its diagram
    out = tmp_path / name
    assert cli.main(["figures", name, *arguments, "--out", str(out)]) == 0
    written = sorted(p.name for p in out.glob("*.png"))
    assert written == files
    assert all((out / f).stat().st_size > 10_000 for f in files)
    printed = capsys.readouterr().out
    assert all(f in printed for f in files)
