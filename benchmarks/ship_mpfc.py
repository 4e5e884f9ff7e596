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
limit cycle of (4.45a).

In the same run, from some initial conditions (``--lever-ics``; default IC 2 and 3 on
N = 25, IC 2 on N = 100), the QP levers (`SQPOptions.condensing`,
`SQPOptions.bound_screening`) on both grids, every variant its own Diagram and Simulator
stepped in lockstep with the others (one sample of each in turn, the order rotated every
sample, so a loaded machine slows them alike): the full SQP (the scenario's, every box
row) against bound screening 3 (condensing is for real-time iterations: a longer solve
keeps the sparse QP, `SQPOptions.condensing`); the real-time iteration
(`MPFC`'s prepared RTI, one QP per sample after a converged first sample) with every row
and with the default screening, each with condensing 1 and 3 (and 5 on N = 100). The
tables above are the full SQP's variant of this run (the other initial conditions run
it alone). Per variant: the solve time (for the
RTI its feedback, what a measurement waits for) and the RTI's preparation, the whole
controller call, Clarabel's interior-point iterations per QP, failures, and the largest
difference of the applied inputs (on the 1 s log grid) to the variant without the levers,
relative to the input range, with the path errors reached; and, for the RTI, the same
difference when the variant's controller solves the reference's samples from the
reference's previous decisions (the same data: the QP's answer without the closed loop's
amplification).

The numbers go into benchmarks/RESULTS.md between the markers
``<!-- ship_mpfc:start -->`` and ``<!-- ship_mpfc:end -->``; other sections are kept.

    python benchmarks/ship_mpfc.py [--lever-ics 2,3] [--quick] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime
import os
import time
from dataclasses import replace

import common
import numpy as np

from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.scenarios import ship_mpfc as ship
from drake_mpfc.scenarios.base import simulate_to_failure

START, END = common.markers("ship_mpfc")
GRIDS = (("δt = 20 s (thesis), N = 25", {}, (2, 3)),
         ("δt = 5 s, N = 100", {"intervals": 100, "substeps": 1}, (2,)))
"""(title, Config fields, the initial conditions the levers run from by default)."""
SQP, RTI = "SQP (the scenario's)", "RTI, every row"
"""The variants the others are compared with."""


def variants(config: ship.Config) -> list[tuple[str, str, SQPOptions]]:
    """(name, reference variant's name, options) of the levers on ``config``'s grid."""
    sqp = config.max_iterations
    rows = [(SQP, SQP, SQPOptions(max_iterations=sqp)),
            ("SQP, bound screening 3", SQP, SQPOptions(max_iterations=sqp,
                                                       bound_screening=3.0))]
    blocks = (1, 3, 5) if config.intervals >= 100 else (1, 3)
    for screening, label in ((0.0, "every row"), (None, "screening (default)")):
        for m in blocks:
            name = f"RTI, {label}" + (f", condensing {m}" if m > 1 else "")
            rows.append((name, RTI, SQPOptions(max_iterations=1, bound_screening=screening,
                                               condensing=m)))
    return rows


class Variant:
    """One variant's closed loop (its own Diagram and Simulator), stepped sample by
    sample; its controller's calls timed, with Clarabel's iterations per QP."""

    def __init__(self, name, reference, config, options, duration, record=False):
        self.name, self.reference, self.config = name, reference, config
        self.options, self.calls, self.replay_du = options, [], None
        self.h = ship.build(config, options)
        self.sim = ship.simulator(config, self.h, duration)
        self.call, self.ipm, self.error = [], [], None
        ctrl = self.h.loop.controller
        solve = ctrl.solve

        def timed_solve(*args, **kwargs):
            t0 = time.perf_counter()
            out = solve(*args, **kwargs)
            self.call.append(time.perf_counter() - t0)
            sol = out.solution
            self.ipm.append(sol.qp_iterations / max(sol.iterations, 1) if sol is not None
                            else np.nan)
            if record:
                self.calls.append((args, kwargs, out))
            return out

        ctrl.solve = timed_solve

    def advance(self, t):
        if self.error is None:
            now = self.sim.get_context().get_time()
            _, self.error = simulate_to_failure(self.h.diagram, self.sim, t - now, False)

    def finish(self):
        self.result = ship.loop_result(self.config, self.h, self.sim, self.error)
        return self

    def replay(self, reference: Variant, ctrl=None) -> float:
        """The largest difference of the inputs applied over [t_k, t_k + δ) to the
        reference's when this variant's controller (or ``ctrl``) solves the reference's
        samples 2.. from the reference's previous decisions (the same data), relative to
        U and V: the QP's answer apart from the closed loop's divergence."""
        ctrl = ship.controller(self.config, self.options) if ctrl is None else ctrl
        pieces = int(round(self.config.period * self.config.intervals
                           / self.config.horizon))
        span = input_span(ctrl)
        du = 0.0
        for args, kwargs, ref in reference.calls[1:]:
            d = ctrl.solve(*args, **kwargs)
            du = max(du, float(np.max(np.abs(d.u_pred[:pieces] - ref.u_pred[:pieces])
                                      / span)))
        return du


def run_lockstep(config: ship.Config, levers: bool = True) -> dict[str, Variant]:
    """Every variant of ``config``'s grid (without ``levers`` only the scenario's SQP) in
    lockstep from its initial condition; the RTI variants also replay the reference
    RTI's samples (`Variant.replay`)."""
    loops = [Variant(name, ref, config, opts, config.duration, record=name == RTI)
             for name, ref, opts in (variants(config) if levers else variants(config)[:1])]
    steps = int(round(config.duration / config.period))
    for k in range(1, steps + 1):
        t = min(k * config.period, config.duration)
        for v in common.turn_order(loops, k):
            v.advance(t)
    out = {v.name: v.finish() for v in loops}
    if RTI in out:
        ref = out[RTI]
        for v in out.values():
            if v.options.max_iterations == 1 and v is not ref:
                v.replay_du = v.replay(ref)
        # the scale of the QP's own tolerance: the reference's QPs solved to 1e-9
        ref.replay_du = ref.replay(ref, MPFC(ref.h.loop.controller.problem, config.period,
                                             ref.options,
                                             first_iterations=config.first_iterations,
                                             rti_qp_tolerance=1e-9))
    return out


def run_all(grid: dict, duration: float, window: float, lever_ics):
    """The scenario's SQP from every initial condition, the lockstep variants from
    ``lever_ics`` (1-based): (rows of the scenario's SQP, {variant: [Variant per
    initial condition in lever_ics]})."""
    rows, by_variant = [], {}
    for k, x0 in enumerate(ship.INITIAL_CONDITIONS):
        config = replace(ship.Config(x0=x0), duration=duration, window=window, **grid)
        t0 = time.perf_counter()
        loops = run_lockstep(config, levers=k + 1 in lever_ics)
        wall = time.perf_counter() - t0
        for name, v in loops.items():
            if k + 1 in lever_ics:
                by_variant.setdefault(name, []).append((k + 1, v))
        result = loops[SQP].result
        logs, m = result.logs, result.metrics
        ms = logs["solve_ms"]
        rows.append(dict(ic=k + 1, delta0=m["delta0"], wall=wall, first=ms[0], ms=ms[1:],
                         iterations=logs["iterations"][1:].mean(),
                         unconverged=m["solver"]["unconverged"],
                         failures=m["solver"]["failures"], fallbacks=m["solver"]["fallbacks"],
                         metrics=m))
        print(f"IC {k + 1}: first {ms[0]:.0f} ms, median {np.median(ms[1:]):.1f} ms, p99 "
              f"{np.percentile(ms[1:], 99):.1f} ms, e_window {m['max_error_window']:.3g} m, "
              f"e(t_k) {m['max_sample_error_window']:.3g} m ({len(loops)} variants in "
              f"lockstep, {wall:.1f} s)", flush=True)
        for name, v in loops.items():
            lg = v.result.logs
            print(f"    {name}: solve median {np.median(lg['solve_ms'][1:]):.1f} ms, "
                  f"failures {v.result.metrics['solver']['failures']}, final e(t_k) "
                  f"{v.result.metrics['final_sample_error']:.2g} m"
                  + (f", stopped: {v.error}" if v.error else ""), flush=True)
    return rows, by_variant


def input_span(ctrl) -> np.ndarray:
    """The widths of U and V."""
    pb = ctrl.problem
    return np.r_[pb.plant.input_bounds.upper - pb.plant.input_bounds.lower,
                 pb.v_bounds[1] - pb.v_bounds[0]]


def input_difference(loop: Variant, reference: Variant) -> float:
    """Largest |Δu|, |Δv| of the applied inputs on the log grid, relative to U and V."""
    span = input_span(loop.h.loop.controller)
    a, b = loop.result.logs, reference.result.logs
    n = min(len(a["t"]), len(b["t"]))
    du = np.abs(np.c_[a["u"][:n], a["v"][:n]] - np.c_[b["u"][:n], b["v"][:n]]) / span
    return float(du.max())


def lever_rows(by_variant: dict) -> list[str]:
    """The levers' table, pooled over the initial conditions ({name: [(IC, Variant)]})."""
    lines = [
        "| variant | solve (RTI: feedback) median [ms] | p99 [ms] | ratio "
        "| RTI preparation median [ms] | call median [ms] | call p99 [ms] "
        "| IPM iterations per QP | mean SQP iterations | unconverged samples "
        "| failures / fallbacks | max \\|Δ(u, v)\\| in the loop (relative) "
        "| max \\|Δ(u, v)\\| on the same data (relative) "
        "| max ‖e(t_k)‖ last window [m] | max final ‖e(t_k)‖ [m] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def pooled(name, get):
        return np.concatenate([np.asarray(get(v))[1:] for _, v in by_variant[name]])

    for name, loops in by_variant.items():
        ref_name = loops[0][1].reference
        solve = pooled(name, lambda v: v.result.logs["solve_ms"])
        prep = pooled(name, lambda v: v.result.logs["preparation_ms"])
        call = 1e3 * pooled(name, lambda v: v.call)
        ipm = pooled(name, lambda v: v.ipm)
        its = pooled(name, lambda v: v.result.logs["iterations"])
        ref_solve = pooled(ref_name, lambda v: v.result.logs["solve_ms"])
        solver = [v.result.metrics["solver"] for _, v in loops]
        errors = [f"IC {ic}: {v.error}" for ic, v in loops if v.error]
        du = max(input_difference(v, r) for (_, v), (_, r) in zip(loops, by_variant[ref_name]))
        replay = [v.replay_du for _, v in loops if v.replay_du is not None]
        same = f"{max(replay):.1e}" if replay else "—"
        if name == ref_name and replay:
            same += " (its QPs at 1e-9)"
        mark = " (reference)" if name == ref_name else ""
        metrics = [v.result.metrics for _, v in loops]
        lines.append(
            f"| {name}{mark} | {np.median(solve):.1f} | {np.percentile(solve, 99):.1f} "
            f"| {np.median(solve) / np.median(ref_solve):.2f} "
            f"| {np.median(prep):.1f} | {np.median(call):.1f} "
            f"| {np.percentile(call, 99):.1f} | {np.nanmedian(ipm):.1f} | {its.mean():.2f} "
            f"| {sum(s['unconverged'] for s in solver)} "
            f"| {sum(s['failures'] for s in solver)} / {sum(s['fallbacks'] for s in solver)}"
            f"{' (' + '; '.join(errors) + ')' if errors else ''} "
            f"| {du:.1e} | {same} "
            f"| {max(m['max_sample_error_window'] for m in metrics):.2g} "
            f"| {max(m['final_sample_error'] for m in metrics):.2g} |")
    return lines


def _fmt(v, spec):
    return "—" if v is None else format(v, spec)


def markdown(info, args, tables):
    m = info
    lines = [
        START,
        "## Ship output MPFC (5.19), Section 5.2.3: compute times and closed loop",
        "",
        f"Run {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"`python benchmarks/ship_mpfc.py"
        f"{' --lever-ics ' + ','.join(map(str, args.lever_ics)) if args.lever_ics else ''}"
        f"{' --quick' if args.quick else ''}`.",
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
    for title, rows, _ in tables:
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
    lines += [
        "", "### The QP levers: condensing and bound screening", "",
        "Each grid's variants ran in lockstep from the initial conditions named (one "
        "sample of each in turn, the order rotated every sample, each its own Diagram and "
        "Simulator); the tables above are the first variant's from those, the scenario's "
        "SQP alone from the others. The RTI is `MPFC`'s prepared real-time iteration (its "
        "first sample a converged SQP with the variant's options, its feedback QPs to 1e-6). "
        "Medians and p99 pooled over the initial conditions, samples 2.. "
        "(the first sample converges in every variant); solve: the SQP's time as in "
        "`solver_status`, for the RTI its feedback phase (the time a measurement waits); "
        "call: the whole controller call (for the RTI the next sample's preparation "
        "included); ratio: solve median against the reference's. IPM iterations: Clarabel's "
        "per QP (per SQP iteration), median over samples. Δ(u, v): the applied inputs on "
        "the 1 s log grid against the reference variant's, relative to U = [-0.85, 0.85] "
        "rad and V, in the loop and on the same data (the variant's controller solving "
        "the reference's samples from the reference's previous decisions; for the "
        "reference itself, its QPs at 1e-9 instead of 1e-6: the scale of the QP tolerance); "
        "unconverged: samples whose SQP stopped at its iteration limit (every RTI sample "
        "does, by design); the path errors are the largest over the initial conditions. "
        "Timings are of one run on 2 shared cores: ratios within a table are comparable, "
        "single medians move by some 10 % between runs.",
    ]
    for title, _, by_variant in tables:
        ics = ", ".join(str(ic) for ic, _ in next(iter(by_variant.values())))
        lines += ["", f"#### {title}, from IC {ics}", "", *lever_rows(by_variant)]
    lines += ["", END]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="a short run (600 s, the thesis's grid only) to check the script")
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    ap.add_argument("--lever-ics", type=lambda text: tuple(int(k) for k in text.split(",")),
                    help="initial conditions (1-5, comma-separated) the levers run from "
                         "(default: 2,3 on N = 25, 2 on N = 100)")
    args = ap.parse_args(argv)
    if args.lever_ics is not None and not set(args.lever_ics) <= {1, 2, 3, 4, 5}:
        ap.error("--lever-ics must name initial conditions 1 to 5")
    args.duration, args.window = (600.0, 300.0) if args.quick else (1800.0, 600.0)
    load_start = os.getloadavg()[0]
    tables = []
    for title, grid, lever_ics in GRIDS[:1] if args.quick else GRIDS:
        print(f"== {title}")
        ics = args.lever_ics if args.lever_ics is not None else lever_ics
        tables.append((title, *run_all(grid, args.duration, args.window, ics)))
    text = markdown(common.machine() | {"load_start": load_start}, args, tables)
    print(text)
    if not args.no_write:
        common.write_section("ship_mpfc", text)


if __name__ == "__main__":
    main()
