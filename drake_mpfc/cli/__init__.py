"""Command line: list the thesis's scenarios, run them, draw their figures.

    python -m drake_mpfc list
    python -m drake_mpfc run NAME [--set FIELD=JSON ...] [--duration S] [--out DIR]
                                  [--no-progress]
    python -m drake_mpfc figures NAME [--set FIELD=JSON ...] [--duration S] [--out DIR]

``run`` simulates the scenario's Config (the thesis's settings, changed by ``--set``)
and writes ``metrics.json``, ``config.json``, ``logs.npz``, the block diagram (for the
scenarios that draw one) and the figures of that one run into DIR (default
``out/NAME``). ``figures`` runs the closed loops (or simulations) a thesis figure
needs, e.g. several initial conditions or end penalties, starting from the same
Config, and writes the figures into DIR; nothing is read from an earlier run.

``--set`` assignments are converted and validated by
`drake_mpfc.cli.overrides.apply_overrides`; a bad ``--set`` or an unknown name prints
one line on stderr and exits with status 2 (argparse refuses a bad ``--duration`` with
status 2 too), as does a Config that cannot be built and an ``--out`` that cannot be
written. A simulation stopped by a non-finite state prints one line and exits with
status 1 (metrics.json of the run up to it written where the scenario reports it).
``--duration`` is in the scenario's time unit (minutes for
cstr_tracking, hours for vdv_feedforward).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

PROG = "drake_mpfc"
EXIT_USAGE = 2
EXIT_FAILURE = 1
_SUMMARY_LINES = 20


class _UsageError(Exception):
    """A mistake on the command line: reported in one line, exit status 2."""


def _positive_duration(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a positive duration, got {text}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Run the thesis's examples as Drake simulations.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    listing = commands.add_parser("list", help="list the scenarios")
    listing.set_defaults(handler=_cmd_list)

    run = commands.add_parser(
        "run", help="run a scenario and store its results",
        description="Simulate the scenario's Config (the thesis's settings, changed by --set) "
                    "and write metrics.json, config.json, logs.npz, the block diagram "
                    "(diagram.svg, for the scenarios that draw one) and the figures of "
                    "this run into DIR.")
    run.add_argument("name", help="scenario name (see `list`)")
    _add_config_arguments(run, "the run")
    run.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="output folder (default: out/NAME)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.set_defaults(handler=_cmd_run)

    figures = commands.add_parser(
        "figures", help="run the closed loops a thesis figure needs and draw them",
        description="Run the closed loops (or simulations) the scenario's thesis figures "
                    "need and draw the figures into DIR. The runs start from the "
                    "scenario's Config changed by --set and vary what a figure compares "
                    "(e.g. the car's end penalty, the robot's and the ship's initial "
                    "conditions). Nothing is read from an earlier `run`.")
    figures.add_argument("name", help="scenario name (see `list`)")
    _add_config_arguments(figures, "every run of the figures")
    figures.add_argument("--out", type=Path, default=None, metavar="DIR",
                         help="folder of the figures (default: out/NAME)")
    figures.set_defaults(handler=_cmd_figures)
    return parser


def _add_config_arguments(parser: argparse.ArgumentParser, runs: str) -> None:
    """--set and --duration, shared by `run` and `figures`."""
    parser.add_argument("--set", dest="assignments", action="append", default=[],
                        metavar="FIELD=JSON",
                        help="override a Config field, e.g. --set horizon=20 "
                             "--set 'x0=[0, 1, 0]' (repeatable)")
    parser.add_argument("--duration", type=_positive_duration, default=None, metavar="S",
                        help=f"simulated time of {runs} in the scenario's unit: "
                             f"seconds, minutes for cstr_tracking, hours for "
                             f"vdv_feedforward (default: the scenario's)")


def _scenario(name: str):
    from drake_mpfc.scenarios import get_scenario

    try:
        return get_scenario(name)
    except ValueError as exc:
        raise _UsageError(str(exc)) from None


def _cmd_list(args) -> int:
    from drake_mpfc.scenarios import describe, get_scenario, scenario_names

    names = scenario_names()
    if not names:
        print("no scenarios registered")
        return 0
    width = max(len(n) for n in names)
    for name in names:
        try:
            summary, section = describe(get_scenario(name))
        except Exception as exc:  # one broken scenario must not hide the others
            summary, section = f"(cannot load: {type(exc).__name__}: {exc})", None
        section_text = f"§{section}" if section else "-"
        print(f"{name:<{width}}  {section_text:<8}  {summary}")
    return 0


def _format_value(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return "null" if value is None else str(value)


def _print_figures(paths) -> None:
    for path in paths or ():
        print(f"  figure: {path}")


def _config(module, assignments):
    """The scenario's Config with the ``--set`` assignments applied."""
    from .overrides import apply_overrides

    try:
        return apply_overrides(module.Config(), assignments)
    except ValueError as exc:
        raise _UsageError(str(exc)) from None


def _cmd_run(args) -> int:
    from drake_mpfc.scenarios.base import (
        ConfigError,
        SimulationError,
        flatten_metrics,
        read_metrics,
        write_config,
        write_logs,
        write_metrics,
    )

    module = _scenario(args.name)
    config = _config(module, args.assignments)
    out = _output_folder(args)
    try:
        result = module.run(config, out_dir=out, duration=args.duration,
                            progress=not args.no_progress)
    except ConfigError as exc:
        raise _UsageError(str(exc)) from None
    except SimulationError as exc:
        _error(str(exc))
        return EXIT_FAILURE
    metrics_path = write_metrics(result.metrics, out)
    write_config(config, out)
    if result.logs:
        write_logs(result.logs, out)
    print(f"{args.name}: results in {out}")
    lines = list(flatten_metrics(read_metrics(out)))
    for label, value in lines[:_SUMMARY_LINES]:
        print(f"  {label} = {_format_value(value)}")
    if len(lines) > _SUMMARY_LINES:
        print(f"  ... {len(lines) - _SUMMARY_LINES} more in {metrics_path}")
    _print_figures(result.figures)
    if result.metrics.get("error"):
        _error(result.metrics["error"])  # the run stopped early; its metrics are written
        return EXIT_FAILURE
    return 0


def _output_folder(args) -> Path:
    """The output folder, made and checked writable before anything runs."""
    out = args.out if args.out is not None else Path("out") / args.name
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise _UsageError(f"cannot write to --out {out}: {exc.strerror or exc}") from None
    return out


def _error(message: str) -> None:
    print(f"{PROG}: error: {' '.join(message.split())}", file=sys.stderr)


def _cmd_figures(args) -> int:
    module = _scenario(args.name)
    config = _config(module, args.assignments)
    try:
        import matplotlib  # noqa: F401  (an optional extra)
    except ImportError as exc:
        print(f"{PROG}: figures skipped: {exc} (pip install 'drake_mpfc[plot]')",
              file=sys.stderr)
        return 0
    from drake_mpfc.scenarios.base import ConfigError

    out = _output_folder(args)
    try:
        paths = module.figures(out, config=config, duration=args.duration)
    except ConfigError as exc:
        raise _UsageError(str(exc)) from None
    print(f"{args.name}: figures in {out}")
    _print_figures(paths)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m drake_mpfc`` and ``drake-mpfc``; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        return args.handler(args)
    except _UsageError as exc:
        _error(str(exc))  # one line
        return EXIT_USAGE
