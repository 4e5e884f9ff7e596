"""Build the HTML API reference of drake_mpfc from its docstrings with pdoc.

    python docs/build_api.py [--out DIR]      (``make docs``: DIR = docs/api)

One page per layer (`MODULES`: the package's public face, then bounds, paths, ...,
cli) and one per scenario module, with formulas written as ``$...$`` (inline) or
``$$...$$`` (display) rendered by MathJax (pdoc's ``math`` option); the docstrings'
``Attributes:`` / ``Args:`` sections are read as Google style.

The build fails (exit status 1, one line per problem on stderr) on

- any warning pdoc emits (an annotation it cannot resolve, a docstring it cannot
  convert, ...), and
- a broken cross-reference: a backticked dotted name of the package
  (`drake_mpfc.something`) that pdoc could not link because nothing documented has
  that name, or a link whose page or anchor does not exist.
"""

from __future__ import annotations

import argparse
import html
import re
import sys
import warnings
from pathlib import Path

MODULES = (
    "drake_mpfc",
    "drake_mpfc.bounds",
    "drake_mpfc.jets",
    "drake_mpfc.symbolic",
    "drake_mpfc.paths",
    "drake_mpfc.timing",
    "drake_mpfc.plants",
    "drake_mpfc.ocp",
    "drake_mpfc.ocp.rti",
    "drake_mpfc.ocp.qp",
    "drake_mpfc.ocp.condensing",
    "drake_mpfc.ocp.active_set",
    "drake_mpfc.problems",
    "drake_mpfc.design",
    "drake_mpfc.design.followability",
    "drake_mpfc.design.terminal_regions",
    "drake_mpfc.controllers",
    "drake_mpfc.thesis",
    "drake_mpfc.viz",
    "drake_mpfc.viz.figures",
    "drake_mpfc.scenarios",
    "drake_mpfc.scenarios.base",
    "drake_mpfc.scenarios.path_following",
    "drake_mpfc.scenarios.fields",
    "drake_mpfc.scenarios.overrides",
    "drake_mpfc.campaigns",
    "drake_mpfc.cli",
    "drake_mpfc.testing",
)
"""The modules with a page of their own, in the order of the layers; every scenario
module (`drake_mpfc.scenarios.SCENARIOS`) gets one too."""

DEFAULT_OUT = Path(__file__).resolve().parent / "api"

_CODE_NOT_LINKED = re.compile(r"<code>(drake_mpfc(?:\.\w+)+)</code>")
_HREF = re.compile(r'href="([^"#:]+\.html)(?:#([^"]*))?"')
_ID = re.compile(r'\bid="([^"]+)"')


def modules() -> list[str]:
    """The documented modules: `MODULES`, then the scenario modules."""
    from drake_mpfc.scenarios import SCENARIOS

    return [*MODULES, *(SCENARIOS[name] for name in sorted(SCENARIOS))]


def build(out_dir) -> list[str]:
    """Write the API reference into ``out_dir``; return the problems found (empty: clean)."""
    import pdoc
    import pdoc.render

    out = Path(out_dir)
    pdoc.render.configure(docformat="google", math=True, show_source=False,
                          footer_text="drake_mpfc API reference")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pdoc.pdoc(*modules(), output_directory=out)
    problems = [f"pdoc warning: {' '.join(str(w.message).split())}" for w in caught]
    return problems + broken_references(out)


def broken_references(out_dir) -> list[str]:
    """Unlinked backticked package names and links to missing pages or anchors."""
    out = Path(out_dir)
    pages = {p.relative_to(out).as_posix(): p.read_text() for p in out.rglob("*.html")}
    ids = {name: set(_ID.findall(text)) for name, text in pages.items()}
    problems = []
    for name, text in sorted(pages.items()):
        for target in sorted(set(_CODE_NOT_LINKED.findall(text))):
            problems.append(f"{name}: `{html.unescape(target)}` names nothing documented")
        base = Path(name).parent
        for href, anchor in sorted(set(_HREF.findall(text))):
            resolved = _normalise((base / href).as_posix())
            if resolved not in pages:
                problems.append(f"{name}: link to missing page {href}")
            elif anchor and anchor not in ids[resolved]:
                problems.append(f"{name}: link to missing anchor {href}#{anchor}")
    return problems


def _normalise(path: str) -> str:
    parts: list[str] = []
    for part in path.split("/"):
        if part == "..":
            if parts:
                parts.pop()
        elif part not in ("", "."):
            parts.append(part)
    return "/".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                        help=f"output folder (default: {DEFAULT_OUT})")
    args = parser.parse_args(argv)
    problems = build(args.out)
    for line in problems:
        print(line, file=sys.stderr)
    if problems:
        print(f"docs: {len(problems)} problem(s); the reference in {args.out} is incomplete",
              file=sys.stderr)
        return 1
    print(f"docs: API reference in {args.out}/index.html")
    return 0


if __name__ == "__main__":
    sys.exit(main())
