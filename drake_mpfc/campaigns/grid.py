"""What a campaign sweeps: axes of values of a scenario's Config fields, and their points.

An axis assigns values to one Config field or one component of it, named as on the
command line:

    FIELD=[v1, v2, ...]          whole-field values (JSON, as for ``--set``)
    FIELD[i]=[v1, v2, ...]       values of component i of a tuple/array field
    FIELD[i]=linspace(a, b, n)   n values from a to b (numpy.linspace)
    FIELD[i]=uniform(lo, hi)     a random draw per sample (``random=``, ``--random``)

``FIELD`` may name a member of a nested dataclass with dots (``weights.q``). `parse_axis`
reads one such text; `check_axes` checks the axes against a Config (unknown field,
component index out of range, a component of a scalar field) before anything runs; the
points are the Cartesian product of the grid axes times ``samples`` random draws, each
draw seeded by the campaign's seed and the draw's index (`draw`).
"""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import re
from dataclasses import dataclass

import numpy as np

from drake_mpfc.scenarios.base import to_jsonable

_AXIS = re.compile(r"^\s*(?P<field>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)\s*"
                   r"(?:\[\s*(?P<index>[^\]]*?)\s*\])?\s*=\s*(?P<values>.*?)\s*$", re.S)
_CALL = re.compile(r"^(?P<name>[a-z_]+)\s*\((?P<args>.*)\)$", re.S)


@dataclass(frozen=True)
class Axis:
    """One swept Config field (``index`` None) or component ``FIELD[index]``.

    ``values`` are a grid axis's values; a random axis has ``values == ()`` and
    ``uniform = (lo, hi)``.
    """

    field: str
    index: int | None
    values: tuple = ()
    uniform: tuple[float, float] | None = None

    @property
    def label(self) -> str:
        """The column name: as on the command line, e.g. ``x0[1]``."""
        return self.field if self.index is None else f"{self.field}[{self.index}]"

    def spec(self) -> dict:
        """JSON data describing the axis (stored in campaign.json)."""
        return {"label": self.label, "values": to_jsonable(list(self.values)),
                "uniform": None if self.uniform is None else list(self.uniform)}


def _numbers(text: str, what: str) -> list[float]:
    try:
        node = ast.parse(f"({text},)", mode="eval").body
        values = [ast.literal_eval(item) for item in node.elts]
    except (SyntaxError, ValueError):
        raise ValueError(f"{what}: arguments must be numbers, got {text!r}") from None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
               for v in values):
        raise ValueError(f"{what}: arguments must be finite numbers, got {text!r}")
    return [float(v) for v in values]


def parse_axis(text: str, random: bool = False) -> Axis:
    """An `Axis` from ``FIELD[i]=...`` (see the module docstring); ValueError, one line,
    for bad syntax, an empty list, a bad linspace/uniform or a negative index."""
    kind = "--random" if random else "--grid"
    if not isinstance(text, str):
        raise TypeError(f"{kind} must be a string 'FIELD=...', got {text!r}")
    match = _AXIS.match(text)
    if not match or not match["values"]:
        raise ValueError(f"{kind} {text!r} is not of the form FIELD=VALUES or "
                         f"FIELD[i]=VALUES")
    field, raw = match["field"], match["values"]
    index = None
    if match["index"] is not None:
        if not re.fullmatch(r"\d+", match["index"]):
            raise ValueError(f"{kind} {text!r}: the index of {field} must be a "
                             f"non-negative integer, got [{match['index']}]")
        index = int(match["index"])
    label = field if index is None else f"{field}[{index}]"
    call = _CALL.match(raw)
    if random:
        if not call or call["name"] != "uniform":
            raise ValueError(f"--random {label}: expected uniform(lo, hi), got {raw!r}")
        args = _numbers(call["args"], f"--random {label}: uniform")
        if len(args) != 2 or not args[0] < args[1]:
            raise ValueError(f"--random {label}: uniform(lo, hi) needs two numbers "
                             f"lo < hi, got {raw!r}")
        return Axis(field, index, (), (args[0], args[1]))
    if call:
        if call["name"] != "linspace":
            raise ValueError(f"--grid {label}: unknown {call['name']}(...); expected a "
                             f"JSON list or linspace(a, b, n)")
        args = _numbers(call["args"], f"--grid {label}: linspace")
        if len(args) != 3 or not args[2].is_integer() or args[2] < 1:
            raise ValueError(f"--grid {label}: linspace(a, b, n) needs two numbers and a "
                             f"count n >= 1, got {raw!r}")
        values = tuple(float(v) for v in np.linspace(args[0], args[1], int(args[2])))
        return Axis(field, index, values)
    try:
        values = json.loads(raw)
    except json.JSONDecodeError:
        raise ValueError(f"--grid {label}: {raw!r} is neither a JSON list nor "
                         f"linspace(a, b, n)") from None
    if not isinstance(values, list):
        raise ValueError(f"--grid {label}: expected a list of values [v1, v2, ...], "
                         f"got {raw!r}")
    if not values:
        raise ValueError(f"--grid {label}: the list of values is empty")
    return Axis(field, index, tuple(values))


def field_value(config, field: str):
    """The value of the (dotted) ``field`` of ``config``; ValueError naming the valid
    fields for an unknown one."""
    value = config
    for depth, name in enumerate(field.split(".")):
        valid = ([f.name for f in dataclasses.fields(value) if f.init]
                 if dataclasses.is_dataclass(value) else [])
        if name not in valid:
            where = ".".join(field.split(".")[:depth]) or type(config).__name__
            raise ValueError(f"unknown field {field!r} of {where}; valid fields: "
                             f"{', '.join(valid) or '(none)'}")
        value = getattr(value, name)
    return value


def check_axes(config, axes) -> None:
    """Raise ValueError (one line) for an axis ``config`` cannot take: an unknown field,
    a component index out of range or of a field without components, or a field swept
    twice."""
    seen = set()
    for axis in axes:
        kind = "--random" if axis.uniform is not None else "--grid"
        try:
            value = field_value(config, axis.field)
        except ValueError as exc:
            raise ValueError(f"{kind} {axis.label}: {exc}") from None
        if axis.label in seen or (axis.field, None) in seen:
            raise ValueError(f"{kind} {axis.label}: swept twice")
        if axis.index is None:
            if any(a[0] == axis.field for a in seen if isinstance(a, tuple)):
                raise ValueError(f"{kind} {axis.label}: swept both whole and by component")
            seen.add((axis.field, None))
            if axis.uniform is not None and not isinstance(value, (int, float)):
                raise ValueError(f"--random {axis.label}: uniform draws need a number "
                                 f"field, {axis.field} is {type(value).__name__}")
        else:
            if not isinstance(value, (tuple, list, np.ndarray)) or np.ndim(value) != 1:
                raise ValueError(f"{kind} {axis.label}: {axis.field} has no components "
                                 f"(it is {type(value).__name__})")
            if axis.index >= len(value):
                raise ValueError(f"{kind} {axis.label}: index {axis.index} out of range; "
                                 f"{axis.field} has {len(value)} components "
                                 f"(0..{len(value) - 1})")
            seen.add((axis.field, axis.index))
            for v in axis.values:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ValueError(f"--grid {axis.label}: component values must be "
                                     f"numbers, got {json.dumps(v)}")
        seen.add(axis.label)


def draw(axes, seed: int, sample: int) -> dict:
    """The values of the random ``axes`` for draw ``sample``: uniform, from a generator
    seeded by (``seed``, ``sample``), so a draw does not depend on the others."""
    rng = np.random.default_rng([int(seed), int(sample)])
    return {axis.label: float(rng.uniform(*axis.uniform)) for axis in axes}


def assignments(config, axes, point: dict) -> list[str]:
    """``FIELD=JSON`` assignments (for `apply_overrides`) setting ``point`` (label ->
    value) on ``config``: a component changes its field's value in ``config``."""
    fields: dict[str, object] = {}
    for axis in axes:
        value = point[axis.label]
        if axis.index is None:
            fields[axis.field] = value
        else:
            current = fields.get(axis.field)
            if current is None:
                current = list(to_jsonable(field_value(config, axis.field)))
            current[axis.index] = value
            fields[axis.field] = current
    return [f"{name}={json.dumps(to_jsonable(value))}" for name, value in fields.items()]


def run_seed(seed: int, run_id: int) -> int:
    """The seed of run ``run_id`` of a campaign seeded ``seed`` (for a Config's ``seed``
    field: measurement noise): independent of the other runs and of the order they run."""
    return int(np.random.SeedSequence([int(seed), int(run_id)]).generate_state(1)[0] >> 1)
