"""The thesis's examples as scenarios: one module per example, looked up by name.

A scenario module exposes

- ``Config``: a (frozen) dataclass with the thesis's numbers as defaults,
- ``build(config)``: the Diagram and handles to its systems,
- ``run(config, out_dir=None, duration=None, progress=True) -> Result``
  (`drake_mpfc.scenarios.base.Result`): simulate and compute the metrics; with
  ``out_dir``, also draw the figures of this one run there,
- ``figures(out_dir, config=None, duration=None)``: run the closed loops (or
  simulations) the thesis's figures of the example need, e.g. several initial
  conditions, from ``config`` (default ``Config()``) over ``duration`` (default the
  Config's), draw the figures into ``out_dir`` and return their paths,

a module docstring whose first line says what it is, ``THESIS_SECTION`` (e.g.
``"5.1.4"``) naming the thesis section it reproduces, and ``METRICS``: {key: meaning}
of every key its metrics.json has (nested records as ``outer.inner``; the keys some
runs leave out in ``OPTIONAL_METRICS``). Each Config field has a docstring with its
unit in square brackets (`drake_mpfc.scenarios.fields`); ``python -m drake_mpfc show
NAME`` prints both, and the tests compare ``METRICS`` with real runs' keys.

A scenario module computes; the drawing is in `drake_mpfc.viz.figures`, one module per
scenario that imports nothing from here, called lazily (matplotlib is an optional
extra, not imported with the scenarios).

To add a scenario, add one line ``"name": "module.path"`` to `SCENARIOS`. Modules
are imported only when asked for, so a broken or slow scenario costs nothing to the
others.
"""

from __future__ import annotations

import importlib
import inspect
import re
import types

from .base import Result, read_logs, read_metrics, simulate, solver_summary, write_metrics
from .path_following import AddPathFollowingLoop, Mode, PathFollowingLoopHandles

SCENARIOS: dict[str, str] = {
    # "name": "drake_mpfc.scenarios.module",  (one line per scenario)
    "arm_cartesian": "drake_mpfc.scenarios.arm_cartesian",
    "car_mpfc": "drake_mpfc.scenarios.car_mpfc",
    "cstr_tracking": "drake_mpfc.scenarios.cstr_tracking",
    "robot_mpfc": "drake_mpfc.scenarios.robot_mpfc",
    "ship_followability": "drake_mpfc.scenarios.ship_followability",
    "ship_mpfc": "drake_mpfc.scenarios.ship_mpfc",
    "vdv_feedforward": "drake_mpfc.scenarios.vdv_feedforward",
    "ur5_path": "drake_mpfc.scenarios.ur5_path",
}

__all__ = ["AddPathFollowingLoop", "Mode", "PathFollowingLoopHandles", "Result", "SCENARIOS",
           "describe", "get_scenario", "read_logs", "read_metrics", "scenario_names",
           "simulate", "solver_summary", "write_metrics"]

REQUIRED_ATTRIBUTES = ("Config", "build", "run", "figures")
FIGURES_PARAMETERS = ("config", "duration")
"""Keyword parameters of a scenario's ``figures`` (after ``out_dir``)."""

_SECTION_PATTERN = re.compile(r"\b(?:Section|Sec\.|Ch\.|Chapter|§)\s*(\d+(?:\.\d+)*)")


def scenario_names() -> list[str]:
    """The registered scenario names, sorted."""
    return sorted(SCENARIOS)


def get_scenario(name: str) -> types.ModuleType:
    """The scenario module registered as ``name``.

    Raises ValueError for an unknown name (listing the known ones) and TypeError for
    a module that lacks part of the scenario interface (or whose ``figures`` does not
    take `FIGURES_PARAMETERS`).
    """
    if name not in SCENARIOS:
        known = ", ".join(scenario_names()) or "(none registered)"
        raise ValueError(f"unknown scenario {name!r}; known scenarios: {known}")
    module = importlib.import_module(SCENARIOS[name])
    missing = [attr for attr in REQUIRED_ATTRIBUTES if not hasattr(module, attr)]
    if missing:
        raise TypeError(f"scenario module {SCENARIOS[name]} lacks {', '.join(missing)}")
    parameters = inspect.signature(module.figures).parameters
    if not all(p in parameters for p in FIGURES_PARAMETERS):
        raise TypeError(f"{SCENARIOS[name]}.figures must take (out_dir, config=None, "
                        f"duration=None)")
    return module


def describe(module: types.ModuleType) -> tuple[str, str | None]:
    """(first line of the module docstring, thesis section or None) of a scenario."""
    doc = (module.__doc__ or "").strip()
    summary = doc.splitlines()[0].strip() if doc else ""
    section = getattr(module, "THESIS_SECTION", None)
    if section is None:
        match = _SECTION_PATTERN.search(doc)
        section = match.group(1) if match else None
    return summary, (str(section) if section is not None else None)
