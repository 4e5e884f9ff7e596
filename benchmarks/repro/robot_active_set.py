"""What an active-set warm start would give Clarabel on the robot's QPs, measured.

Clarabel is an interior-point solver: it takes no warm start, and Drake sets it up anew for
each Solve. What a QP solved before can hand the next one is its active set. The closed
loop of `robot_mpfc.py` runs with the converged SQP (QPs to 1e-9, every row kept), or with
``--rti`` the real-time iteration on the sparse QP with every row (no condensing, no
screening, so that the program's rows are the QP's); each QP after the first is solved
once more on the active set of the QP before it: the rows active there (a multiplier
larger than the row's distance to its bound) fixed at their bound in one linear equality,
every other inequality row out (bounds ±inf, which Drake does not pass on), the terminal
ellipsoid's cone out where it was inactive and kept where it was active. The solution of
that guess is the QP's own when it holds every row it left out and the multipliers of the
rows it fixed have the sign of their bound (the KKT conditions of the full QP; one round,
no active-set iterations). The loop itself is the library's and unchanged.

Printed: how many guesses hold and why the others do not (and how many of those found the
full QP's solution all the same, their multipliers alone of the wrong sign: active rows
that depend on each other share a multiplier the equality QP may split), Drake's Solve of the guess
against the library's Solve of the full QP (wall time, medians; the guess's set-up in this
script is not counted), Clarabel's interior-point iterations (0: an equality QP, one KKT
solve), the largest difference of the held guesses' solutions to the full QP's (scaled
variables), and the share of QPs whose terminal cone was active.

    python benchmarks/repro/robot_active_set.py [--rti] [--samples 700]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import BoundingBoxConstraint, LinearEqualityConstraint, LorentzConeConstraint

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import robot_mpfc as rb  # noqa: E402

from drake_mpfc.ocp import qp as qp_module  # noqa: E402
from drake_mpfc.ocp.sqp import SQPOptions  # noqa: E402

SIGN_TOLERANCE = 1e-9
"""A fixed row's multiplier of the wrong sign beyond this is a row to release."""
FEASIBILITY_TOLERANCE = 1e-9
"""A row left out that the guess violates by more than this (relative) is a row to add."""


def _rows(prog, binding):
    """(evaluator, variable indices, A) of an inequality binding; A the identity for a box."""
    e = binding.evaluator()
    idx = np.asarray(prog.FindDecisionVariableIndices(binding.variables()))
    A = (sp.identity(idx.size, format="csr") if isinstance(e, BoundingBoxConstraint)
         else sp.csr_matrix(e.get_sparse_A()))
    return e, idx, A


def _cone_active(prog, binding, x) -> bool:
    e = binding.evaluator()
    v = e.A() @ x[np.asarray(prog.FindDecisionVariableIndices(binding.variables()))] + e.b()
    return bool(v[0] - np.linalg.norm(v[1:]) < 1e-6 * max(1.0, abs(v[0])))


def active_set(prog, result) -> list:
    """Per constraint binding of ``prog`` (its order): -1 / +1 per row at the lower / upper
    bound, 0 inactive; a bool for a cone; None for an equality."""
    x = result.get_x_val()
    out = []
    for b in prog.GetAllConstraints():
        e = b.evaluator()
        if isinstance(e, LinearEqualityConstraint):
            out.append(None)
        elif isinstance(e, LorentzConeConstraint):
            out.append(_cone_active(prog, b, x))
        else:
            e, idx, A = _rows(prog, b)
            v, lam = A @ x[idx], np.asarray(result.GetDualSolution(b))
            lo, up = e.lower_bound(), e.upper_bound()
            out.append(np.where(np.isfinite(lo) & (lam > np.maximum(v - lo, 0)), -1,
                                np.where(np.isfinite(up) & (-lam > np.maximum(up - v, 0)),
                                         1, 0)))
    return out


def solve_guess(prog, solver, options, guess):
    """(result, Drake's Solve wall time, why the guess fails or None) of ``prog`` on the
    active set ``guess``; the program is left as it was."""
    bindings = list(prog.GetAllConstraints())
    fixed_rows, fixed_meta, kept, cones_out = [], [], [], []
    for b, g in zip(bindings, guess):
        e = b.evaluator()
        if g is None:
            continue
        if isinstance(e, LorentzConeConstraint):
            if not g:
                cones_out.append(b)
            continue
        e, idx, A = _rows(prog, b)
        lo, up = e.lower_bound().copy(), e.upper_bound().copy()
        sel = np.flatnonzero(((g == -1) & np.isfinite(lo)) | ((g == 1) & np.isfinite(up)))
        if sel.size:
            fixed_rows.append((A[sel].tocoo(), idx, np.where(g[sel] == -1, lo[sel], up[sel])))
            fixed_meta.append(g[sel] == -1)
        kept.append((e, idx, A, lo, up))
        e.set_bounds(np.full(lo.size, -np.inf), np.full(up.size, np.inf))
    for b in cones_out:
        prog.RemoveConstraint(b)
    equality = None
    if fixed_rows:
        offsets = np.cumsum([0] + [r[2].size for r in fixed_rows])
        A_eq = sp.csc_matrix(
            (np.concatenate([a.data for a, _, _ in fixed_rows]),
             (np.concatenate([a.row + o for (a, _, _), o in zip(fixed_rows, offsets)]),
              np.concatenate([idx[a.col] for a, idx, _ in fixed_rows]))),
            shape=(offsets[-1], prog.num_vars()))
        equality = prog.AddLinearEqualityConstraint(
            A_eq, np.concatenate([r[2] for r in fixed_rows]), prog.decision_variables())
    try:
        t0 = time.perf_counter()
        result = solver.Solve(prog, None, options)
        wall = time.perf_counter() - t0
    finally:
        if equality is not None:
            prog.RemoveConstraint(equality)
        for b in cones_out:
            prog.AddConstraint(b)
        for e, _, _, lo, up in kept:
            e.set_bounds(lo, up)
    if not result.is_success():
        return result, wall, "Clarabel failed"
    x = result.get_x_val()
    if equality is not None:
        lam = np.asarray(result.GetDualSolution(equality))
        lower = np.concatenate(fixed_meta)
        if np.any(np.where(lower, lam < -SIGN_TOLERANCE, lam > SIGN_TOLERANCE)):
            return result, wall, "a fixed row's multiplier of the wrong sign"
    for e, idx, A, lo, up in kept:
        v = A @ x[idx]
        margin = FEASIBILITY_TOLERANCE * np.maximum(1.0, np.abs(np.where(np.isfinite(lo),
                                                                          lo, up)))
        if np.any(v < lo - margin) or np.any(v > up + margin):
            return result, wall, "a row left out violated"
    for b in cones_out:
        e = b.evaluator()
        v = e.A() @ x[np.asarray(prog.FindDecisionVariableIndices(b.variables()))] + e.b()
        if v[0] < np.linalg.norm(v[1:]) - FEASIBILITY_TOLERANCE:
            return result, wall, "the cone left out violated"
    return result, wall, None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rti", action="store_true",
                    help="the real-time iteration's QPs (sparse, every row)")
    ap.add_argument("--samples", type=int, default=700)
    args = ap.parse_args(argv)
    records, failures, misses, cone = [], {}, {}, []
    state = {"guess": None}
    solve = qp_module.QPSubproblem.solve

    def watched(qp, solver, options):
        t0 = time.perf_counter()
        result = solve(qp, solver, options)
        wall = time.perf_counter() - t0
        prog = qp.prog
        if state["guess"] is not None and result.is_success():
            g, g_wall, why = solve_guess(prog, solver, options, state["guess"])
            cone.append(any(a is True for a in state["guess"]))
            if why is None:
                records.append((wall, g_wall, g.get_solver_details().iterations,
                                result.get_solver_details().iterations,
                                np.abs(g.get_x_val() - result.get_x_val()).max(), cone[-1]))
            else:
                failures[why] = failures.get(why, 0) + 1
                if g.is_success():
                    misses.setdefault(why, []).append(
                        np.abs(g.get_x_val() - result.get_x_val()).max())
        state["guess"] = active_set(prog, result) if result.is_success() else None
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
