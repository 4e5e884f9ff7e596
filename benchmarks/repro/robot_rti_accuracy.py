"""How far the robot's real-time iteration is from the converged OCP solution, against
what Clarabel's tolerances change.

The closed loop of `robot_mpfc.py` (δ = 5 ms, N = 30) under the real-time iteration with
the given settings; at every sample the converged SQP (tolerance 1e-8) is also solved
from the same measured state, warm-started from the RTI's own prediction shifted there,
and the first inputs are compared, relative to the input range. Printed: the median,
p90 and largest |u_RTI - u_SQP| / range over samples 2.. (the transient, where the RTI
lags most, and the rest), beside the feedback median.

    python benchmarks/repro/robot_rti_accuracy.py [--duration 2.0] [--gap 1e-4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import robot_mpfc as rb  # noqa: E402

from drake_mpfc.ocp.rti import RealTimeIteration  # noqa: E402
from drake_mpfc.ocp.shooting import rk4  # noqa: E402
from drake_mpfc.ocp.sqp import SQPOptions  # noqa: E402

SPAN = np.array([8000.0, 8000.0, 100.0])  # (u1, u2, v) ranges


def closed_loop(rp, steps, qp_options):
    rti = rp.controller(SQPOptions(max_iterations=1, condensing=3), rb.PERIOD)
    if qp_options:
        rti._rti = RealTimeIteration(rti.solver, qp_tolerance=rti._rti.qp_tolerance,
                                     qp_options=qp_options)
    sqp = rp.controller(SQPOptions(max_iterations=200, tolerance=1e-8), rb.PERIOD,
                        prepare=False)
    xa, previous, gaps, feedback = np.r_[rp.x0, rp.z0], None, [], []
    for k in range(steps):
        t = k * rb.PERIOD
        d = rti.solve(xa[:4], xa[4:], t, previous)
        ref = sqp.solve(xa[:4], xa[4:], t, previous)
        gaps.append(np.abs(np.r_[d.u, d.v] - np.r_[ref.u, ref.v]) / SPAN)
        feedback.append(d.status.solve_time)
        xa = rk4(rti.ocp.dynamics, xa, np.r_[d.u, d.v], rb.PERIOD, 5)
        previous = d
    return np.array(gaps)[1:].max(axis=1), 1e3 * np.median(feedback[1:])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--gap", type=float, default=1e-4,
                    help="Clarabel's tol_gap_abs and tol_gap_rel for the second run")
    args = ap.parse_args(argv)
    rp = rb.load_peer().robot_problem()
    steps = int(round(args.duration / rb.PERIOD))
    for name, options in (("the default (tolerances 1e-6)", None),
                          (f"gap tolerances {args.gap:g}",
                           {"tol_gap_abs": args.gap, "tol_gap_rel": args.gap})):
        gap, fb = closed_loop(rp, steps, options)
        print(f"{name}: |u_RTI - u_SQP| / range median {np.median(gap):.1e}, p90 "
              f"{np.percentile(gap, 90):.1e}, max {gap.max():.1e}; feedback median "
              f"{fb:.2f} ms")


if __name__ == "__main__":
    main()
