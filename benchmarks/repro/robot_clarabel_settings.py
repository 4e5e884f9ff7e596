"""Clarabel's settings on the robot's QPs: what each gives per QP, and what it costs.

The closed loop of `robot_mpfc.py` (δ = 5 ms, N = 30) runs with the converged SQP
(QPs to 1e-9) or the real-time iteration (``--rti``: condensing 3, feedback QPs to
`RTI_QP_TOLERANCE`); every ``--every``-th QP of the loop is solved once more with each
setting below, on the same program, and compared with the library's own settings
(``base``: `CLARABEL_DEFAULTS`, the iterative refinement stopped at 1e-10, and for the
real-time iteration `RTI_QP_OPTIONS`, 3 equilibration passes). Printed per
setting: the median wall time of Drake's Solve, Clarabel's own solve time and
interior-point iterations, the share of QPs Clarabel solved, and the largest and the
median difference of the solution to ``base``'s (scaled variables).

The loop itself keeps the library's settings: every setting sees the same QPs.

    python benchmarks/repro/robot_clarabel_settings.py [--rti] [--samples 300]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.solvers import ClarabelSolver, SolverOptions

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import robot_mpfc as rb  # noqa: E402

from drake_mpfc.ocp import qp as qp_module  # noqa: E402
from drake_mpfc.ocp.options import CLARABEL_DEFAULTS  # noqa: E402
from drake_mpfc.ocp.rti import RTI_QP_OPTIONS, RTI_QP_TOLERANCE  # noqa: E402
from drake_mpfc.ocp.sqp import SQPOptions  # noqa: E402

SETTINGS = {
    "base (the library's)": {},
    "equilibration 10 passes (Clarabel's default)": {"equilibrate_max_iter": 10},
    "iterative refinement at most 2 passes": {"iterative_refinement_max_iter": 2},
    "iterative refinement at most 1 pass": {"iterative_refinement_max_iter": 1},
    "iterative refinement off": {"iterative_refinement_enable": 0},
    "equilibration 3 passes": {"equilibrate_max_iter": 3},
    "equilibration off": {"equilibrate_enable": 0},
    "static regularisation 1e-7": {"static_regularization_constant": 1e-7},
    "max step fraction 0.995": {"max_step_fraction": 0.995},
}


def options(tolerance, extra):
    solver_id = ClarabelSolver().solver_id()
    o = SolverOptions()
    for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        o.SetOption(solver_id, key, tolerance)
    for key, value in {**CLARABEL_DEFAULTS, **extra}.items():
        o.SetOption(solver_id, key, value)
    return o


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rti", action="store_true", help="the real-time iteration's QPs")
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--every", type=int, default=3, help="solve every k-th QP again")
    args = ap.parse_args(argv)
    tolerance = RTI_QP_TOLERANCE if args.rti else 1e-9
    base = RTI_QP_OPTIONS if args.rti else {}
    variants = {name: options(tolerance, {**base, **extra}) for name, extra in SETTINGS.items()}
    records = {name: [] for name in variants}
    solve, count = qp_module.QPSubproblem.solve, [0]

    def watched(qp, solver, opts):
        count[0] += 1
        if count[0] % args.every == 0:
            prog = qp.prog if qp._condensed is None else qp._condensed.prog
            reference = None
            for name, o in variants.items():
                t0 = time.perf_counter()
                r = solver.Solve(prog, None, o)
                wall = time.perf_counter() - t0
                x = r.get_x_val()
                reference = x if reference is None else reference
                details = r.get_solver_details()
                records[name].append((wall, details.solve_time, details.iterations,
                                      r.is_success(), np.abs(x - reference).max()))
        return solve(qp, solver, opts)

    qp_module.QPSubproblem.solve = watched
    try:
        rp = rb.load_peer().robot_problem()
        o = (SQPOptions(max_iterations=1, condensing=3) if args.rti
             else SQPOptions(max_iterations=200, tolerance=1e-8))
        rb.lockstep([rb.run_ours("loop", rp, o, args.samples)], args.samples)
    finally:
        qp_module.QPSubproblem.solve = solve
    kind = "real-time iteration (condensing 3)" if args.rti else "converged SQP"
    print(f"{kind}, QPs to {tolerance:g}: {len(next(iter(records.values())))} "
          f"QPs solved with each setting")
    print(f"{'setting':44s} {'wall':>7s} {'own':>7s} {'IPM':>4s} {'solved':>7s} "
          f"{'max |Δw|':>9s} {'median':>8s}")
    for name, rows in records.items():
        a = np.array(rows, dtype=float)
        print(f"{name:44s} {1e3 * np.median(a[:, 0]):6.3f}  {1e3 * np.median(a[:, 1]):6.3f} "
              f"{np.median(a[:, 2]):4.0f} {100 * a[:, 3].mean():6.1f}% {a[:, 4].max():9.1e} "
              f"{np.median(a[:, 4]):8.1e}")
    return records


if __name__ == "__main__":
    main()
