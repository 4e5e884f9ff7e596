"""The ship's full SQP (N = 100) with partial condensing: same iterates, no convergence.

The first (cold-started) sample of `ship_mpfc` from IC 2 on the grid δt = 5 s, N = 100,
solved by `MPFC` with `SQPOptions.condensing` 1, 3 and 5 (every box row, the
scenario's other settings): prints the SQP's status, iterations, stationarity and KKT
residual, and the largest input difference to condensing 1.

    python benchmarks/repro/ship_condensing_convergence.py [--intervals 100] [--ic 2]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.scenarios import ship_mpfc as ship


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intervals", type=int, default=100)
    ap.add_argument("--ic", type=int, default=2)
    ap.add_argument("--screening", type=float, default=0.0)
    args = ap.parse_args(argv)
    config = replace(ship.Config(x0=ship.INITIAL_CONDITIONS[args.ic - 1]),
                     intervals=args.intervals, substeps=max(1, 100 // args.intervals))
    base = None
    for m in (1, 3, 5, 2, 4):
        ctrl = ship.controller(config, SQPOptions(max_iterations=config.max_iterations,
                                                  condensing=m,
                                                  bound_screening=args.screening))
        z0 = ship.initial_path_state(config, ctrl.problem)
        d = ctrl.solve(np.array(config.x0), z0, 0.0)
        s = d.solution
        base = d if base is None else base
        du = np.max(np.abs(d.u_pred - base.u_pred))
        hist = [f"{h['stationarity']:.1e}" for h in s.history[-4:]] if s.history and \
            isinstance(s.history[0], dict) else s.history[-4:]
        print(f"condensing {m}: {s.status.value}, {s.iterations} iterations, stationarity "
              f"{s.stationarity:.2e}, violation {s.constraint_violation:.1e}, step "
              f"{s.step_norm:.1e}, kkt {s.kkt_residual:.2e}, objective {s.objective:.9g}, "
              f"max |Δu_pred| {du:.1e}; last iterations {hist}", flush=True)


if __name__ == "__main__":
    main()
