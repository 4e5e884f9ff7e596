"""``--set FIELD=JSON``: command-line assignments to a scenario's Config.

`apply_overrides` turns assignments ``FIELD=JSON`` into a new Config (a dataclass),
typed by the field's annotation and default; the Config's own ``__post_init__``
validates the result. The ``run``, ``figures`` and ``sweep`` commands share it, and a
campaign applies each run's swept values with it.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_MISSING = object()  # an assignment's text that is not JSON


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
