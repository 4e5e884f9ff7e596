"""The robot's reproduction scripts that measure Clarabel (benchmarks/repro), on a few
samples: they run, and what they find holds."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

REPRO = Path(__file__).resolve().parents[2] / "benchmarks" / "repro"


def _script(name):
    pytest.importorskip("casadi")  # (robot_mpfc.py loads the peer)
    spec = importlib.util.spec_from_file_location(f"repro_{name}", REPRO / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_clarabel_settings_solve_the_loops_qps_with_every_setting():
    records = _script("robot_clarabel_settings").main(["--rti", "--samples", "4",
                                                      "--every", "4"])
    counts = {name: len(rows) for name, rows in records.items()}
    assert min(counts.values()) > 0 and len(set(counts.values())) == 1
    base = np.array(records["base (the library's)"], dtype=float)
    assert base[:, 3].all()  # the library's settings solve every QP
    assert np.all(base[:, 4] == 0.0)  # (the reference is base's own solution)


def test_a_held_active_set_guess_is_the_full_qps_solution():
    """A guess held (rows left out satisfied, fixed rows' multipliers of the right sign)
    is a KKT point of the full, strictly convex QP: its solution, to the accuracy the
    QP's flat direction of progress leaves the interior-point solve at 1e-9."""
    script = _script("robot_active_set")
    records, failures = script.main(["--samples", "12"])
    a = np.array(records, dtype=float)
    assert a.shape[0] >= 10
    assert np.all(a[:, 4] <= 1e-3)
    # An equality QP (the cone out) takes Clarabel at most one interior-point iteration; a
    # kept cone fewer than the full QP's.
    out = a[:, 5] == 0
    assert np.all(a[out, 2] <= 1) and np.all(a[out, 4] <= 1e-6)
    assert np.median(a[~out, 2]) < np.median(a[~out, 3])
    assert set(failures) <= {script.SIGN, script.LEFT_OUT, script.FAILED}
