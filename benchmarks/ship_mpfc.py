"""Compute times and closed-loop numbers of the ship's output MPFC (Section 5.2.3, (5.19)).

The scenario ``ship_mpfc`` (Drake diagram: ship (4.6), θ'' = v, and the MPFC, which
applies its open-loop input on its 20 s pieces) runs from each of its five initial
conditions over 1800 s (δ = 60 s, 30 samples), with the thesis's input grid (N = 25,
δt = 20 s, 4 RK4 steps per interval) and with a refined one (N = 100, δt = 5 s, 1 RK4
step). Reported per run: the SQP's solve time per sample (`solver_status`: linearisation,
QP updates, Clarabel, line search), median and p99 over samples 2.. with the cold-started
first sample apart, iterations, unconverged samples, failures; and what the loop reaches:
path error at the sampling instants and between them over the last 600 s, deviation from
the exact path-following inputs (4.47) along the loop's own (θ, x3), distance to the forward
limit cycle of (4.45a). The numbers go into benchmarks/RESULTS.md between the markers
``<!-- ship_mpfc:start -->`` and ``<!-- ship_mpfc:end -->``; other sections are kept.

    python benchmarks/ship_mpfc.py [--quick] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime
import os
import time
from dataclasses import replace

import common
import numpy as np

from drake_mpfc.scenarios import ship_mpfc as ship

START, END = common.markers("ship_mpfc")
GRIDS = (("δt = 20 s (thesis), N = 25", {}),
         ("δt = 5 s, N = 100", {"intervals": 100, "substeps": 1}))


def run_all(grid: dict, duration: float, window: float):
    rows = []
    for k, x0 in enumerate(ship.INITIAL_CONDITIONS):
        config = replace(ship.Config(x0=x0), duration=duration, window=window, **grid)
        t0 = time.perf_counter()
        result = ship.run(config, progress=False)
        wall = time.perf_counter() - t0
        logs, m = result.logs, result.metrics
        ms = logs["solve_ms"]
        rows.append(dict(ic=k + 1, delta0=m["delta0"], wall=wall, first=ms[0], ms=ms[1:],
                         iterations=logs["iterations"][1:].mean(),
                         unconverged=m["solver"]["unconverged"],
                         failures=m["solver"]["failures"], fallbacks=m["solver"]["fallbacks"],
                         metrics=m))
        print(f"IC {k + 1}: first {ms[0]:.0f} ms, median {np.median(ms[1:]):.1f} ms, p99 "
              f"{np.percentile(ms[1:], 99):.1f} ms, e_window {m['max_error_window']:.3g} m, "
              f"e(t_k) {m['max_sample_error_window']:.3g} m ({wall:.1f} s)", flush=True)
    return rows


def _fmt(v, spec):
    return "—" if v is None else format(v, spec)


def markdown(info, args, tables):
    m = info
    lines = [
        START,
        "## Ship output MPFC (5.19), Section 5.2.3: compute times and closed loop",
        "",
        f"Run {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"`python benchmarks/ship_mpfc.py{' --quick' if args.quick else ''}`.",
        f"Machine: {m['nproc']} CPUs available ({m['cpu']}), Python {m['python']}, "
        f"drake {m['drake']}, numpy {m['numpy']}. 1-minute load average "
        f"{m['load_start']:.1f} at the start, {m['load']:.1f} at the end"
        + (": other processes shared the CPUs, the times are those of a loaded machine."
           if max(m["load_start"], m["load"]) > 1.5 else "."),
        "",
        f"Closed loop of the `ship_mpfc` scenario (Drake diagram, RK5 plant integration at "
        f"1e-9) over {args.duration:g} s from the scenario's five initial conditions "
        "(δ(x3, θ(0)) < 0 for IC 1, 3, 5), δ = 60 s, T_p = 500 s, SQP to relative "
        "stationarity 1e-6 (at most 50 iterations, 200 at the first sample). Solve time: "
        "the SQP's own time per sample as reported in `solver_status`; median and p99 over "
        "samples 2.., the cold-started first sample apart. Errors: ‖e‖ on the 1 s log grid "
        f"and at the sampling instants t_k over the last {args.window:g} s; deviations from "
        "(4.47) over the same window, pointwise and against u_P, v_P averaged over each "
        "input piece; limit cycle: largest distance of x3 to x3_cycle(θ) there.",
    ]
    for title, rows in tables:
        all_ms = np.concatenate([r["ms"] for r in rows])
        lines += [
            "", f"### {title}", "",
            f"All initial conditions together: median {np.median(all_ms):.1f} ms, p99 "
            f"{np.percentile(all_ms, 99):.1f} ms, max {all_ms.max():.1f} ms per sample "
            f"({all_ms.size} samples); first samples "
            + ", ".join(f"{r['first']:.0f}" for r in rows) + " ms.",
            "",
            "| IC | δ(0) | median [ms] | p99 [ms] | first [ms] | mean iterations "
            "| unconverged | failures / fallbacks | e < 1 m from [s] | max ‖e‖ [m] "
            "| max ‖e(t_k)‖ [m] | u − u_P: max / piece mean [rad] "
            "| v − v_P: max / piece mean | x3 to limit cycle [rad] |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            mt = r["metrics"]
            lines.append(
                f"| {r['ic']} | {r['delta0']:.2f} | {np.median(r['ms']):.1f} "
                f"| {np.percentile(r['ms'], 99):.1f} | {r['first']:.0f} "
                f"| {r['iterations']:.2f} | {r['unconverged']} "
                f"| {r['failures']} / {r['fallbacks']} | {_fmt(mt['t_below_1m'], '.0f')} "
                f"| {mt['max_error_window']:.3g} | {mt['max_sample_error_window']:.2g} "
                f"| {_fmt(mt.get('u_deviation_max'), '.3f')} / "
                f"{_fmt(mt.get('u_deviation_piece_mean_max'), '.3f')} "
                f"| {_fmt(mt.get('v_deviation_max'), '.4f')} / "
                f"{_fmt(mt.get('v_deviation_piece_mean_max'), '.4f')} "
                f"| {_fmt(mt.get('cycle_heading_deviation_max'), '.1e')} |")
    lines += ["", END]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="a short run (600 s, the thesis's grid only) to check the script")
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    args = ap.parse_args(argv)
    args.duration, args.window = (600.0, 300.0) if args.quick else (1800.0, 600.0)
    load_start = os.getloadavg()[0]
    tables = []
    for title, grid in GRIDS[:1] if args.quick else GRIDS:
        print(f"== {title}")
        tables.append((title, run_all(grid, args.duration, args.window)))
    text = markdown(common.machine() | {"load_start": load_start}, args, tables)
    print(text)
    if not args.no_write:
        common.write_section("ship_mpfc", text)


if __name__ == "__main__":
    main()
