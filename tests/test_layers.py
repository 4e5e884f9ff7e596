"""The house's layering: no module imports from a layer above its own.

    bounds, jets, symbolic -> paths, timing, plants -> ocp -> problems
      -> design, controllers -> thesis -> (viz) -> scenarios -> campaigns, cli

campaigns and cli share the top layer; cli may import campaigns (its ``sweep`` command),
never the other way round.

viz draws (matplotlib figures, MeshCat recordings) from plain arrays and imports nothing
else of the package, so any closed loop can use it; the scenarios call it to write their
figures, the command line above them.

Read from the source (every import statement, relative ones resolved), not from what
happens to be loaded. No two modules import each other, directly or round a circle, not
even inside a function or for annotations only.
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


def _imports(path: Path, root: Path = PACKAGE):
    """(importer, target, line, names imported) of every import statement in ``path``
    (relative ones resolved; ``root``: the package's folder)."""
    name = "drake_mpfc." + ".".join(path.relative_to(root).with_suffix("").parts)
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
            yield name, target, node.lineno, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield name, alias.name, node.lineno, []


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_import_runs_up_the_layers(path):
    for importer, target, line, _ in _imports(path):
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


def _module(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package).with_suffix("").parts
    return ".".join(("drake_mpfc",) + (parts[:-1] if parts[-1] == "__init__" else parts))


def _module_imports(path: Path, root: Path, modules) -> set:
    """The package's modules ``path`` imports anywhere (function bodies included), each
    target resolved to its module (a name imported from a package: its submodule if
    there is one)."""
    found = set()
    for _, target, _, names in _imports(path, root):
        for t in [f"{target}.{n}" for n in names if f"{target}.{n}" in modules] or [target]:
            while t not in modules and "." in t:
                t = t.rsplit(".", 1)[0]
            found.add(t)
    return found & set(modules) - {_module(path, root)}


def import_circles(package: Path = PACKAGE) -> list:
    """The sets of modules that import each other round a circle (Tarjan's strongly
    connected components of more than one module)."""
    modules = {_module(p, package): p for p in sorted(package.rglob("*.py"))}
    graph = {m: _module_imports(p, package, modules) for m, p in modules.items()}
    index, low, stack, on, circles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
                on.discard(component[-1])
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return circles


def test_no_import_circles():
    assert import_circles() == []


def test_an_import_circle_inside_a_function_is_found(tmp_path):
    pkg = tmp_path / "drake_mpfc"
    (pkg / "design").mkdir(parents=True)
    for init in (pkg / "__init__.py", pkg / "design" / "__init__.py"):
        init.write_text("")
    (pkg / "design" / "a.py").write_text("from drake_mpfc.design.b import g\n")
    (pkg / "design" / "b.py").write_text("def g():\n    from drake_mpfc.design import a\n")
    (pkg / "design" / "c.py").write_text("from .b import g\n")
    assert import_circles(pkg) == [["drake_mpfc.design.a", "drake_mpfc.design.b"]]


def test_plants_import_nothing_from_the_ocp_design_or_timing():
    for path in (PACKAGE / "plants").rglob("*.py"):
        for importer, target, line, _ in _imports(path):
            assert not target.startswith(("drake_mpfc.ocp", "drake_mpfc.design",
                                          "drake_mpfc.timing")), f"{importer}:{line}"


def test_no_module_over_700_lines():
    long = {str(p.relative_to(PACKAGE)): n for p in MODULES
            if (n := len(p.read_text().splitlines())) > 700}
    assert not long, f"split by concept: {long}"
