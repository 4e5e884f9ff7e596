"""The fields of a scenario's Config as documented in its source (``drake_mpfc show``).

Each field of a Config is followed by its docstring (an attribute docstring, the
convention of PEP 257 that pdoc and Sphinx read):

    horizon: float = 1.0
    \"\"\"T_p [s].\"\"\"

The docstring's first sentence is the field's meaning; its unit is the first square
bracket that names one, e.g. ``[s]``, ``[m, m, rad]``, ``[1/h³]`` (a bracket of numbers,
``[-0.2, 0.2]``, is an interval, not a unit); a field without one is a count, a weight, a
switch or a choice. `config_fields` reads the docstrings with `ast` from the class's
source, so they need not be repeated anywhere.
"""

from __future__ import annotations

import ast
import dataclasses
import enum
import inspect
import re
import textwrap
import typing
from dataclasses import dataclass

__all__ = ["ConfigField", "config_fields", "field_docstrings"]

_UNIT = re.compile(r"\[((?:1/)?[^\]\d\s\-+.,][^\]]*)\]")
_SENTENCE_END = re.compile(r"(?<!\bFig)(?<!\bSec)(?<!\be\.g)(?<!\bi\.e)\.\s+(?=[A-Z(])")


@dataclass(frozen=True)
class ConfigField:
    """One field of a Config: what `drake_mpfc show` prints."""

    name: str
    type: str
    """The annotation as written, e.g. ``tuple[float, float]``."""
    default: str
    """The default value (an Enum by its value), as `repr` gives it."""
    unit: str
    """From the docstring's square brackets; empty when it names none."""
    meaning: str
    """The docstring's first sentence; empty when the field has no docstring."""
    doc: str
    """The whole docstring, whitespace collapsed."""


def field_docstrings(cls) -> dict[str, str]:
    """The attribute docstrings of the class ``cls`` and its bases, by field name."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object:
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        node = ast.parse(source).body[0]
        if not isinstance(node, ast.ClassDef):
            continue
        for statement, after in zip(node.body, node.body[1:]):
            if (isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
                    and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                    and isinstance(after.value.value, str)):
                docs[statement.target.id] = " ".join(after.value.value.split())
    return docs


def _unit(doc: str) -> str:
    match = _UNIT.search(doc)
    return match.group(1) if match else ""


def _first_sentence(doc: str) -> str:
    if not doc:
        return ""
    first = _SENTENCE_END.split(doc, maxsplit=1)[0]
    return first if first.endswith(".") or first == doc else first + "."


def _type_text(annotation) -> str:
    if isinstance(annotation, str):
        return annotation
    if isinstance(annotation, type) and not typing.get_args(annotation):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def _default_text(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "(required)"
    if isinstance(value, enum.Enum):
        return repr(value.value)
    if hasattr(value, "item") and getattr(value, "shape", None) == ():
        value = value.item()  # a numpy scalar as the number it is
    return repr(value)


def config_fields(config_cls) -> list[ConfigField]:
    """Every field of the dataclass ``config_cls``, in order, with its documentation."""
    if not (isinstance(config_cls, type) and dataclasses.is_dataclass(config_cls)):
        raise TypeError(f"expected a dataclass, got {config_cls!r}")
    docs = field_docstrings(config_cls)
    fields = []
    for f in dataclasses.fields(config_cls):
        doc = docs.get(f.name, "")
        fields.append(ConfigField(name=f.name, type=_type_text(f.type),
                                  default=_default_text(f), unit=_unit(doc),
                                  meaning=_first_sentence(doc), doc=doc))
    return fields
