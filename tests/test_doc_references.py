"""The code the README and docs/*.md name exists: every `file.py` (under the repository,
drake_mpfc/, benchmarks/ or examples/), every dotted `layer.module.name`, and every name
given with its file (`file.py`: `Name` or `file.py` (`Name`, ...))."""

import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import drake_mpfc

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BASES = (ROOT, ROOT / "drake_mpfc", ROOT / "benchmarks", ROOT / "examples")
PLACEHOLDERS = ("out/", "DIR/", "docs/api/")  # a run's outputs, a reader's directory, `make docs`
LAYERS = {m.name for m in pkgutil.iter_modules(drake_mpfc.__path__)} | {"drake_mpfc"}


def find_file(name: str) -> Path | None:
    return next((b / name for b in BASES if (b / name).exists()), None)


def resolves(dotted: str) -> bool:
    """`layer.module.Name...` names an attribute of an importable drake_mpfc module."""
    parts = dotted.split(".")
    parts = parts[1:] if parts[0] == "drake_mpfc" else parts
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module("drake_mpfc." + ".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def defines(path: Path, name: str) -> bool:
    base = re.escape(name.split(".")[0])
    return re.search(rf"^\s*(def|class)\s+{base}\b|^\s*{base}\s*[:=]", path.read_text(),
                     re.M) is not None


def broken(lines) -> list[str]:
    found = []
    for n, line in lines:
        for token in re.findall(r"`([A-Za-z_][\w./]*)`", line):
            if token.startswith(PLACEHOLDERS):
                continue
            if re.fullmatch(r"[\w/]+\.py", token) or (token.endswith("/") and "/" in token):
                if find_file(token) is None:
                    found.append(f"{n}: no file {token}")
            elif "." in token and token.split(".")[0] in LAYERS and not resolves(token):
                found.append(f"{n}: {token} does not resolve")
        for file, names in re.findall(r"`([\w/]+\.py)`(?::| \()\s*((?:`[\w.]+`(?:, )?)+)", line):
            path = find_file(file)
            for name in re.findall(r"`([\w.]+)`", names) if path else ():
                if not defines(path, name):
                    found.append(f"{n}: {file} defines no {name}")
    return found


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_named_code_exists(doc):
    # (a line wrapped between a file and its names: joined with the next)
    text = doc.read_text().splitlines()
    lines = [(i + 1, a + " " + b) for i, (a, b) in enumerate(zip(text, text[1:] + [""]))]
    assert broken(lines) == [], doc.name


def test_a_stale_reference_is_found():
    stale = [(1, "`design/followability.py`: `double_integrator_system`"),
             (2, "`design.followability.two_link_arm_path_input`"), (3, "`nowhere/x.py`")]
    assert len(broken(stale)) == 3
