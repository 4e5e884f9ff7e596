"""Render a Drake Diagram's block diagram to SVG.

`render_diagram` turns ``Diagram.GetGraphvizString(max_depth=...)`` into an SVG file
with pydot, which calls graphviz's ``dot`` program. By default the ports no edge
touches are left out (`hide_unconnected_ports`): a `MultibodyPlant` has some thirty
ports per model instance, of which a loop uses a few; Drake's Graphviz options have
no such switch, so the DOT text is rewritten.
"""

from __future__ import annotations

import re
import shutil
import warnings
from pathlib import Path

import pydot

_NODE = re.compile(r"^(?P<id>s\d+) \[shape=none, border=0, label=<\n(?P<table>.*?)\n>\];$",
                   re.S | re.M)
_HEADER = re.compile(r"<TR><TD BORDER=\"1\" COLSPAN=\"2\">.*?</TD></TR>", re.S)
_PORT = re.compile(r"<TD PORT=\"(?P<port>[uy]\d+)\"(?P<attrs>[^>]*)>(?P<label>.*?)</TD>", re.S)
_EDGE_END = re.compile(r"\b(s\d+):([uy]\d+)\b")


def hide_unconnected_ports(dot_source: str) -> str:
    """``dot_source`` (of ``GetGraphvizString``) with the ports of each system that no
    edge touches removed; a system that lost some says how many in a grey row."""
    edges = "\n".join(line for line in dot_source.splitlines() if "->" in line)
    connected = set(_EDGE_END.findall(edges))

    def rewrite(match: re.Match) -> str:
        node, table = match["id"], match["table"]
        header = _HEADER.search(table)
        ports = [(p["port"], p["label"]) for p in _PORT.finditer(table) if p["label"].strip()]
        if header is None or not ports:
            return match.group(0)
        kept = [(port, label) for port, label in ports if (node, port) in connected]
        if len(kept) == len(ports):
            return match.group(0)
        inputs = [(p, label) for p, label in kept if p.startswith("u")]
        outputs = [(p, label) for p, label in kept if p.startswith("y")]
        rows = []
        for i in range(max(len(inputs), len(outputs))):
            cells = [_cell(inputs, i, "u"), _cell(outputs, i, "y")]
            rows.append("<TR>\n" + "\n".join(cells) + "\n</TR>")
        hidden = len(ports) - len(kept)
        rows.append(f'<TR><TD BORDER="0" COLSPAN="2"><FONT COLOR="grey" POINT-SIZE="10">'
                    f'{hidden} unconnected port{"s" if hidden != 1 else ""} hidden'
                    f'</FONT></TD></TR>')
        body = "\n".join(['<TABLE BORDER="0" CELLSPACING="0">', header.group(0), *rows,
                          "</TABLE>"])
        return f"{node} [shape=none, border=0, label=<\n{body}\n>];"

    return _NODE.sub(rewrite, dot_source)


def _cell(ports, i: int, side: str) -> str:
    if i < len(ports):
        port, label = ports[i]
        return f'<TD PORT="{port}" BORDER="1" >{label}</TD>'
    return '<TD BORDER="0"></TD>'


def render_diagram(diagram, path_svg, max_depth: int | None = 1,
                   show_unconnected: bool = False) -> Path:
    """Write the block diagram of ``diagram`` to ``path_svg`` and return the path.

    ``max_depth`` limits how deep nested Diagrams are expanded (0: the diagram as one
    block, 1: its direct subsystems, None: everything). Ports without a connection are
    left out unless ``show_unconnected`` (`hide_unconnected_ports`). Parent folders are
    created. Raises RuntimeError if graphviz's ``dot`` is not on PATH.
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
    if not show_unconnected:
        dot_source = hide_unconnected_ports(dot_source)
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
