"""One run of a campaign, as a Dask task: a scenario's closed loop in a child process.

`run_task` builds the run's Config (the scenario's ``Config()`` with the campaign's
``--set`` assignments and the run's swept values, by `apply_overrides`), then forks a
child process that calls the scenario's ``run`` (no output folder: no figures, no
MeshCat) and sends back its metrics. The worker waits at most ``timeout`` seconds: a
child still running then is killed and the run recorded as an error, as is a child that
raises or dies (``os._exit``, a segfault). The Dask worker itself survives every run, so
one run cannot stop the campaign. POSIX only (``os.fork``).
"""

from __future__ import annotations

import importlib
import os
import pickle
import select
import signal
import sys
import time
import warnings
from dataclasses import dataclass

from drake_mpfc.scenarios import SCENARIOS, get_scenario
from drake_mpfc.scenarios.base import flatten_metrics, to_jsonable
from drake_mpfc.scenarios.overrides import apply_overrides


@dataclass(frozen=True)
class RunTask:
    """What a worker needs for one run (picklable)."""

    run_id: int
    scenario: str
    assignments: tuple[str, ...]
    duration: float | None
    timeout: float


@dataclass(frozen=True)
class RunOutcome:
    """What a worker sends back: ``status`` "ok" or "error", the error's one-line message,
    the run's flattened metrics and its wall time [s] (child process included)."""

    run_id: int
    status: str
    error: str | None
    metrics: dict
    wall_time: float


def scenario_module(name: str):
    """A registered scenario (see `drake_mpfc.scenarios.SCENARIOS`) or, for a dotted name,
    any importable module with ``Config`` and ``run`` like a scenario's."""
    if name in SCENARIOS or "." not in name:
        return get_scenario(name)
    try:
        module = importlib.import_module(name)
    except ImportError as exc:
        raise ValueError(f"cannot import scenario module {name!r}: {exc}") from None
    missing = [a for a in ("Config", "run") if not hasattr(module, a)]
    if missing:
        raise ValueError(f"scenario module {name!r} lacks {', '.join(missing)}")
    return module


def build_config(module, assignments):
    """The scenario's Config with ``assignments`` (``FIELD=JSON``) applied."""
    return apply_overrides(module.Config(), list(assignments))


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def _child(module, config, duration, fd: int) -> None:
    """The child's work: run, send (status, error, metrics, the modules it imported)
    through ``fd``."""
    before = set(sys.modules)
    try:
        result = module.run(config, out_dir=None, duration=duration, progress=False)
        metrics = dict(flatten_metrics(to_jsonable(result.metrics, "metrics")))
        error = metrics.get("error")
        payload = ("error" if error else "ok", error, metrics)
    except BaseException as exc:  # noqa: BLE001  (anything a run raises is its outcome)
        payload = ("error", _one_line(exc), {})
    data = pickle.dumps(payload + (sorted(set(sys.modules) - before),))
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _exit_text(status: int) -> str:
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            return f"killed by signal {signal.Signals(sig).name}"
        except ValueError:
            return f"killed by signal {sig}"
    return f"exit status {os.WEXITSTATUS(status)}"


def run_in_child(module, config, duration, timeout: float):
    """(status, error, metrics) of ``module.run(config, ...)`` in a forked child, killed
    after ``timeout`` seconds."""
    read_fd, write_fd = os.pipe()
    with warnings.catch_warnings():  # the worker has threads; the child uses none of them
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:  # the child
        code = 0
        try:
            os.close(read_fd)
            _child(module, config, duration, write_fd)
        except BaseException:  # noqa: BLE001
            code = 1
        finally:
            os._exit(code)
    os.close(write_fd)
    chunks, deadline, timed_out = [], time.monotonic() + timeout, False
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                timed_out = True
                os.kill(pid, signal.SIGKILL)
                break
            ready, _, _ = select.select([read_fd], [], [], remaining)
            if ready:
                chunk = os.read(read_fd, 1 << 16)
                if not chunk:
                    break
                chunks.append(chunk)
    finally:
        os.close(read_fd)
        _, status = os.waitpid(pid, 0)
    if timed_out:
        return "error", f"timed out after {timeout:g} s (the run was killed)", {}
    if not chunks:
        return "error", f"the run's process died ({_exit_text(status)})", {}
    *outcome, imported = pickle.loads(b"".join(chunks))
    _import_once(imported)
    return tuple(outcome)


def _import_once(names) -> None:
    """Import in this worker what a run imported lazily, so the next child (a fork)
    starts with it loaded rather than importing it again."""
    for name in names:
        if name not in sys.modules:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001  (a module that only imports in a run)
                pass


def run_task(task: RunTask) -> RunOutcome:
    """Run one closed loop of a campaign (a Dask task); never raises for the run's own
    failures (they are the outcome)."""
    start = time.perf_counter()
    try:
        module = scenario_module(task.scenario)
        config = build_config(module, task.assignments)
        status, error, metrics = run_in_child(module, config, task.duration, task.timeout)
    except Exception as exc:  # noqa: BLE001  (e.g. a Config refused on this worker)
        status, error, metrics = "error", _one_line(exc), {}
    return RunOutcome(task.run_id, status, error, metrics, time.perf_counter() - start)
