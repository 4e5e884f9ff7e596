"""What every scenario shares: config overrides, results, simulation, metrics.

- `apply_overrides` turns command-line assignments ``FIELD=JSON`` into a new Config
  (a dataclass), typed by the field's annotation and default; the Config's own
  ``__post_init__`` validates the result.
- `Result` is what a scenario's ``run`` returns: metrics, logs and the diagram.
- `simulate` advances a Drake Simulator with a progress bar on a terminal.
- `write_metrics`, `write_logs` / `read_logs` store a run in its output folder.
- `solver_summary` aggregates the controllers' `SolverStatus` records.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import sys
import time
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

METRICS_FILE = "metrics.json"
LOGS_FILE = "logs.npz"
CONFIG_FILE = "config.json"

_MISSING = object()  # an assignment's text that is not JSON


# --------------------------------------------------------------------------- overrides

class _MismatchError(Exception):
    """A JSON value does not fit a field's type (internal to `apply_overrides`)."""


@dataclass
class _Nested:
    """Assignments to the members of a dataclass-valued field."""

    updates: dict


def _describe(hint, current=None) -> str:
    """A short human name of a type annotation, for error messages."""
    if hint is None:
        return _describe(type(current)) if current is not None else "any JSON value"
    if hint is np.ndarray or typing.get_origin(hint) is np.ndarray:
        ndim = getattr(current, "ndim", None)
        return "array of numbers" + (f" (a JSON list, {ndim}-D)" if ndim is not None else "")
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return f"{hint.__name__} (one of: {', '.join(m.name for m in hint)})"
    if isinstance(hint, type) and typing.get_origin(hint) is None:
        return hint.__name__
    text = repr(hint)
    for prefix in ("typing.", "collections.abc.", "numpy."):
        text = text.replace(prefix, "")
    return text


def _field_hints(cls) -> dict:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # unresolvable annotations: fall back to the defaults' types
        return {f.name: f.type for f in dataclasses.fields(cls) if not isinstance(f.type, str)}


def _is_union(hint) -> bool:
    origin = typing.get_origin(hint)
    return origin is typing.Union or origin is types.UnionType


def _allows_bare_string(hint, current) -> bool:
    """str and Enum fields accept an unquoted word on the command line."""
    if hint is None:
        return isinstance(current, (str, enum.Enum))
    if _is_union(hint):
        return any(_allows_bare_string(a, None) for a in typing.get_args(hint))
    return hint is str or (isinstance(hint, type) and issubclass(hint, enum.Enum))


def _infer_hint(current):
    """A type to convert to when the annotation says little: the default's type."""
    if isinstance(current, (bool, int, float, str, enum.Enum, np.ndarray, tuple, list)):
        return type(current)
    if isinstance(current, np.generic):
        return type(current.item())
    return None


def _convert(value, hint, current):
    """value (parsed JSON) converted to the annotation ``hint``, or raise _MismatchError."""
    if hint is None or hint is typing.Any or hint is object:
        hint = _infer_hint(current)
        if hint is None:
            return value
    if _is_union(hint):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, current)
            except _MismatchError:
                pass
        raise _MismatchError
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Literal:
        if value in args:
            return value
        raise _MismatchError
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise _MismatchError
    if hint is int or (isinstance(hint, type) and issubclass(hint, np.integer)):
        if isinstance(value, bool):
            raise _MismatchError
        if isinstance(value, int):
            return hint(value)
        if isinstance(value, float) and value.is_integer():
            return hint(int(value))
        raise _MismatchError
    if hint is float or (isinstance(hint, type) and issubclass(hint, np.floating)):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return hint(value)
        raise _MismatchError
    if hint is str:
        if isinstance(value, str):
            return value
        raise _MismatchError
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return _convert_enum(value, hint)
    if hint is np.ndarray or origin is np.ndarray:
        return _convert_array(value, current)
    if hint is tuple or origin is tuple:
        return _convert_sequence(value, args, current, tuple)
    if hint is list or origin is list:
        return _convert_sequence(value, args, current, list)
    if origin in (Sequence, typing.Sequence) or hint is Sequence:
        if isinstance(current, np.ndarray):
            return _convert_array(value, current)
        kind = list if isinstance(current, list) else tuple
        return _convert_sequence(value, args + (Ellipsis,) if args else (), current, kind)
    if hint is dict or origin is dict or origin is Mapping:
        if not isinstance(value, dict):
            raise _MismatchError
        if len(args) == 2:
            return {k: _convert(v, args[1], None) for k, v in value.items()}
        return value
    if hint is Path or (isinstance(hint, type) and issubclass(hint, Path)):
        if isinstance(value, str):
            return Path(value)
        raise _MismatchError
    if isinstance(hint, type) and isinstance(value, hint):
        return value
    raise _MismatchError


def _convert_enum(value, enum_type):
    if isinstance(value, str) and value in enum_type.__members__:
        return enum_type[value]
    for member in enum_type:
        if member.value == value and type(member.value) is type(value):
            return member
    if isinstance(value, str):
        for member in enum_type:
            if member.name.lower() == value.lower():
                return member
            if isinstance(member.value, str) and member.value.lower() == value.lower():
                return member
    raise _MismatchError


def _convert_array(value, current):
    if isinstance(value, bool) or not isinstance(value, (list, int, float)):
        raise _MismatchError
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _MismatchError from None
    if isinstance(current, np.ndarray) and array.ndim != current.ndim:
        raise _MismatchError
    return array


def _convert_sequence(value, args, current, kind):
    if not isinstance(value, list):
        raise _MismatchError
    if len(args) == 2 and args[1] is Ellipsis:
        items = [_convert(item, args[0], None) for item in value]
    elif args and Ellipsis not in args:
        if len(value) != len(args):
            raise _MismatchError
        items = [_convert(item, arg, None) for item, arg in zip(value, args, strict=True)]
    else:  # unparameterised: follow the default's elements where there are any
        defaults = list(current) if isinstance(current, (tuple, list)) else []
        items = []
        for i, item in enumerate(value):
            template = defaults[i] if i < len(defaults) else (defaults[-1] if defaults else None)
            if template is None:
                items.append(tuple(item) if isinstance(item, list) and kind is tuple else item)
            else:
                items.append(_convert(item, None, template))
    return kind(items)


def _parse_assignment(text: str) -> tuple[list[str], str]:
    if not isinstance(text, str):
        raise TypeError(f"an override must be a 'FIELD=JSON' string, got {text!r}")
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"override {text!r} is not of the form FIELD=JSON")
    return name.split("."), raw.strip()


def _insert(config, tree: dict, path: list[str], raw: str, value, label: str) -> None:
    """Convert one assignment against ``config`` and record it in ``tree``."""
    valid = {f.name: f for f in dataclasses.fields(config) if f.init}
    name = path[0]
    if name not in valid:
        raise ValueError(
            f"unknown field {label!r} of {type(config).__name__}; valid fields: "
            f"{', '.join(valid) or '(none)'}")
    current = getattr(config, name)
    hint = _field_hints(type(config)).get(name)
    if len(path) > 1 or (dataclasses.is_dataclass(current) and isinstance(value, dict)):
        if not dataclasses.is_dataclass(current) or isinstance(current, type):
            raise ValueError(f"field {name!r} of {type(config).__name__} has no members "
                             f"(cannot set {label!r})")
        entry = tree.get(name)
        if not isinstance(entry, _Nested):
            if name in tree:
                raise ValueError(f"field {name!r} is set both whole and by its members")
            entry = tree[name] = _Nested({})
        if len(path) > 1:
            _insert(current, entry.updates, path[1:], raw, value, label)
        else:
            for key, item in value.items():
                _insert(current, entry.updates, [key], json.dumps(item), item,
                        f"{label}.{key}")
        return
    if isinstance(tree.get(name), _Nested):
        raise ValueError(f"field {name!r} is set both whole and by its members")
    if value is _MISSING:
        if not _allows_bare_string(hint, current):
            raise ValueError(f"--set {label}: {raw!r} is not valid JSON; expected "
                             f"{_describe(hint, current)}")
        value = raw
    try:
        tree[name] = _convert(value, hint, current)
    except _MismatchError:
        raise ValueError(f"--set {label}: expected {_describe(hint, current)}, "
                         f"got {raw!r}") from None


def _apply(config, tree: dict):
    changes = {name: _apply(getattr(config, name), entry.updates)
               if isinstance(entry, _Nested) else entry for name, entry in tree.items()}
    return dataclasses.replace(config, **changes)


def apply_overrides(config, assignments: Sequence[str]):
    """A copy of the dataclass ``config`` with ``FIELD=JSON`` assignments applied.

    Each value is parsed with `json.loads` (a bare word is taken as a string for
    str and Enum fields) and converted to the field's annotated type: float, int,
    bool, str, Enum (by name, case-insensitively, or by value), numpy arrays and
    tuples/lists (from JSON lists), ``X | None`` (from null), dicts. Members of a
    nested dataclass field are set with dots (``weights.q=2``) or a JSON object.
    The copy is made with `dataclasses.replace`, so the Config's ``__post_init__``
    validates all assignments together.

    Raises ValueError for an unknown field (listing the valid ones), for text that
    is not JSON, for a value of the wrong type (naming the expected type), and for
    a combination the Config's validation refuses.
    """
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"config must be a dataclass instance, got {type(config).__name__}")
    if isinstance(assignments, str):
        raise TypeError("assignments must be a list of 'FIELD=JSON' strings, not one string")
    tree: dict = {}
    labels = []
    for text in assignments:
        path, raw = _parse_assignment(text)
        label = ".".join(path)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = _MISSING
        _insert(config, tree, path, raw, value, label)
        labels.append(label)
    if not tree:
        return config
    try:
        return _apply(config, tree)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"--set {', '.join(labels)}: invalid {type(config).__name__}: "
                         f"{exc}") from exc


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


def simulate(diagram, sim=None, duration: float | None = None, progress: bool = True, *,
             chunks: int = 100, label: str | None = None, stream=None):
    """Advance ``diagram`` by ``duration`` seconds and return the Simulator.

    ``sim`` is a Simulator of ``diagram``, a Context of ``diagram`` (a Simulator is
    made for it) or None (default context). With ``progress`` and a terminal on
    ``stream`` (default stderr) the time is advanced in ``chunks`` steps with a
    progress bar; otherwise in one call, silently.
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

    stream = sys.stderr if stream is None else stream
    t0 = simulator.get_context().get_time()
    t_end = t0 + duration
    is_tty = bool(getattr(stream, "isatty", lambda: False)())
    if not (progress and is_tty) or duration == 0.0:
        simulator.AdvanceTo(t_end)
        return simulator
    chunks = max(1, int(chunks))
    name = label or diagram.get_name() or "simulation"
    start = time.perf_counter()
    for k in range(1, chunks + 1):
        simulator.AdvanceTo(t_end if k == chunks else t0 + duration * k / chunks)
        _draw_progress(stream, name, k / chunks, simulator.get_context().get_time() - t0,
                       duration, time.perf_counter() - start)
    stream.write("\n")
    stream.flush()
    return simulator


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

def _status_field(record, name: str, index: int):
    try:
        return record[name] if isinstance(record, Mapping) else getattr(record, name)
    except (KeyError, AttributeError):
        raise TypeError(f"solver status #{index} has no field {name!r}") from None


def solver_summary(statuses) -> dict:
    """Aggregate solver status records (e.g. `SolverStatus`) of a run.

    Each record has ``success``, ``converged``, ``fallback``, ``solve_time`` (s) and
    ``iterations`` (attributes or keys). Returns samples; failures (samples whose solve
    failed, so the controller fell back; also ``fallbacks``); converged (KKT conditions
    to tolerance); solved (converged with every soft bound held: ``success``);
    unconverged (applied without converging: the iteration limit, as every real-time
    iteration by design); solve_ms_median, solve_ms_p99 and iterations_mean (NaN when
    there are none).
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
    return {
        "samples": n,
        "failures": int(fallback.sum()),
        "fallbacks": int(fallback.sum()),
        "converged": int(converged.sum()),
        "solved": int(success.sum()),
        "unconverged": int(np.sum(~converged & ~fallback)),
        "solve_ms_median": float(np.median(solve_ms)) if n else math.nan,
        "solve_ms_p99": float(np.percentile(solve_ms, 99)) if n else math.nan,
        "iterations_mean": float(iterations.mean()) if n else math.nan,
    }
