"""A robot campaign on Dask (Section 5.2.2, Fig. 5.8's initial conditions): speed-up with
workers and the overhead per run against the same closed loops in one process.

The campaign sweeps the robot's initial joint angles (q1(0), q2(0)) over a SIDE x SIDE grid
around the path's start p(θ0) = (-6.35, -3.93) (±2 rad), with real-time iterations over
DURATION s of simulated time per run. It runs three ways: the same loops one after another
in this process (the scenario's ``run``, no Dask), then as a campaign with 1 and with 2
workers (a Dask LocalCluster started by the campaign, a forked child per run). Writes the
section ``campaign`` of benchmarks/RESULTS.md.

    python benchmarks/campaign.py [--side 8] [--duration 0.5] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

from common import machine, machine_line, write_section

from drake_mpfc.campaigns import Campaign, is_timing_column, read_results
from drake_mpfc.campaigns.runner import build_config, scenario_module

OVERRIDES = ["mode=RTI", "meshcat=false"]


def grid(side: int) -> list[str]:
    return [f"x0[0]=linspace(-8.35, -4.35, {side})", f"x0[1]=linspace(-5.93, -1.93, {side})"]


def in_one_process(campaign: Campaign) -> tuple[float, list[float]]:
    """Wall time of the campaign's loops run one after another here, and their final
    path errors."""
    module = scenario_module(campaign.scenario)
    start, errors = time.perf_counter(), []
    for task in campaign.tasks:
        config = build_config(module, task.assignments)
        result = module.run(config, duration=task.duration, progress=False)
        errors.append(result.metrics["final_path_error"])
    return time.perf_counter() - start, errors


def on_dask(campaign: Campaign, workers: int, folder: Path):
    summary = campaign.run(folder, workers=workers, progress=False)
    return summary, read_results(folder)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=8, help="grid side (SIDE² runs; default 8)")
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    info = machine()
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    campaign = Campaign("robot_mpfc", grid=grid(args.side), overrides=OVERRIDES,
                        duration=args.duration)
    n = len(campaign.tasks)
    serial, errors = in_one_process(campaign)
    print(f"one process: {serial:.1f} s for {n} runs")
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            summary, table = on_dask(campaign, workers, Path(tmp) / f"w{workers}")
            runs[workers] = (summary, table)
            print(f"{workers} worker(s): {summary.wall_time:.1f} s, {summary.failed} failed")
    load_end = os.getloadavg()[0]
    t1, t2 = runs[1][0].wall_time, runs[2][0].wall_time
    tables = [{c: runs[w][1].column(c).to_pylist() for c in runs[w][1].column_names
               if not is_timing_column(c)} for w in (1, 2)]
    same = tables[0] == tables[1]
    same_as_serial = runs[1][1].column("final_path_error").to_pylist() == errors
    mean_run = sum(runs[1][1].column("wall_time").to_pylist()) / n
    lines = [
        "## Campaign on Dask: robot_mpfc (benchmarks/campaign.py)", "",
        f"Run {started}, `python benchmarks/campaign.py --side {args.side} "
        f"--duration {args.duration:g}`.",
        machine_line(info) + f"; load average {load_end:.1f} at the end. The machine is "
        "shared with other users' jobs: wall times and the speed-up vary with their load.", "",
        f"{n} closed loops of robot_mpfc (RTI, {args.duration:g} s simulated each, δ = 5 ms, "
        f"N = 30) from a {args.side} x {args.side} grid of (q1(0), q2(0)) within ±2 rad of "
        "p(θ0); the same loops one after another in one process (the scenario's `run`) and "
        "as a campaign (`Campaign.run`: a Dask LocalCluster of single-threaded worker "
        "processes, each run in a forked child with a time limit, rows to parquet as they "
        "finish). Campaign wall times include starting the cluster and its workers' imports.",
        "", "| engine | wall [s] | per run [s] | speed-up vs 1 worker | failed runs |",
        "|---|---|---|---|---|",
        f"| one process, no Dask | {serial:.1f} | {serial / n:.2f} | - | - |",
        f"| campaign, 1 worker | {t1:.1f} | {t1 / n:.2f} | 1.00 | {runs[1][0].failed} |",
        f"| campaign, 2 workers | {t2:.1f} | {t2 / n:.2f} | {t1 / t2:.2f} | "
        f"{runs[2][0].failed} |", "",
        f"Overhead of the campaign per run (1 worker against one process): "
        f"{(t1 - serial) / n:.2f} s ({100 * (t1 - serial) / serial:.0f} %); a run's own wall "
        f"time in its worker (fork, set-up, simulation, metrics) {mean_run:.2f} s on average. "
        f"Speed-up with 2 workers: {t1 / t2:.2f}x (target >= 1.7x). "
        f"Tables of 1 and 2 workers equal apart from timings: {'yes' if same else 'NO'}; "
        f"final path errors equal to the one-process runs': "
        f"{'yes' if same_as_serial else 'NO'}."]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        print(f"wrote {write_section('campaign', text)}")


if __name__ == "__main__":
    main()
