"""Render a Drake Diagram's block diagram to SVG.

`render_diagram` turns ``Diagram.GetGraphvizString(max_depth=...)`` into an SVG file
with pydot, which calls graphviz's ``dot`` program.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import pydot


def render_diagram(diagram, path_svg, max_depth: int | None = 1) -> Path:
    """Write the block diagram of ``diagram`` to ``path_svg`` and return the path.

    ``max_depth`` limits how deep nested Diagrams are expanded (0: the diagram as one
    block, 1: its direct subsystems, None: everything). Parent folders are created.
    Raises RuntimeError if graphviz's ``dot`` is not on PATH.
    """
    if not hasattr(diagram, "GetGraphvizString"):
        raise TypeError(f"diagram must be a Drake System, got {type(diagram).__name__}")
    if max_depth is not None:
        if isinstance(max_depth, bool) or not isinstance(max_depth, int) or max_depth < 0:
            raise ValueError(f"max_depth must be a non-negative integer or None, "
                             f"got {max_depth!r}")
    if shutil.which("dot") is None:
        raise RuntimeError("graphviz's `dot` program is not on PATH; install graphviz "
                           "(Debian: apt-get install graphviz, or `make system-deps`)")
    dot_source = (diagram.GetGraphvizString() if max_depth is None
                  else diagram.GetGraphvizString(max_depth=max_depth))
    with warnings.catch_warnings():
        # pydot's parser uses pyparsing names that newer pyparsing deprecates.
        warnings.simplefilter("ignore", DeprecationWarning)
        graphs = pydot.graph_from_dot_data(dot_source)
    if not graphs:
        raise RuntimeError("pydot could not parse the diagram's Graphviz string")
    path = Path(path_svg)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(graphs[0].create_svg())
    return path
