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

In the same run, from the first ``--lever-states`` initial states (default 2), the QP
levers (`SQPOptions.condensing`, `SQPOptions.bound_screening`) in lockstep with the two
modes (one sample of each variant in turn, the order rotated every sample, so a loaded
machine slows them alike): the full SQP (every box row) against bound screening 3
(condensing is for real-time iterations: a longer solve keeps the sparse QP); the
real-time iteration with every row and with the default screening,
each with condensing 1 and 3, and with screening condensing 5 (N = 20 is short: blocks
of 3 leave a last block of 2). Per variant: the call's and the SQP's median and p99,
Clarabel's Solve and its interior-point iterations per QP, failures, the largest
difference of the applied inputs to the variant without the levers (relative to U) and
the final tracking error. `TrackingNMPC` solves its real-time iteration in one phase
after the measurement (no preparation split): the SQP time is what a measurement waits
for.

The numbers go into benchmarks/RESULTS.md between ``<!-- cstr_tracking:start -->`` and
``<!-- cstr_tracking:end -->``; other sections are kept.

    python benchmarks/cstr_tracking.py [--duration 25] [--repeats 3] [--lever-states 2] [--quick]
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


def variants(config: ct.Config) -> dict[str, tuple[str, SQPOptions]]:
    """{name: (reference variant's name, options)}: the two modes and the levers."""
    sqp = config.max_iterations
    return {
        "SQP": ("SQP", SQPOptions(max_iterations=sqp)),
        "SQP, bound screening 3": ("SQP", SQPOptions(max_iterations=sqp, bound_screening=3.0)),
        "RTI, every row": ("RTI, every row", SQPOptions(max_iterations=1, bound_screening=0.0)),
        "RTI, every row, condensing 3": ("RTI, every row", SQPOptions(
            max_iterations=1, bound_screening=0.0, condensing=3)),
        "RTI": ("RTI, every row", SQPOptions(max_iterations=1)),
        "RTI, condensing 3": ("RTI, every row", SQPOptions(max_iterations=1, condensing=3)),
        "RTI, condensing 5": ("RTI, every row", SQPOptions(max_iterations=1, condensing=5)),
    }


MODES = ("SQP", "RTI")
"""The variants of the main table: the defaults (the RTI's screens its boxes)."""


def closed_loops(config: ct.Config, x0, steps: int, options: dict[str, SQPOptions]) -> dict:
    """The closed loop from x0 under each of ``options`` ({name: SQPOptions}), in lockstep."""
    d = ct.design(config)
    model, ref = d.model, d.reference
    names = list(options)
    ctrls = {n: ct.TrackingNMPC(ct.problem(config, d), config.period, options[n])
             for n in names}
    x = {n: np.array(x0, dtype=float) for n in names}
    prev = dict.fromkeys(names)
    keys = ("wall", "sqp", "qp", "its", "ipm", "u")
    rec = {n: {k: [] for k in keys} | {"fails": 0, "terminal": 0.0} for n in names}
    for k in range(steps):
        t = k * config.period
        for n in common.turn_order(names, k):
            r = rec[n]
            t0 = time.perf_counter()
            dec = ctrls[n].solve(x[n], t=t, previous=prev[n])
            r["wall"].append(time.perf_counter() - t0)
            sol = dec.solution
            r["sqp"].append(dec.status.solve_time)
            r["qp"].append(sol.qp_time if sol is not None else 0.0)
            r["its"].append(dec.status.iterations)
            r["ipm"].append(sol.qp_iterations / max(sol.iterations, 1) if sol is not None
                            else np.nan)
            r["u"].append(dec.u.copy())
            r["fails"] += dec.status.fallback
            r["terminal"] = max(r["terminal"], ctrls[n].terminal_violation(dec))
            for _ in range(PLANT_SUBSTEPS):
                x[n] = rk4(model, x[n], dec.u, config.period / PLANT_SUBSTEPS)
            prev[n] = dec
    t_end = steps * config.period
    out = {}
    for n in names:
        r = rec[n]
        wall, sqp, qp = (1e3 * np.array(r[k]) for k in ("wall", "sqp", "qp"))
        out[n] = {"x0": tuple(x0), "median": float(np.median(wall[1:])),
                  "p99": float(np.percentile(wall[1:], 99)), "max": float(np.max(wall[1:])),
                  "first": float(wall[0]), "wall": wall, "sqp": sqp, "qp": qp,
                  "ipm": np.array(r["ipm"]), "u": np.array(r["u"]),
                  "iterations": float(np.mean(r["its"][1:])),
                  "qp_share": float(qp.sum() / sqp.sum()),
                  "sqp_share": float(sqp.sum() / wall.sum()),
                  "failures": r["fails"], "terminal_violation": r["terminal"],
                  "final_error": float(np.linalg.norm(x[n] - ref.state(np.array(t_end))))}
    return out


def lever_table(levers: dict[str, list[dict]], refs: dict[str, str], span: float) -> list[str]:
    """The levers' rows, pooled over their initial states (samples 2..)."""
    lines = [
        "| variant | call median [ms] | call p99 [ms] | SQP median [ms] | SQP p99 [ms] "
        "| ratio | Clarabel Solve median [ms] | IPM iterations per QP | mean SQP iterations "
        "| failed samples | max \\|Δu\\| to the reference (relative to U) "
        "| max final error |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def pooled(name, key):
        return np.concatenate([lp[key][1:] for lp in levers[name]])

    for name, loops in levers.items():
        ref = refs[name]
        sqp = pooled(name, "sqp")
        du = max(float(np.max(np.abs(a["u"] - b["u"]))) for a, b in zip(loops, levers[ref]))
        mark = " (reference)" if name == ref else ""
        lines.append(
            f"| {name}{mark} | {np.median(pooled(name, 'wall')):.2f} "
            f"| {np.percentile(pooled(name, 'wall'), 99):.2f} | {np.median(sqp):.2f} "
            f"| {np.percentile(sqp, 99):.2f} "
            f"| {np.median(sqp) / np.median(pooled(ref, 'sqp')):.2f} "
            f"| {np.median(pooled(name, 'qp')):.2f} | {np.nanmedian(pooled(name, 'ipm')):.1f} "
            f"| {np.mean([lp['iterations'] for lp in loops]):.2f} "
            f"| {sum(lp['failures'] for lp in loops)} | {du / span:.1e} "
            f"| {max(lp['final_error'] for lp in loops):.1e} |")
    return lines


def markdown(info, args, times, modes, levers=None, config=None) -> str:
    m = info
    lines = [
        START,
        "## CSTR tracking NMPC (3.15), Section 3.5.5: compute times",
        "",
        f"Run {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"`python benchmarks/cstr_tracking.py --duration {args.duration:g} "
        f"--repeats {args.repeats} --lever-states {args.lever_states}"
        f"{' --quick' if args.quick else ''}`.",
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
        "T_p = 1 min, RK4 one step per interval; the SQP and the RTI with their default "
        "options (the RTI screens its box rows, `SQPOptions.bound_screening`); per-sample "
        "wall time of the controller call (first sample apart):",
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
              "the SQP, the node and terminal parameters of `TrackingNMPC.parameters`."]
    if levers:
        refs = {name: ref for name, (ref, _) in variants(config).items()}
        span = config.input_upper - config.input_lower
        states = ", ".join(f"({lp['x0'][0]:g}, {lp['x0'][1]:g})"
                           for lp in next(iter(levers.values())))
        lines += [
            "", "### The QP levers: condensing and bound screening", "",
            f"From {states}: every variant's closed loop in lockstep with the others (one "
            "sample of each in turn, the order rotated every sample; the two modes above "
            "from these states are the variants SQP and RTI of the same run). Medians and "
            "p99 pooled over the states, samples 2..; call: the whole controller call; "
            "SQP: the solve (`TrackingNMPC` has no preparation phase, its RTI's SQP time is "
            "what a measurement waits for); ratio: SQP median against the reference's; "
            "Clarabel Solve: the time in Drake's Solve per sample; IPM iterations: "
            "Clarabel's per QP (per SQP iteration), median over samples; Δu: the applied "
            f"inputs against the reference variant's, relative to U = [{config.input_lower:g}, "
            f"{config.input_upper:g}] K. One run on 2 shared cores: ratios within the table "
            "are comparable, single medians move by some 10 % between runs.",
            "", *lever_table(levers, refs, span)]
    lines += ["", END]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=25.0, help="closed-loop time [min]")
    ap.add_argument("--repeats", type=int, default=3, help="runs of the offline design")
    ap.add_argument("--quick", action="store_true",
                    help="a short run (2 min, two initial states, one design) to check the script")
    ap.add_argument("--lever-states", type=int, default=2,
                    help="initial states (the first ones) the levers' variants run from")
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    args = ap.parse_args(argv)
    if args.lever_states < 0:
        ap.error("--lever-states must be >= 0")
    config = ct.Config()
    states = config.initial_states
    if args.quick:
        args.duration, args.repeats, states = min(args.duration, 2.0), 1, states[:2]
    steps = int(round(args.duration / config.period))
    load_start = os.getloadavg()[0]
    times = design_times(config, args.repeats)
    print("design:", {k: round(v, 3) for k, v in times.items()}, flush=True)
    modes, levers = {name: [] for name in MODES}, {}
    table = variants(config)
    for i, x0 in enumerate(states):
        names = list(table) if i < args.lever_states else list(MODES)
        loops = closed_loops(config, x0, steps, {n: table[n][1] for n in names})
        for name, lp in loops.items():
            if name in MODES:
                modes[name].append(lp)
            if i < args.lever_states:
                levers.setdefault(name, []).append(lp)
            print(f"{name} x0={x0}: median {lp['median']:.1f} ms, p99 {lp['p99']:.1f} ms, "
                  f"first {lp['first']:.0f} ms, iterations {lp['iterations']:.2f}, failures "
                  f"{lp['failures']}, terminal {lp['terminal_violation']:.1e}, final error "
                  f"{lp['final_error']:.1e}", flush=True)
    info = {"nproc": os.cpu_count(), "cpu": platform.processor() or platform.machine(),
            "python": platform.python_version(), "drake": version("drake"),
            "numpy": np.__version__, "scipy": version("scipy"), "load_start": load_start,
            "load": os.getloadavg()[0]}
    text = markdown(info, args, times, modes, levers, config)
    print(text)
    if not args.no_write:
        print(f"wrote {common.write_section('cstr_tracking', text)}")


if __name__ == "__main__":
    main()
