"""How far condensing moves the ship's RTI feedback QP answers, on the same data.

The reference RTI (every box row, no condensing) runs the `ship_mpfc` loop from IC 2
on the grid δt = 5 s, N = 100, its calls recorded; then controllers with condensing 1,
3, 5 and feedback QP tolerances 1e-9 and 1e-6 solve the reference's samples 2.. from
its previous decisions. Prints the largest difference of the inputs applied over
[t_k, t_k + δ) (the first 12 pieces), relative to U and V, to the reference (1e-6) and
to condensing 1 at 1e-9. The ship's QPs weigh neither u nor v (R = 0): their answers are
only as exact as the tolerance allows, and condensing changes the KKT system Clarabel's
tolerances apply to.

    python benchmarks/repro/ship_rti_condensing_accuracy.py
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import ship_mpfc as bench  # noqa: E402  (the benchmark's Variant)

from drake_mpfc.controllers.mpfc import MPFC  # noqa: E402
from drake_mpfc.ocp.sqp import SQPOptions  # noqa: E402
from drake_mpfc.scenarios import ship_mpfc as ship  # noqa: E402
from drake_mpfc.scenarios.base import simulate_to_failure  # noqa: E402


def main():
    config = replace(ship.Config(x0=ship.INITIAL_CONDITIONS[1]), intervals=100, substeps=1)
    ref = bench.Variant("ref", "ref", config, SQPOptions(max_iterations=1,
                                                         bound_screening=0.0),
                        config.duration, record=True)
    simulate_to_failure(ref.h.diagram, ref.sim, config.duration, False)
    pieces = int(round(config.period * config.intervals / config.horizon))
    span = bench.input_span(ref.h.loop.controller)
    applied = np.array([d.u_pred[:pieces] for _, _, d in ref.calls[1:]])
    base = None
    for m, tol in ((1, 1e-9), (3, 1e-9), (5, 1e-9), (1, 1e-6), (3, 1e-6), (5, 1e-6)):
        ctrl = MPFC(ship.problem(config), config.period,
                    SQPOptions(max_iterations=1, bound_screening=0.0, condensing=m),
                    first_iterations=config.first_iterations, rti_qp_tolerance=tol)
        u = np.array([ctrl.solve(*a, **k).u_pred[:pieces] for a, k, _ in ref.calls[1:]])
        base = u if base is None else base
        print(f"condensing {m}, QP tolerance {tol:g}: to the reference "
              f"{np.max(np.abs(u - applied) / span):.1e}, to condensing 1 at 1e-9 "
              f"{np.max(np.abs(u - base) / span):.1e}", flush=True)


if __name__ == "__main__":
    main()
