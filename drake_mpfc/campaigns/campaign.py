"""`Campaign`: many closed loops of one scenario over a grid or a random sample, on Dask.

    campaign = Campaign("robot_mpfc", grid=["x0[0]=linspace(-7, -5, 5)",
                                            "x0[1]=linspace(-5, -3, 5)"],
                        overrides=["mode=RTI"], duration=2.0)
    summary = campaign.run("out/roa", workers=2)      # or scheduler="tcp://host:8786"
    table = read_results("out/roa")                    # a pyarrow.Table, one row per run

Each run is the scenario's ``run`` on its Config (``Config()``, then ``overrides``, then the
run's swept values, as ``python -m drake_mpfc run NAME --set ...`` would build it),
without figures, in a child process of a Dask worker with a time limit
(`drake_mpfc.campaigns.runner`). Everything about the grid is checked when the Campaign is
made, before anything runs. Runs are numbered (``run_id``) in the order of the Cartesian
product of the grid axes (the last axis fastest) times the random draws; the values of
draw k and the Config's ``seed`` (measurement noise) of run k derive from ``seed`` and k
alone, so a campaign gives the same table wherever and in whatever order its runs go.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .grid import Axis, assignments, check_axes, draw, parse_axis, run_seed
from .progress import Progress
from .runner import RunOutcome, RunTask, build_config, run_task, scenario_module
from .store import RESULTS_FILE, ResultStore

DEFAULT_TIMEOUT = 600.0
"""Default time limit of one run [s] (wall time, the run's set-up included)."""

FLUSH_SECONDS = 2.0
"""Finished rows are written at least this often (and at the end)."""


class CampaignError(ValueError):
    """A campaign that cannot run as asked (bad grid, folder holding another campaign,
    unreachable scheduler): one line; the command line exits with status 2."""


@dataclass(frozen=True)
class CampaignSummary:
    """What `Campaign.run` did: runs in the campaign, run now, failed now (status
    ``error``), skipped (already in the folder), wall time [s], results.parquet."""

    total: int
    ran: int
    failed: int
    skipped: int
    wall_time: float
    results: Path
    figures: list = field(default_factory=list)


def _axes(texts, random: bool) -> tuple[Axis, ...]:
    if isinstance(texts, (str, Axis)):
        texts = [texts]
    return tuple(t if isinstance(t, Axis) else parse_axis(t, random=random) for t in texts)


def _column_value(value):
    """A swept value as a table cell: a number or string as it is, anything else as JSON."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value)


class Campaign:
    """Closed loops of ``scenario`` (a registered name, or a dotted module path with
    ``Config`` and ``run``) over the Cartesian product of ``grid`` axes times ``samples``
    draws of the ``random`` axes (strings as for ``--grid`` / ``--random``, or `Axis`).

    ``overrides`` are ``FIELD=JSON`` assignments applied to every run (``--set``);
    ``duration`` the simulated time of each run (default the Config's); ``timeout`` the
    wall time [s] after which a run is killed and recorded as an error; ``seed`` seeds
    the random draws and each run's Config ``seed`` (when the Config has one and it is
    neither set nor swept). Raises `CampaignError` (one line) for anything the grid or
    the Config refuse: unknown fields, indices out of range, empty lists, bad syntax,
    values a run's Config does not accept.
    """

    def __init__(self, scenario: str, grid: Sequence = (), random: Sequence = (),
                 samples: int | None = None, seed: int = 0, overrides: Sequence[str] = (),
                 duration: float | None = None, timeout: float = DEFAULT_TIMEOUT):
        try:
            self._setup(scenario, grid, random, samples, seed, overrides, duration, timeout)
        except CampaignError:
            raise
        except (TypeError, ValueError) as exc:
            raise CampaignError(" ".join(str(exc).split())) from None

    def _setup(self, scenario, grid, random, samples, seed, overrides, duration, timeout):
        if isinstance(overrides, str):
            raise TypeError("overrides must be a list of 'FIELD=JSON' strings")
        self.scenario, self.seed = str(scenario), int(seed)
        self.overrides = tuple(overrides)
        self.grid, self.random = _axes(grid, False), _axes(random, True)
        if self.random and samples is None:
            raise ValueError("--random needs --samples K (the number of draws)")
        if samples is not None and (int(samples) != samples or samples < 1):
            raise ValueError(f"--samples must be a positive integer, got {samples}")
        if samples is not None and not self.random:
            raise ValueError("--samples needs at least one --random axis")
        self.samples = int(samples) if self.random else 1
        if duration is not None and not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be positive, got {duration}")
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout}")
        self.duration, self.timeout = duration, float(timeout)
        module = scenario_module(self.scenario)
        self.base = build_config(module, self.overrides)
        axes = self.grid + self.random
        if not axes:
            raise ValueError("nothing to sweep: give at least one --grid or --random axis")
        check_axes(self.base, axes)
        names = {f.name for f in dataclasses.fields(self.base)}
        set_names = {a.partition("=")[0].strip().split(".")[0] for a in self.overrides}
        self._seeded = ("seed" in names and "seed" not in set_names
                        and all(a.field != "seed" for a in axes))
        self.points = self._points()
        self.tasks = tuple(self._task(run_id, point, module)
                           for run_id, point in enumerate(self.points))

    @property
    def labels(self) -> tuple[str, ...]:
        """The swept columns, in command-line order."""
        return tuple(a.label for a in self.grid + self.random)

    def _points(self) -> list[dict]:
        points = []
        for values in itertools.product(*(a.values for a in self.grid)):
            grid_point = dict(zip((a.label for a in self.grid), values, strict=True))
            for _ in range(self.samples):  # draw k is the k-th run: its values and seed
                points.append({**grid_point, **draw(self.random, self.seed, len(points))})
        return points

    def _task(self, run_id: int, point: dict, module) -> RunTask:
        extra = assignments(self.base, self.grid + self.random, point)
        if self._seeded:
            extra.append(f"seed={run_seed(self.seed, run_id)}")
        every = self.overrides + tuple(extra)
        try:
            build_config(module, every)  # refused here, before anything runs
        except ValueError as exc:
            where = ", ".join(f"{k}={json.dumps(v)}" for k, v in point.items())
            raise ValueError(f"run {run_id} ({where}): {exc}") from None
        return RunTask(run_id, self.scenario, every, self.duration, self.timeout)

    def spec(self) -> dict:
        """The campaign as JSON data (campaign.json): what `run` compares on resume."""
        return {"scenario": self.scenario, "overrides": list(self.overrides),
                "grid": [a.spec() for a in self.grid],
                "random": [a.spec() for a in self.random], "samples": self.samples,
                "seed": self.seed, "duration": self.duration, "runs": len(self.tasks)}

    def row(self, outcome: RunOutcome) -> dict:
        """The results row of a run: run_id, the swept values, status, error, wall_time,
        the metrics (dotted names)."""
        metrics = {k: v for k, v in outcome.metrics.items() if k != "error"}
        point = self.points[outcome.run_id]
        return {"run_id": outcome.run_id,
                **{label: _column_value(point[label]) for label in self.labels},
                "status": outcome.status, "error": outcome.error,
                "wall_time": outcome.wall_time, **metrics}

    def run(self, out, workers: int | None = None, scheduler: str | None = None,
            resume: bool = False, progress: bool | None = None,
            figures: bool = False) -> CampaignSummary:
        """Run the campaign into the folder ``out`` and return a `CampaignSummary`.

        The engine is a Dask `LocalCluster` of ``workers`` processes (default: the CPUs
        this process may use) or, with ``scheduler`` (``tcp://host:port``), an existing
        Dask cluster. Rows are written as runs finish; with ``resume`` only the runs
        missing from ``out`` run (the folder must hold this same campaign); without it a
        folder with rows is refused. ``progress``: a bar on stderr (default: when stderr
        is a terminal). ``figures``: draw the campaign's figures into ``out`` at the end
        (`drake_mpfc.campaigns.figures.draw_campaign`; needs matplotlib).
        """
        start = time.perf_counter()
        store = self._prepare(Path(out), resume)
        done = store.done() if resume else set()
        todo = [t for t in self.tasks if t.run_id not in done]
        ran = failed = 0
        if todo:
            ran, failed = self._execute(todo, store, workers, scheduler, progress)
        results = store.compact()
        paths = []
        if figures:
            from .figures import draw_campaign

            paths = draw_campaign(out, self.scenario)
        return CampaignSummary(len(self.tasks), ran, failed, len(self.tasks) - len(todo),
                               time.perf_counter() - start, results, paths)

    def _prepare(self, out: Path, resume: bool) -> ResultStore:
        try:
            store = ResultStore(out)
        except OSError as exc:
            raise CampaignError(f"cannot write to {out}: {exc.strerror or exc}") from None
        old = store.read_spec()
        if resume and old is not None and old != self.spec():
            raise CampaignError(f"{out} holds another campaign (its campaign.json differs); "
                                f"resume it with the same arguments or use another --out")
        if not resume and store.has_rows():
            raise CampaignError(f"{out} already holds a campaign ({RESULTS_FILE}); use "
                                f"--resume to run its missing rows, or another --out")
        store.write_spec(self.spec())
        return store

    def _execute(self, todo, store, workers, scheduler, progress) -> tuple[int, int]:
        from distributed import as_completed

        client, cluster = _connect(workers, scheduler)
        bar = Progress(len(todo), enabled=progress)
        rows, ran, failed, flushed = [], 0, 0, time.monotonic()
        prefix = f"drake-mpfc-run-{uuid.uuid4().hex[:8]}"
        try:
            futures = client.map(run_task, todo, key=[f"{prefix}-{t.run_id}" for t in todo],
                                 pure=False)
            ids = {f.key: t.run_id for f, t in zip(futures, todo, strict=True)}
            for future in as_completed(futures):
                if future.status == "finished":
                    outcome = future.result()
                else:  # the worker died with the run (Dask gave up rescheduling it)
                    try:
                        exc = future.exception()
                    except Exception as lost:  # noqa: BLE001  (cancelled: scheduler lost)
                        exc = lost
                    outcome = RunOutcome(ids[future.key], "error",
                                         " ".join(f"worker lost: {type(exc).__name__}: "
                                                  f"{exc}".split()), {}, math.nan)
                future.release()
                rows.append(self.row(outcome))
                ran += 1
                failed += outcome.status != "ok"
                bar.update(ran, failed)
                if time.monotonic() - flushed >= FLUSH_SECONDS:
                    store.append(rows)
                    rows, flushed = [], time.monotonic()
        finally:
            store.append(rows)
            bar.close()
            client.close()
            if cluster is not None:
                cluster.close()
        return ran, failed


def default_workers() -> int:
    """The number of CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _connect(workers: int | None, scheduler: str | None):
    """(Client, LocalCluster or None): an existing cluster at ``scheduler``, or a local
    one of ``workers`` single-threaded processes."""
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise CampaignError("give --workers or --scheduler, not both")
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise CampaignError(f"cannot reach the Dask scheduler at {scheduler}: "
                                f"{exc}") from None
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise CampaignError(f"--workers must be at least 1, got {workers}")
    # A worker that dies with a run is replaced; the run is tried once more, then recorded
    # as an error (KilledWorker) rather than stopping the campaign.
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster
