"""The house's layering: no module imports from a layer above its own.

    bounds, jets, symbolic -> paths, timing, plants -> ocp -> problems
      -> design, controllers -> thesis -> (viz) -> scenarios -> campaigns, cli

campaigns and cli share the top layer; cli may import campaigns (its ``sweep`` command),
never the other way round.

viz draws (matplotlib figures, MeshCat recordings) from plain arrays and imports nothing
else of the package, so any closed loop can use it; the scenarios call it to write their
figures, the command line above them.

Read from the source (every import statement, relative ones resolved), not from what
happens to be loaded.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "drake_mpfc"

LAYERS = {
    "bounds": 0, "jets": 0, "symbolic": 0, "models": 0,
    "paths": 1, "timing": 1, "plants": 1,
    "ocp": 2, "testing": 2,
    "problems": 3,
    "design": 4, "controllers": 4,
    "thesis": 5,
    "viz": 5.5,
    "scenarios": 6,
    "cli": 7, "campaigns": 7, "__main__": 8, "__init__": 9,
}
LOW = {"bounds", "jets", "symbolic", "viz"}
"""Units that import no other part of the package."""
SIBLINGS = {("paths", "timing"), ("paths", "plants"), ("timing", "paths"), ("timing", "plants"),
            ("plants", "paths"), ("plants", "timing"), ("cli", "campaigns")}
"""Edges allowed between units of one layer (importer, imported)."""


def _unit(module: str) -> str:
    """The layer unit of a dotted module name below drake_mpfc ('ocp', 'paths', ...)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path):
    name = "drake_mpfc." + ".".join(path.relative_to(PACKAGE).with_suffix("").parts)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield name, target, node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield name, alias.name, node.lineno


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_import_runs_up_the_layers(path):
    for importer, target, line in _imports(path):
        if not target.startswith("drake_mpfc"):
            continue
        src, dst = _unit(importer), _unit(target)
        assert src in LAYERS and dst in LAYERS, f"{importer} -> {target}: unit not layered"
        if src == dst or path.name == "__init__.py" and importer == "drake_mpfc":
            continue
        assert src not in LOW, f"{importer}:{line} imports {target}: {src} is the lowest layer"
        assert LAYERS[dst] < LAYERS[src] or (src, dst) in SIBLINGS, (
            f"{importer}:{line} imports {target}, a layer above or beside it "
            f"({src} {LAYERS[src]} -> {dst} {LAYERS[dst]})")


def test_plants_import_nothing_from_the_ocp_design_or_timing():
    for path in (PACKAGE / "plants").rglob("*.py"):
        for importer, target, line in _imports(path):
            assert not target.startswith(("drake_mpfc.ocp", "drake_mpfc.design",
                                          "drake_mpfc.timing")), f"{importer}:{line}"


def test_no_module_over_700_lines():
    long = {str(p.relative_to(PACKAGE)): n for p in MODULES
            if (n := len(p.read_text().splitlines())) > 700}
    assert not long, f"split by concept: {long}"
