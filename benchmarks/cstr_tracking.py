"""Compute times of the CSTR tracking design and NMPC (Section 3.5.5, (3.15)).

Offline design on the thesis's grid δt = 1e-3 min (18 001 nodes), each part timed from
scratch (no cache): the reference by inversion, the RDE (3.21) with (3.22)/(3.29), the
LP (3.39) (coefficients, the MathematicalProgram and Clarabel), the shrinking (3.44), and
the largest constant level for the volume comparison.

Online: the tracking NMPC (3.15) (T_p = 1 min, N = 20, δ = 0.01 min, L~ as terminal
region, E dropped) in closed loop from every initial state of the scenario over 25 min
(2500 samples), through the controller's object face with the plant integrated by RK4
(10 substeps per δ). Compute time is the wall time of the whole controller call per
sample (reference and terminal-set update, warm start, SQP); the first sample (a cold
start) apart. Once with the SQP iterated to convergence, once as a real-time iteration
(one SQP iteration per sample after a converged first sample).

The numbers go into benchmarks/RESULTS.md between ``<!-- cstr_tracking:start -->`` and
``<!-- cstr_tracking:end -->``; other sections are kept.

    python benchmarks/cstr_tracking.py [--duration 25] [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time
from importlib.metadata import version

import common
import numpy as np

from drake_mpfc.design.level_sets import (
    compare_with_constant_level,
    design_level_sets,
    level_set_coefficients,
    solve_level_set_lp,
)
from drake_mpfc.design.riccati import design_riccati
from drake_mpfc.ocp.shooting import rk4
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.scenarios import cstr_tracking as ct
from drake_mpfc.thesis.cstr import cstr_reference

START, END = common.markers("cstr_tracking")
PLANT_SUBSTEPS = 10


def design_times(config: ct.Config, repeats: int) -> dict:
    """Median wall times [s] of the offline design's parts over ``repeats`` runs."""
    model = ct.model(config)
    runs = []
    for _ in range(repeats):
        row = {}
        t0 = time.perf_counter()
        ref = cstr_reference(model, config.concentration_start, config.concentration_end,
                             config.transition)
        row["reference"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ric = design_riccati(ref, np.array(config.q_f), np.array([[config.r_f]]),
                             dt=config.design_dt)
        row["riccati"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        coef = level_set_coefficients(ric)
        row["lp_coefficients"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, info = solve_level_set_lp(coef)
        row["lp"] = time.perf_counter() - t0
        row["lp_clarabel"] = info["solve_time"]
        row["lp_iterations"] = info["iterations"]
        t0 = time.perf_counter()
        ls = design_level_sets(ric)
        row["level_sets"] = time.perf_counter() - t0
        row["shrinking"] = row["level_sets"] - row["lp_coefficients"] - row["lp"]
        t0 = time.perf_counter()
        cmp = compare_with_constant_level(ls)
        row["constant_level"] = time.perf_counter() - t0
        row["grid"] = ls.t.size
        row["rows"] = info["rows"]
        row["volume_ratio"] = cmp.mean_ratio
        runs.append(row)
    return {k: float(np.median([r[k] for r in runs])) for k in runs[0]}


def closed_loop(config: ct.Config, x0, steps: int, options: SQPOptions) -> dict:
    d = ct.design(config)
    ctrl = ct.TrackingNMPC(ct.problem(config, d), config.period, options)
    model, ref = d.model, d.reference
    x, prev = np.array(x0, dtype=float), None
    wall, sqp, qp, its, fails, terminal = [], [], [], [], 0, 0.0
    for k in range(steps):
        t = k * config.period
        t0 = time.perf_counter()
        dec = ctrl.solve(x, t=t, previous=prev)
        wall.append(time.perf_counter() - t0)
        sqp.append(dec.status.solve_time)
        qp.append(dec.solution.qp_time if dec.solution is not None else 0.0)
        its.append(dec.status.iterations)
        fails += dec.status.fallback
        terminal = max(terminal, ctrl.terminal_violation(dec))
        for _ in range(PLANT_SUBSTEPS):
            x = rk4(model, x, dec.u, config.period / PLANT_SUBSTEPS)
        prev = dec
    wall, sqp, qp = 1e3 * np.array(wall), 1e3 * np.array(sqp), 1e3 * np.array(qp)
    t_end = steps * config.period
    return {"x0": tuple(x0), "median": float(np.median(wall[1:])),
            "p99": float(np.percentile(wall[1:], 99)), "max": float(np.max(wall[1:])),
            "first": float(wall[0]), "wall": wall, "iterations": float(np.mean(its[1:])),
            "qp_share": float(qp.sum() / sqp.sum()), "sqp_share": float(sqp.sum() / wall.sum()),
            "failures": fails, "terminal_violation": terminal,
            "final_error": float(np.linalg.norm(x - ref.state(np.array(t_end))))}


def markdown(info, args, times, modes) -> str:
    m = info
    lines = [
        START,
        "## CSTR tracking NMPC (3.15), Section 3.5.5: compute times",
        "",
        f"Run {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"`python benchmarks/cstr_tracking.py --duration {args.duration:g} "
        f"--repeats {args.repeats}{' --quick' if args.quick else ''}`.",
        f"Machine: {m['nproc']} CPUs available ({m['cpu']}), Python {m['python']}, "
        f"drake {m['drake']}, numpy {m['numpy']}, scipy {m['scipy']}. 1-minute load average "
        f"{m['load_start']:.1f} at the start, {m['load']:.1f} at the end"
        + (": other processes shared the CPUs, the times are those of a loaded machine."
           if max(m["load_start"], m["load"]) > 1.5 else "."),
        "",
        f"Offline design on δt = 1e-3 min ({times['grid']:.0f} nodes; LP (3.39) with "
        f"{times['rows']:.0f} rows), median wall time of {args.repeats} run(s) from scratch:",
        "",
        "| part | time [s] |",
        "|---|---|",
        f"| reference by inversion | {times['reference']:.3f} |",
        f"| RDE (3.21), ARE (3.22), Q(t) (3.29) check | {times['riccati']:.2f} |",
        f"| LP (3.39): coefficients (S⁻¹, q, σ, κ) | {times['lp_coefficients']:.2f} |",
        f"| LP (3.39): MathematicalProgram + Clarabel ({times['lp_iterations']:.0f} "
        f"iterations, Clarabel's own {times['lp_clarabel']:.2f} s) | {times['lp']:.2f} |",
        f"| shrinking (3.44) to π~ | {times['shrinking']:.2f} |",
        f"| **RDE + LP + shrinking** | **{times['riccati'] + times['level_sets']:.2f}** |",
        f"| largest constant level (volume comparison; mean ratio "
        f"{times['volume_ratio']:.2f}) | {times['constant_level']:.2f} |",
        "",
        f"Closed loops over {args.duration:g} min (δ = 0.01 min, "
        f"{int(round(args.duration / 0.01))} samples) from each initial state, N = 20, "
        "T_p = 1 min, RK4 one step per interval; per-sample wall time of the controller "
        "call (first sample apart):",
        "",
        "| mode | x0 (c_A, T) | median [ms] | p99 [ms] | max [ms] | first [ms] "
        "| mean iterations | failed samples | max terminal violation | final error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, loops in modes.items():
        for lp in loops:
            lines.append(
                f"| {name} | ({lp['x0'][0]:g}, {lp['x0'][1]:g}) | {lp['median']:.1f} "
                f"| {lp['p99']:.1f} | {lp['max']:.1f} | {lp['first']:.0f} "
                f"| {lp['iterations']:.2f} | {lp['failures']} | {lp['terminal_violation']:.1e} "
                f"| {lp['final_error']:.1e} |")
        pooled = np.concatenate([lp["wall"][1:] for lp in loops])
        lines.append(f"| {name} | all | {np.median(pooled):.1f} "
                     f"| {np.percentile(pooled, 99):.1f} | {pooled.max():.1f} | | "
                     f"{np.mean([lp['iterations'] for lp in loops]):.2f} "
                     f"| {sum(lp['failures'] for lp in loops)} | | |")
    shares = "; ".join(
        f"{name}: SQP {100 * np.mean([lp['sqp_share'] for lp in loops]):.0f} % of the call, "
        f"Clarabel's Solve {100 * np.mean([lp['qp_share'] for lp in loops]):.0f} % of the SQP"
        for name, loops in modes.items())
    lines += ["", f"Where the time goes (summed over the samples) — {shares}. The rest of the "
              "SQP is the linearisation, the QP update and the line search in Python; outside "
              "the SQP, the node and terminal parameters of `TrackingNMPC.parameters`.",
              "", END]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=25.0, help="closed-loop time [min]")
    ap.add_argument("--repeats", type=int, default=3, help="runs of the offline design")
    ap.add_argument("--quick", action="store_true",
                    help="a short run (2 min, two initial states, one design) to check the script")
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    args = ap.parse_args(argv)
    config = ct.Config()
    states = config.initial_states
    if args.quick:
        args.duration, args.repeats, states = min(args.duration, 2.0), 1, states[:2]
    steps = int(round(args.duration / config.period))
    load_start = os.getloadavg()[0]
    times = design_times(config, args.repeats)
    print("design:", {k: round(v, 3) for k, v in times.items()}, flush=True)
    modes = {}
    for name, options in (("SQP", SQPOptions(max_iterations=config.max_iterations)),
                          ("RTI", SQPOptions(max_iterations=1))):
        modes[name] = []
        for x0 in states:
            lp = closed_loop(config, x0, steps, options)
            print(f"{name} x0={x0}: median {lp['median']:.1f} ms, p99 {lp['p99']:.1f} ms, "
                  f"first {lp['first']:.0f} ms, iterations {lp['iterations']:.2f}, failures "
                  f"{lp['failures']}, terminal {lp['terminal_violation']:.1e}, final error "
                  f"{lp['final_error']:.1e}", flush=True)
            modes[name].append(lp)
    info = {"nproc": os.cpu_count(), "cpu": platform.processor() or platform.machine(),
            "python": platform.python_version(), "drake": version("drake"),
            "numpy": np.__version__, "scipy": version("scipy"), "load_start": load_start,
            "load": os.getloadavg()[0]}
    text = markdown(info, args, times, modes)
    print(text)
    if not args.no_write:
        print(f"wrote {common.write_section('cstr_tracking', text)}")


if __name__ == "__main__":
    main()
