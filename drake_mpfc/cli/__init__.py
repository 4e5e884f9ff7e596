"""Command line: list the thesis's scenarios, run them, draw their figures.

    python -m drake_mpfc list
    python -m drake_mpfc show NAME
    python -m drake_mpfc run NAME [--set FIELD=JSON ...] [--duration S] [--out DIR]
                                  [--no-progress]
    python -m drake_mpfc figures NAME [--set FIELD=JSON ...] [--duration S] [--out DIR]
                                      [--campaign DIR]
    python -m drake_mpfc sweep NAME --grid 'FIELD[i]=linspace(a, b, n)' ... |
                                    --random 'FIELD[i]=uniform(lo, hi)' ... --samples K
                                    [--seed S] [--set FIELD=JSON ...] [--duration S]
                                    [--timeout S] [--workers W | --scheduler ADDRESS]
                                    [--resume] [--no-progress] [--no-figures] --out DIR

``show`` prints every field of the scenario's Config (type, default, unit, meaning:
from the field docstrings, `drake_mpfc.scenarios.fields`) and the keys of the
metrics.json it writes (the scenario's ``METRICS``).

``run`` simulates the scenario's Config (the thesis's settings, changed by ``--set``)
and writes ``metrics.json``, ``config.json``, ``logs.npz``, the block diagram (for the
scenarios that draw one) and the figures of that one run into DIR (default
``out/NAME``). ``figures`` runs the closed loops (or simulations) a thesis figure
needs, e.g. several initial conditions or end penalties, starting from the same
Config, and writes the figures into DIR; nothing is read from an earlier run, except
with ``--campaign DIR``: then the figures of that campaign are drawn (for robot_mpfc
over x0[0], x0[1]: Fig. 5.8's region of initial conditions). ``sweep`` runs a
`drake_mpfc.campaigns.Campaign` (one closed loop per grid point or random draw, on a
Dask LocalCluster or the cluster at ``--scheduler``) into DIR/results.parquet and draws
its figures; a bad grid is refused with one line and status 2 before anything runs.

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
EXIT_INTERRUPTED = 130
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

    show = commands.add_parser(
        "show", help="the Config fields and metrics keys of a scenario",
        description="Print every field of the scenario's Config (type, default, unit and "
                    "meaning; --set takes these names) and the keys of the metrics.json "
                    "a run writes.")
    show.add_argument("name", help="scenario name (see `list`)")
    show.set_defaults(handler=_cmd_show)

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
    figures.add_argument("--campaign", type=Path, default=None, metavar="DIR",
                         help="draw the figures of the campaign in DIR (`sweep`) instead "
                              "of running closed loops; robot_mpfc over x0[0], x0[1]: "
                              "Fig. 5.8's region of initial conditions")
    figures.set_defaults(handler=_cmd_figures)
    _add_sweep(commands)
    return parser


def _add_sweep(commands) -> None:
    sweep = commands.add_parser(
        "sweep", help="run a campaign of closed loops over a grid or a random sample",
        description="Run one closed loop of the scenario (as `run` would, without "
                    "figures) per point of the Cartesian product of the --grid axes, or "
                    "per random draw, on a Dask LocalCluster (--workers) or an existing "
                    "Dask cluster (--scheduler), and write one row per run into "
                    "DIR/results.parquet as runs finish, then the campaign's figures.")
    sweep.add_argument("name", help="scenario name (see `list`) or a dotted module path")
    sweep.add_argument("--grid", action="append", default=[], metavar="AXIS",
                       help="FIELD=[v1, ...], FIELD[i]=[v1, ...] or "
                            "FIELD[i]=linspace(a, b, n) (repeatable: the Cartesian product)")
    sweep.add_argument("--random", action="append", default=[], metavar="AXIS",
                       help="FIELD[i]=uniform(lo, hi), drawn --samples times (repeatable)")
    sweep.add_argument("--samples", type=int, default=None, metavar="K",
                       help="number of random draws")
    sweep.add_argument("--seed", type=int, default=0,
                       help="seed of the random draws and of each run's noise (default 0)")
    _add_config_arguments(sweep, "each run")
    sweep.add_argument("--timeout", type=_positive_duration, default=None, metavar="S",
                       help="wall time after which a run is killed and recorded as an "
                            "error (default 600 s)")
    engine = sweep.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, default=None, metavar="W",
                        help="worker processes of the local Dask cluster (default: the "
                             "number of CPUs)")
    engine.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of an existing Dask scheduler, e.g. tcp://host:8786")
    sweep.add_argument("--resume", action="store_true",
                       help="run only the rows missing from DIR")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")
    sweep.add_argument("--no-figures", action="store_true", help="no figures")
    sweep.add_argument("--out", type=Path, required=True, metavar="DIR",
                       help="folder of results.parquet and the figures")
    sweep.set_defaults(handler=_cmd_sweep)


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


def _cmd_show(args) -> int:
    from drake_mpfc.scenarios import describe
    from drake_mpfc.scenarios.fields import config_fields

    module = _scenario(args.name)
    summary, _ = describe(module)
    print(f"{args.name}: {summary}")
    fields = config_fields(module.Config)
    columns = [("field", [f.name for f in fields]), ("type", [f.type for f in fields]),
               ("default", [_shorten(f.default, 32) for f in fields]),
               ("unit", [f.unit or "-" for f in fields])]
    widths = [max(len(title), *(len(v) for v in values)) for title, values in columns]
    print("\nConfig (--set FIELD=JSON):")
    print("  " + "  ".join(f"{t:<{w}}" for (t, _), w in zip(columns, widths)) + "  meaning")
    for i, f in enumerate(fields):
        cells = [values[i] for _, values in columns]
        print("  " + "  ".join(f"{c:<{w}}" for c, w in zip(cells, widths))
              + f"  {f.meaning or '(undocumented)'}")
    metrics = getattr(module, "METRICS", {})
    optional = getattr(module, "OPTIONAL_METRICS", ())
    print("\nmetrics.json keys (nested records as outer.inner):")
    width = max((len(k) for k in metrics), default=0)
    for key, meaning in metrics.items():
        note = " (only in some runs)" if key in optional else ""
        print(f"  {key:<{width}}  {meaning}{note}")
    if not metrics:
        print("  (not documented)")
    return 0


def _shorten(text: str, width: int) -> str:
    return text if len(text) <= width else text[:width - 3] + "..."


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


def _cmd_sweep(args) -> int:
    try:
        from drake_mpfc.campaigns import DEFAULT_TIMEOUT, Campaign, CampaignError
    except ImportError as exc:
        raise _UsageError(f"sweep needs the extra 'drake_mpfc[campaigns]': {exc}") from None
    if args.workers is not None and args.workers < 1:
        raise _UsageError(f"--workers must be at least 1, got {args.workers}")
    try:
        campaign = Campaign(args.name, grid=args.grid, random=args.random,
                            samples=args.samples, seed=args.seed, overrides=args.assignments,
                            duration=args.duration,
                            timeout=DEFAULT_TIMEOUT if args.timeout is None else args.timeout)
        out = _output_folder(args)
        summary = campaign.run(out, workers=args.workers, scheduler=args.scheduler,
                               resume=args.resume, progress=False if args.no_progress else None)
    except CampaignError as exc:
        raise _UsageError(str(exc)) from None
    except KeyboardInterrupt:
        _error(f"interrupted; the finished runs' rows are kept in {args.out} (run the same "
               f"command with --resume to run the others)")
        return EXIT_INTERRUPTED
    print(f"{args.name}: {summary.ran} runs ({summary.failed} failed, {summary.skipped} "
          f"already done) of {summary.total} in {summary.wall_time:.1f} s; "
          f"results in {summary.results}")
    if not args.no_figures:
        _print_figures(_campaign_figures(out, args.name, out))
    return 0


def _campaign_figures(folder, name, out) -> list:
    try:
        import matplotlib  # noqa: F401  (an optional extra)
    except ImportError as exc:
        print(f"{PROG}: figures skipped: {exc} (pip install 'drake_mpfc[plot]')",
              file=sys.stderr)
        return []
    from drake_mpfc.campaigns import draw_campaign

    try:
        return draw_campaign(folder, name, out)
    except (OSError, ValueError) as exc:
        raise _UsageError(f"--campaign {folder}: {exc}") from None


def _cmd_figures(args) -> int:
    if args.campaign is not None:
        if not args.campaign.is_dir():
            raise _UsageError(f"--campaign {args.campaign}: no such folder")
        out = _output_folder(args)
        paths = _campaign_figures(args.campaign, args.name, out)
        print(f"{args.name}: figures of the campaign {args.campaign} in {out}")
        _print_figures(paths)
        return 0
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
