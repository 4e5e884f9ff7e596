"""Per-sample compute time of the car's state-space MPFC (Section 5.1.4) in closed loop.

The scenario ``car_mpfc`` with the thesis's settings (T_p = 1 s, δ = 0.05 s, 20 intervals,
inputs piecewise constant on δ, RK4) runs from x(0) = (-30, 1, 0) with the full SQP and
with the real-time iteration (one QP per sample after a converged first sample), each
with and without the active-set warm start (`SQPOptions.active_set`), each run
``--repeats`` times with the repeats interleaved. The first sample (a cold start) is
reported apart. Writes the section ``car_mpfc`` of benchmarks/RESULTS.md.

    python benchmarks/car_mpfc.py [--duration 14] [--repeats 3] [--no-write]
"""

from __future__ import annotations

import argparse

import numpy as np
from common import machine, machine_line, stats_ms, write_section

from drake_mpfc.scenarios import car_mpfc as car


def closed_loop(mode: car.Mode, duration: float, active_set: bool = False) -> dict:
    result = car.run(car.Config(mode=mode, duration=duration, active_set=active_set),
                     progress=False)
    logs, m = result.logs, result.metrics
    median, p99 = stats_ms(logs["solve_ms"][1:] / 1e3)
    name = mode.value + (", active-set warm start" if active_set else "")
    return dict(mode=name, samples=m["solver"]["samples"], median=median, p99=p99,
                first=float(logs["solve_ms"][0]), iterations=float(np.mean(logs["iterations"])),
                failures=m["solver"]["failures"], end=m["path_end_time"],
                error=m["final_path_error"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=14.0)
    ap.add_argument("--repeats", type=int, default=3, help="runs of each variant, interleaved")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    info = machine()
    variants = [(mode, active_set) for mode in (car.Mode.SQP, car.Mode.RTI)
                for active_set in (False, True)]
    # The repeats interleaved: a machine whose speed drifts slows every variant alike;
    # median and p99 are the medians over the repeats of each run's.
    runs = [[closed_loop(mode, args.duration, active_set) for mode, active_set in variants]
            for _ in range(args.repeats)]
    rows = []
    for i in range(len(variants)):
        row = dict(runs[0][i])
        for key in ("median", "p99"):
            row[key] = float(np.median([r[i][key] for r in runs]))
        rows.append(row)
    lines = ["## car_mpfc (benchmarks/car_mpfc.py)", "", machine_line(info) + ".", "",
             f"Closed loop over {args.duration:g} s from x(0) = (-30, 1, 0), E1, thesis grid "
             "(N = 20, h = δ = 0.05 s). Per-sample controller time after the first sample; "
             f"each run {args.repeats} times, the repeats interleaved, median and p99 the "
             "medians over the repeats.",
             "", "| mode | samples | median [ms] | p99 [ms] | first sample [ms] | iterations "
             "(mean) | failures | θ > -0.01 at [s] | final path error |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['mode']} | {r['samples']} | {r['median']:.1f} | {r['p99']:.1f} | "
                     f"{r['first']:.0f} | {r['iterations']:.2f} | {r['failures']} | "
                     f"{r['end']} | {r['error']:.1e} |")
    lines += ["", "Target: the real-time iteration's median below δ/20 = 2.5 ms. The "
              "active-set warm start (`SQPOptions.active_set`): each QP first solved on the "
              "active set of the QP before."]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        print(f"wrote {write_section('car_mpfc', text)}")


if __name__ == "__main__":
    main()
