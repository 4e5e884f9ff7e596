"""What every scenario shares: results, simulation, metrics and their storage.

- `Result` is what a scenario's ``run`` returns: metrics, logs and the diagram.
- `simulate` advances a Drake Simulator with a progress bar on a terminal and stops it
  with a `SimulationError` where a state becomes non-finite; `simulate_to_failure`
  returns that error instead, so a scenario can report the run up to it.
- `write_metrics`, `write_logs` / `read_logs` store a run in its output folder;
  `flatten_metrics` names a metric by its dotted path (``solver.failures``).
- `solver_summary` aggregates the controllers' `SolverStatus` records.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_mpfc.bounds import NonFiniteStateError

METRICS_FILE = "metrics.json"
LOGS_FILE = "logs.npz"
CONFIG_FILE = "config.json"


# --------------------------------------------------------------------------- results

@dataclass
class Result:
    """What a scenario's ``run`` returns.

    ``metrics`` are the numbers the thesis reports for the example (JSON-able after
    `write_metrics`' conversion), ``logs`` named arrays of the signals (time along
    axis 0), ``diagram`` the simulated Diagram when there is one.
    """

    metrics: dict
    logs: dict[str, np.ndarray] = field(default_factory=dict)
    diagram: object | None = None
    figures: list = field(default_factory=list)
    """Paths of the figures the run wrote (when it was given an output folder)."""


class ConfigError(ValueError):
    """A Config that passed its own checks but cannot be built (e.g. a terminal radius
    above the largest the bounds allow): the command line reports it as a usage error."""


def config_errors(build):
    """Decorate a scenario's ``build(config, ...)``: a ValueError or TypeError raised while
    building becomes a `ConfigError` (nothing has been simulated yet)."""
    import functools

    @functools.wraps(build)
    def wrapper(*args, **kwargs):
        try:
            return build(*args, **kwargs)
        except (ValueError, TypeError, ZeroDivisionError) as err:
            if isinstance(err, ConfigError):
                raise
            raise ConfigError(f"invalid configuration: {err}") from err

    return wrapper


class SimulationError(RuntimeError):
    """The simulation stopped before its end: a state (or a plant's derivative) became
    NaN or infinite. One line; ``t`` is the time it stopped at."""

    def __init__(self, message: str, t: float):
        super().__init__(" ".join(message.split()))
        self.t = float(t)


def _finite_state_monitor(diagram):
    """A Simulator monitor that ends the simulation (a failure) when the continuous or
    discrete state of ``diagram`` is not finite."""
    from pydrake.systems.framework import EventStatus

    def monitor(context):
        xc = context.get_continuous_state_vector().CopyToVector()
        bad = not np.all(np.isfinite(xc))
        if not bad and context.num_discrete_state_groups():
            bad = not all(np.all(np.isfinite(context.get_discrete_state(i).get_value()))
                          for i in range(context.num_discrete_state_groups()))
        if bad:
            return EventStatus.Failed(diagram, f"non-finite state at t = "
                                               f"{context.get_time():.6g}")
        return EventStatus.Succeeded()

    return monitor


def _advance(simulator, t: float) -> None:
    try:
        simulator.AdvanceTo(t)
    except NonFiniteStateError as err:
        raise SimulationError(f"simulation stopped: {err}",
                              simulator.get_context().get_time()) from None
    except RuntimeError as err:
        if "non-finite state" not in str(err):
            raise
        raise SimulationError(f"simulation stopped: {err}",
                              simulator.get_context().get_time()) from None


def simulate_to_failure(diagram, sim=None, duration: float | None = None,
                        progress: bool = True, **kwargs):
    """`simulate`, returning (Simulator, None) or, where the run stopped on a
    non-finite state, (Simulator, the `SimulationError`): the loggers hold the run up
    to that time."""
    from pydrake.systems.analysis import Simulator

    if not isinstance(sim, Simulator):
        sim = Simulator(diagram, sim) if sim is not None else Simulator(diagram)
    try:
        return simulate(diagram, sim, duration, progress, **kwargs), None
    except SimulationError as err:
        return sim, err


def simulate(diagram, sim=None, duration: float | None = None, progress: bool = True, *,
             chunks: int = 100, label: str | None = None, stream=None):
    """Advance ``diagram`` by ``duration`` seconds and return the Simulator.

    ``sim`` is a Simulator of ``diagram``, a Context of ``diagram`` (a Simulator is
    made for it) or None (default context). With ``progress`` and a terminal on
    ``stream`` (default stderr) the time is advanced in ``chunks`` steps with a
    progress bar; otherwise in one call, silently.

    A monitor ends the run where a state becomes NaN or infinite (and a plant raises
    `NonFiniteStateError` on a non-finite derivative): `SimulationError`, one line.
    """
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import Context

    if duration is None:
        raise TypeError("simulate() needs a duration in seconds")
    duration = float(duration)
    if not math.isfinite(duration) or duration < 0.0:
        raise ValueError(f"duration must be finite and >= 0, got {duration}")
    if isinstance(sim, Simulator):
        simulator = sim
        if simulator.get_system() is not diagram:
            raise ValueError("the Simulator given does not simulate this diagram")
    elif isinstance(sim, Context):
        diagram.ValidateContext(sim)
        simulator = Simulator(diagram, sim)
    elif sim is None:
        simulator = Simulator(diagram)
    else:
        raise TypeError(f"sim must be a Simulator, a Context or None, got {type(sim).__name__}")
    simulator.set_monitor(_finite_state_monitor(diagram))

    stream = sys.stderr if stream is None else stream
    t0 = simulator.get_context().get_time()
    t_end = t0 + duration
    is_tty = bool(getattr(stream, "isatty", lambda: False)())
    if not (progress and is_tty) or duration == 0.0:
        _advance(simulator, t_end)
        return simulator
    chunks = max(1, int(chunks))
    name = label or diagram.get_name() or "simulation"
    start = time.perf_counter()
    for k in range(1, chunks + 1):
        try:
            _advance(simulator, t_end if k == chunks else t0 + duration * k / chunks)
        except SimulationError:
            stream.write("\n")  # end the progress bar's line
            raise
        _draw_progress(stream, name, k / chunks, simulator.get_context().get_time() - t0,
                       duration, time.perf_counter() - start)
    stream.write("\n")
    stream.flush()
    return simulator


def progress_note(message: str, stream=None) -> None:
    """Write ``message`` as one line on ``stream`` (default stderr) if it is a terminal:
    what a long computation is doing (a loop of a figure, a design step), never in a
    log file or a captured stream."""
    stream = sys.stderr if stream is None else stream
    if bool(getattr(stream, "isatty", lambda: False)()):
        stream.write(f"{message}\n")
        stream.flush()


def with_progress(items, what: str, describe=str, stream=None):
    """Iterate ``items``, noting ``what k/n: describe(item)`` (`progress_note`) before
    each: e.g. the closed loops a figure needs."""
    items = list(items)
    for k, item in enumerate(items, start=1):
        progress_note(f"{what} {k}/{len(items)}: {describe(item)}", stream)
        yield item


def _draw_progress(stream, name, fraction, t, duration, wall, width: int = 30) -> None:
    filled = int(round(fraction * width))
    bar = "#" * filled + "-" * (width - filled)
    stream.write(f"\r{name} [{bar}] {100 * fraction:3.0f}%  t = {t:.3g} / {duration:.3g} s  "
                 f"({wall:.1f} s)")
    stream.flush()


# --------------------------------------------------------------------------- storage

def to_jsonable(obj, where: str = "value"):
    """``obj`` as plain JSON data: numpy scalars/arrays to numbers/lists, NaN and ±inf
    to null, Enums to their names, Paths to strings, dataclasses to dicts."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item(), where)
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), where)
    if isinstance(obj, enum.Enum):
        return obj.name
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name), f"{where}.{f.name}")
                for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v, f"{where}[{k!r}]") for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    raise TypeError(f"{where} of type {type(obj).__name__} cannot be written as JSON")


def _write_json(data, out_dir, filename: str, what: str) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / filename
    text = json.dumps(to_jsonable(data, what), indent=2, allow_nan=False)
    path.write_text(text + "\n")
    return path


def write_metrics(metrics: Mapping, out_dir) -> Path:
    """Write ``metrics`` to ``out_dir/metrics.json`` (see `to_jsonable`); return the path."""
    if not isinstance(metrics, Mapping):
        raise TypeError(f"metrics must be a dict, got {type(metrics).__name__}")
    return _write_json(metrics, out_dir, METRICS_FILE, "metrics")


def write_config(config, out_dir) -> Path:
    """Write the dataclass ``config`` to ``out_dir/config.json``; return the path."""
    return _write_json(config, out_dir, CONFIG_FILE, "config")


def read_metrics(out_dir) -> dict:
    return json.loads((Path(out_dir) / METRICS_FILE).read_text())


def flatten_metrics(metrics: Mapping, prefix: str = ""):
    """(dotted name, value) of every scalar of nested ``metrics`` (JSON data, e.g. from
    `to_jsonable`): ``{"solver": {"failures": 0}}`` gives ``("solver.failures", 0)``;
    lists are left out."""
    for key, value in metrics.items():
        label = f"{prefix}{key}"
        if isinstance(value, Mapping):
            yield from flatten_metrics(value, label + ".")
        elif isinstance(value, (bool, int, float, str)) or value is None:
            yield label, value


def write_logs(logs: Mapping[str, np.ndarray], out_dir) -> Path:
    """Write named arrays to ``out_dir/logs.npz``; return the path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOGS_FILE
    np.savez(path, **{str(k): np.asarray(v) for k, v in logs.items()})
    return path


def read_logs(out_dir) -> dict[str, np.ndarray]:
    """The arrays `write_logs` stored in ``out_dir``."""
    path = Path(out_dir) / LOGS_FILE
    if not path.exists():
        raise FileNotFoundError(f"no {LOGS_FILE} in {out_dir}: run the scenario first")
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


# --------------------------------------------------------------------------- solvers

SOLVER_METRICS: dict[str, str] = {
    "samples": "controller samples (solves) in the run",
    "failures": "samples whose solve failed: the controller applied its fallback",
    "fallbacks": "the same count as failures",
    "converged": "samples whose SQP met its KKT tolerance",
    "solved": "converged samples whose prediction also kept every soft bound",
    "unconverged": "samples applied without converging (the iteration or time limit); "
                   "every real-time iteration, one SQP step per sample by design",
    "time_limited": "unconverged samples whose SQP stopped at its time limit "
                    "(`SQPOptions.time_limit`)",
    "solve_ms_median": "median solve time per sample [ms] (a prepared solve: its "
                       "feedback phase)",
    "solve_ms_p99": "99th percentile of the solve time [ms]",
    "iterations_mean": "mean SQP iterations per sample",
    "feedback_ms_median": "median time a measurement waits for its input [ms]",
    "feedback_ms_p99": "99th percentile of that wait [ms]",
    "preparation_ms_median": "median preparation phase, between samples [ms] (the next "
                             "sample's first QP; 0 where not prepared)",
    "preparation_ms_p99": "99th percentile of the preparation phase [ms]",
    "deadline_misses": "samples after the first whose feedback and preparation together "
                       "took longer than the period δ (as wall time): the loop could not "
                       "keep its rate (null where the period is not known)",
}
"""The keys of `solver_summary` (metrics.json's ``solver`` record) and their meaning."""

SOFT_BOUND_METRICS: dict[str, str] = {
    "soft_bound_misses": "converged samples whose applied prediction missed a soft bound",
    "max_soft_violation": "largest soft-bound miss of an applied prediction (the state's unit)",
}
"""The keys `solver_summary` adds for records with a ``soft_violation``."""


def prefixed(prefix: str, metrics: Mapping[str, str]) -> dict[str, str]:
    """``metrics`` with every key as ``prefix.key`` (a nested record of metrics.json)."""
    return {f"{prefix}.{key}": meaning for key, meaning in metrics.items()}


def metric_keys(metrics: Mapping, prefix: str = "") -> list[str]:
    """The dotted keys of ``metrics``' leaves: a nested dict's keys as ``outer.inner``,
    a list or a number as one leaf (what `METRICS` registries document)."""
    keys = []
    for key, value in metrics.items():
        label = f"{prefix}{key}"
        if isinstance(value, Mapping):
            keys += metric_keys(value, label + ".")
        else:
            keys.append(label)
    return keys


def undocumented_metrics(metrics: Mapping, documented: Mapping[str, str],
                         optional=()) -> tuple[list[str], list[str]]:
    """(keys written but not documented, documented keys not written) of a run's
    ``metrics``; ``optional`` keys (and ``error``, written only by a run stopped early)
    may be missing."""
    written = set(metric_keys(metrics))
    may_miss = set(optional) | {"error"}
    return (sorted(written - set(documented)),
            sorted(set(documented) - written - may_miss))


def _status_field(record, name: str, index: int):
    try:
        return record[name] if isinstance(record, Mapping) else getattr(record, name)
    except (KeyError, AttributeError):
        raise TypeError(f"solver status #{index} has no field {name!r}") from None


def _has_field(record, name: str) -> bool:
    return name in record if isinstance(record, Mapping) else hasattr(record, name)


def solver_summary(statuses, period: float | None = None) -> dict:
    """Aggregate solver status records (e.g. `SolverStatus`) of a run.

    Each record has ``success``, ``converged``, ``fallback``, ``solve_time`` (s) and
    ``iterations`` (attributes or keys). Returns samples; failures (samples whose solve
    failed, so the controller fell back; also ``fallbacks``); converged (KKT conditions
    to tolerance); solved (converged with every soft bound held: ``success``);
    unconverged (applied without converging: the iteration limit, as every real-time
    iteration by design, or the time limit: time_limited counts the records whose
    ``time_limited`` is true); solve_ms_median, solve_ms_p99 and iterations_mean (NaN
    when there are none). A record may also have ``preparation_time`` (s, default 0): the
    preparation phase of a prepared solve (`drake_mpfc.ocp.rti`), whose ``solve_time``
    is then the feedback phase; feedback_ms_median and feedback_ms_p99 (the same as
    solve_ms_*: what a measurement waits for) and preparation_ms_median and
    preparation_ms_p99 report both. With the controller's ``period`` δ [s],
    deadline_misses counts the samples after the first (a converged start) whose
    feedback plus preparation exceeded δ (None without it).
    Records with a ``soft_violation`` (the applied prediction's largest
    soft-bound miss, in the state's units) add soft_bound_misses (converged samples,
    applied, that missed a soft bound: converged but not solved) and
    max_soft_violation.
    """
    statuses = list(statuses)
    n = len(statuses)

    def column(name, kind):
        return np.array([kind(_status_field(s, name, i)) for i, s in enumerate(statuses)],
                        dtype=kind)

    success, converged = column("success", bool), column("converged", bool)
    fallback = column("fallback", bool)
    solve_ms = 1e3 * column("solve_time", float)
    iterations = column("iterations", float)
    preparation_ms = 1e3 * _optional_column(statuses, "preparation_time")
    soft = {}
    if n and all(_has_field(s, "soft_violation") for s in statuses):
        miss = column("soft_violation", float)
        soft = {"soft_bound_misses": int(np.sum(converged & ~success & ~fallback)),
                "max_soft_violation": float(np.max(np.where(fallback, 0.0, miss)))}
    return {
        "samples": n,
        "failures": int(fallback.sum()),
        "fallbacks": int(fallback.sum()),
        "converged": int(converged.sum()),
        "solved": int(success.sum()),
        "unconverged": int(np.sum(~converged & ~fallback)),
        "time_limited": int(_optional_column(statuses, "time_limited").sum()),
        "solve_ms_median": float(np.median(solve_ms)) if n else math.nan,
        "solve_ms_p99": float(np.percentile(solve_ms, 99)) if n else math.nan,
        "iterations_mean": float(iterations.mean()) if n else math.nan,
        "feedback_ms_median": float(np.median(solve_ms)) if n else math.nan,
        "feedback_ms_p99": float(np.percentile(solve_ms, 99)) if n else math.nan,
        "preparation_ms_median": float(np.median(preparation_ms)) if n else math.nan,
        "preparation_ms_p99": float(np.percentile(preparation_ms, 99)) if n else math.nan,
        "deadline_misses": (None if period is None else int(np.sum(
            (solve_ms + preparation_ms)[1:] > 1e3 * period))),
        **soft,
    }


def _optional_column(statuses, name: str) -> np.ndarray:
    """A float field of the records, 0 where a record has none."""
    def get(record):
        value = record.get(name) if isinstance(record, Mapping) else getattr(record, name, None)
        return 0.0 if value is None else float(value)

    return np.array([get(s) for s in statuses], dtype=float)
