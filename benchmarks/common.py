"""What every benchmark script shares: the machine it ran on, its section of RESULTS.md."""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def machine() -> dict:
    """CPU count and model, load average, Python and package versions."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = dict(nproc=len(os.sched_getaffinity(0)), cpu=cpu, python=platform.python_version(),
                load=os.getloadavg()[0], numpy=np.__version__)
    for package in ("drake", "casadi"):
        try:
            info[package] = version(package)
        except PackageNotFoundError:
            info[package] = None
    return info


def machine_line(info: dict) -> str:
    return (f"Machine: {info['nproc']} CPUs ({info['cpu']}), load average {info['load']:.1f} "
            f"at the start; Python {info['python']}, drake {info['drake']}, "
            f"numpy {info['numpy']}" + (f", casadi {info['casadi']}" if info["casadi"] else ""))


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:start -->", f"<!-- {name}:end -->"


def write_section(name: str, text: str, path: Path = RESULTS) -> Path:
    """Replace the section ``name`` of RESULTS.md (read-modify-write, others kept).

    ``text`` is the section's body, with or without its markers (they are put here).
    """
    start, end = markers(name)
    block = f"{start}\n{text.replace(start, '').replace(end, '').strip()}\n{end}"
    if path.exists():
        old = path.read_text()
        if start in old and end in old:
            head, rest = old.split(start, 1)
            new = head + block + rest.split(end, 1)[1]
        else:
            new = old.rstrip("\n") + "\n\n" + block + "\n"
    else:
        new = ("# Benchmark results\n\nEach section is written by the script it names, "
               "from a run on the machine it states.\n\n" + block + "\n")
    path.write_text(new)
    return path


def turn_order(items, k: int) -> list:
    """``items`` in the order of lockstep sample k: rotated by k, so no variant always runs
    right after the same other (a loaded or drifting machine slows them alike)."""
    shift = k % len(items)
    return list(items[shift:]) + list(items[:shift])


def stats_ms(seconds) -> tuple[float, float]:
    """Median and 99th percentile of per-sample times, in milliseconds."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    return float(np.median(ms)), float(np.percentile(ms, 99))
