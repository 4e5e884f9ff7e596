"""The active-set warm start's guess alone on the robot's QPs, measured.

Clarabel is an interior-point method: it takes no warm start, and Drake sets it up anew for
each Solve. What a QP solved before can hand the next one is its active set
(`SQPOptions.active_set`, `drake_mpfc.ocp.active_set`). The closed loop of `robot_mpfc.py`
runs with the converged SQP (QPs to 1e-9, every row kept), or with ``--rti`` the
real-time iteration on the sparse QP with every row (no condensing, no screening), the
library's interior point solving every QP; each QP after the first is solved once more by
one round of the guess (`ActiveSetGuess.solve_round`) on the active set of the
interior point's solution of the QP before (`ActiveSetGuess.learn`): the rows active
there fixed at their bound in one linear equality, every other inequality row left out,
the terminal ellipsoid's cone left out where it was inactive and kept where it was
active. The guess holds where it satisfies the full QP's KKT conditions (the rows left
out held, the fixed rows' multipliers of their bound's sign). The loop itself is the
library's and unchanged.

Printed: how many guesses hold and why the others do not (and how many of those found the
full QP's solution all the same, their multipliers alone of the wrong sign: active rows
that depend on each other share a multiplier the equality QP may split), Drake's Solve of
the guess against the library's Solve of the full QP (wall time, medians; the guess's
set-up and check not counted), Clarabel's interior-point iterations (0: an equality QP,
one KKT solve), the largest difference of the held guesses' solutions to the full QP's
(the program's variables), and the share of QPs whose terminal cone was active.

    python benchmarks/repro/robot_active_set.py [--rti] [--samples 700]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import robot_mpfc as rb  # noqa: E402

from drake_mpfc.ocp import qp as qp_module  # noqa: E402
from drake_mpfc.ocp.active_set import ActiveSetGuess  # noqa: E402
from drake_mpfc.ocp.sqp import SQPOptions  # noqa: E402

SIGN = "a fixed row's multiplier of the wrong sign"
LEFT_OUT = "a row or cone left out violated"
FAILED = "Clarabel failed on the guess"


class TimedSolver:
    """A solver whose Solves are timed (the guess's alone, without its set-up)."""

    def __init__(self, solver):
        self.solver, self.wall = solver, 0.0

    def Solve(self, *args):  # noqa: N802 (Drake's name)
        t0 = time.perf_counter()
        result = self.solver.Solve(*args)
        self.wall = time.perf_counter() - t0
        return result


def why_not(states, following) -> str:
    """Why a round did not hold, from its states and the next round's: rows released
    (a multiplier of the wrong sign) before rows fixed (left out and violated)."""
    released = any(isinstance(s, np.ndarray) and np.any((s != 0) & (t == 0))
                   for s, t in zip(states, following))
    return SIGN if released else LEFT_OUT


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rti", action="store_true",
                    help="the real-time iteration's QPs (sparse, every row)")
    ap.add_argument("--samples", type=int, default=700)
    args = ap.parse_args(argv)
    records, failures, misses, cone = [], {}, {}, []
    guesses = {}  # the guess of each QP (by id)
    solve = qp_module.QPSubproblem.solve

    def watched(qp, solver, options):
        t0 = time.perf_counter()
        result = solve(qp, solver, options)
        wall = time.perf_counter() - t0
        guess = guesses.get(id(qp)) or guesses.setdefault(id(qp), ActiveSetGuess(qp))
        if guess.guess is not None and result.is_success():
            prog, states = guess.guess
            states = [s.copy() if isinstance(s, np.ndarray) else s for s in states]
            cone.append(any(s is True for s in states))
            timed = TimedSolver(solver)
            outcome = guess.solve_round(prog, timed, options, states)
            if outcome is None:
                failures[FAILED] = failures.get(FAILED, 0) + 1
            else:
                held, following, ok = outcome
                dw = np.abs(held.get_x_val() - result.get_x_val()).max()
                if ok:
                    records.append((wall, timed.wall, held.iterations,
                                    result.get_solver_details().iterations, dw, cone[-1]))
                else:
                    why = why_not(states, following)
                    failures[why] = failures.get(why, 0) + 1
                    misses.setdefault(why, []).append(dw)
        if result.is_success():
            guess.learn(qp.prog, result)
        return result

    options = (SQPOptions(max_iterations=1, condensing=1, bound_screening=0.0) if args.rti
               else SQPOptions(max_iterations=200, tolerance=1e-8))
    qp_module.QPSubproblem.solve = watched
    try:
        rp = rb.load_peer().robot_problem()
        rb.lockstep([rb.run_ours("loop", rp, options, args.samples)], args.samples)
    finally:
        qp_module.QPSubproblem.solve = solve
    kind = ("real-time iteration (sparse QP, every row)" if args.rti
            else "converged SQP (tolerance 1e-8)")
    tried = len(records) + sum(failures.values())
    print(f"{kind}, {args.samples} samples: {tried} QPs guessed, {len(records)} held "
          f"({100 * len(records) / max(tried, 1):.0f} %); terminal cone active in "
          f"{100 * np.mean(cone):.0f} % of the guesses")
    if not records:
        return records, failures
    a = np.array(records, dtype=float)
    for why, n in sorted(failures.items(), key=lambda kv: -kv[1]):
        same = np.array(misses.get(why, []))
        print(f"  not held: {why}: {n}; of them {np.count_nonzero(same <= a[:, 4].max())} "
              "with the full QP's solution all the same (|Δw| at most the held guesses')")
    print(f"{'held guesses':34s} {'QPs':>5s} {'full QP [ms]':>13s} {'guess [ms]':>11s} "
          f"{'ratio':>6s} {'IPM full':>9s} {'IPM guess':>10s} {'max |Δw|':>9s}")
    for name, rows in (("all", a), ("terminal cone inactive (out)", a[a[:, 5] == 0]),
                       ("terminal cone active (kept)", a[a[:, 5] == 1])):
        if not rows.size:
            continue
        full, guess = 1e3 * np.median(rows[:, 0]), 1e3 * np.median(rows[:, 1])
        print(f"{name:34s} {rows.shape[0]:5d} {full:13.3f} {guess:11.3f} "
              f"{guess / full:6.2f} {np.median(rows[:, 3]):9.0f} {np.median(rows[:, 2]):10.0f} "
              f"{rows[:, 4].max():9.1e}")
    return records, failures


if __name__ == "__main__":
    main()
