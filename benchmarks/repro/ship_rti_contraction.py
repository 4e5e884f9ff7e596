"""The ship's real-time iteration at δ = 60 s: the shifted tail and one step per sample.

The closed loop of `ship_mpfc` (δ = 60 s, N = 25, every box row) from the initial
conditions named, with the scenario's SQP and with 1 (the real-time iteration), 2 and 3
SQP iterations per sample (each sample's first QP prepared, the first sample converged
as in the scenario), each twice: with the warm start's tail beyond the shifted horizon
integrated under the held input (the library's `shift_prediction` with the OCP's model)
and with the tail's state held, as before. A shift by δ = 60 s appends three of the 25
intervals of 20 s; a held state there is a shooting defect of some 200 m a node.

Printed per variant: the mean iterations per sample, the median over samples 2.. of the
KKT residual where each sample's solve stopped (its last linearisation point), the
largest path error over the last 600 s and the final one.

    python benchmarks/repro/ship_rti_contraction.py [--ic 2 3] [--iterations 1 2 3]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from drake_mpfc.controllers.base import SampledDataController
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.scenarios import ship_mpfc as ship

WINDOW = 600.0
"""The last part of the run whose path error is reported [s] (as benchmarks/ship_mpfc.py)."""


def _held_tail(self, previous, t, offsets=None):
    return previous.shifted(t, offsets)  # no model: the tail's state held


def run(config: ship.Config, options: SQPOptions | None, held: bool) -> dict:
    integrated = SampledDataController._warm_start
    if held:
        SampledDataController._warm_start = _held_tail
    try:
        result = ship.run(config, progress=False, options=options)
    finally:
        SampledDataController._warm_start = integrated
    logs, m = result.logs, result.metrics
    t = np.asarray(logs["t"])
    e = np.linalg.norm(np.asarray(logs["path_error"]).reshape(t.size, -1), axis=1)
    return dict(iterations=float(np.mean(logs["iterations"][1:])),
                kkt=float(np.median(np.asarray(logs["kkt"])[1:])),
                window=float(e[t >= t[-1] - WINDOW].max()), final=float(e[-1]),
                failures=m["solver"]["failures"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ic", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--iterations", type=int, nargs="+", default=[1, 2, 3])
    args = ap.parse_args(argv)
    if any(k < 1 for k in args.iterations) or any(
            not 1 <= ic <= len(ship.INITIAL_CONDITIONS) for ic in args.ic):
        ap.error(f"iterations >= 1 and initial conditions in 1..{len(ship.INITIAL_CONDITIONS)}")
    print("| IC | solve per sample | tail of the warm start | mean iterations | median KKT "
          f"residual at the stop | max ‖e‖ last {WINDOW:.0f} s [m] | final ‖e‖ [m] | failures |")
    print("|---|---|---|---|---|---|---|---|")
    for ic in args.ic:
        config = replace(ship.Config(), x0=tuple(ship.INITIAL_CONDITIONS[ic - 1]))
        variants = [("SQP (the scenario's)", None)] + [
            (f"{k} iteration{'s' if k > 1 else ''}" + (" (RTI)" if k == 1 else ""),
             SQPOptions(max_iterations=k, bound_screening=0.0)) for k in args.iterations]
        for name, options in variants:
            for held in (False, True):
                r = run(config, options, held)
                print(f"| {ic} | {name} | {'held' if held else 'integrated'} | "
                      f"{r['iterations']:.2f} | {r['kkt']:.1e} | {r['window']:.3g} | "
                      f"{r['final']:.3g} | {r['failures']} |")


if __name__ == "__main__":
    main()
