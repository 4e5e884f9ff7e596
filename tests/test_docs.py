"""`make docs`: the API reference builds without a pdoc warning or a broken reference."""

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("pdoc")

ROOT = Path(__file__).resolve().parents[1]
LAYER_PAGES = ("bounds", "paths", "timing", "plants", "ocp", "problems", "design",
               "controllers", "thesis", "viz", "scenarios", "cli")


def _build_api():
    spec = importlib.util.spec_from_file_location("build_api", ROOT / "docs" / "build_api.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_api_reference_builds_clean_with_a_page_per_layer(tmp_path):
    build_api = _build_api()
    problems = build_api.build(tmp_path)
    assert problems == []
    for layer in LAYER_PAGES:
        assert (tmp_path / "drake_mpfc" / f"{layer}.html").is_file(), layer
    from drake_mpfc.scenarios import SCENARIOS

    for module in SCENARIOS.values():
        page = tmp_path.joinpath(*module.split(".")).with_suffix(".html")
        assert "Config" in page.read_text(), module
    index = (tmp_path / "drake_mpfc.html").read_text()
    assert "mathjax" in index.lower()  # formulas ($...$, $$...$$) are typeset


def test_broken_references_are_reported(tmp_path):
    build_api = _build_api()
    (tmp_path / "a.html").write_text(
        '<p id="x"><code>drake_mpfc.nothing_here</code> '
        '<code><a href="b.html#y">drake_mpfc.b</a></code> <a href="c.html">c</a></p>')
    (tmp_path / "b.html").write_text('<p id="z"></p>')
    problems = build_api.broken_references(tmp_path)
    assert len(problems) == 3
    assert any("drake_mpfc.nothing_here" in p for p in problems)
    assert any("b.html#y" in p for p in problems)
    assert any("missing page c.html" in p for p in problems)
