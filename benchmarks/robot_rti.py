"""Where a real-time iteration of the robot's MPFC spends its time, and what each lever gives.

The closed loop of benchmarks/robot_mpfc.py (N = 30, RK4, terminal region, δ = 5 ms)
with our `MPFC` as a real-time iteration, split into its preparation phase (the next
sample's QP set up at the shifted prediction after the input is applied) and its
feedback phase (the measurement put into the initial-state constraint, the QP solved).

1. Profile: every sample's controller call split by timers around its parts
   (linearisation: RK4 sensitivities, stage and terminal costs, violations; the QP's
   coefficient updates; Clarabel's Solve inside Drake, itself split into Clarabel's own
   solve time and the MathematicalProgram -> Clarabel conversion around it; the rest),
   plus cProfile's top functions. Where the ``clarabel`` Python package is importable
   (measurement only, not a dependency) the same QPs, exported from the program, are
   solved by it directly and its timers split setup (presolve, equilibration, KKT
   symbolic factorisation) from the interior-point iterations (KKT update, KKT solve).
2. Levers: variants of the controller run the same closed loop in lockstep (one sample
   of each in turn, so a loaded machine slows them alike): the unprepared RTI (linearised
   after the measurement, as before), the prepared one, the feedback QP's tolerance and
   other Clarabel settings, bound screening, condensing, and two levers of the
   linearisation undone one at a time (`LINEARISATION_LEVERS`). Reported: feedback
   median and p99, preparation median, the whole call, Clarabel's interior-point
   iterations, the largest input difference to the prepared RTI at 1e-9 relative to the
   input range, and the loop's θ-arrival time.
3. The converged SQP with its first QP prepared before the measurement and without,
   prepared with bound screening, and prepared under time limits of 2δ, δ and δ/2 for
   its feedback (`SQPOptions.time_limit`), in lockstep the same way.

The tables go into benchmarks/RESULTS.md between ``<!-- robot_rti:start -->`` and
``<!-- robot_rti:end -->``.

    python benchmarks/robot_rti.py [--duration 3.5] [--quick] [--no-write]
"""

from __future__ import annotations

import argparse
import cProfile
import datetime
import importlib.util
import io
import os
import pstats
import re
import time

import common
import numpy as np
import robot_mpfc as rb
import scipy.sparse as sp
from pydrake.solvers import BoundingBoxConstraint, LorentzConeConstraint

import drake_mpfc.ocp.sqp as sqp_module
from drake_mpfc.ocp.rti import RTI_QP_TOLERANCE, RealTimeIteration
from drake_mpfc.ocp.sqp import SQPOptions, _project_psd

START, END = common.markers("robot_rti")


class Timers:
    """Per-sample sums of wall times of wrapped callables."""

    def __init__(self):
        self.sample, self.samples = {}, []

    def wrap(self, owner, name, key=None, after=None):
        fn = getattr(owner, name)
        key = key or name

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            self.add(key, time.perf_counter() - t0)
            if after is not None:
                after(self, out)
            return out

        setattr(owner, name, timed)

    def add(self, key, dt):
        self.sample[key] = self.sample.get(key, 0.0) + dt

    def next_sample(self):
        self.samples.append(self.sample)
        self.sample = {}


def median_ms(samples, key):
    return 1e3 * float(np.median([s.get(key, 0.0) for s in samples]))


def instrument(ctrl, timers):
    """Timers around the parts of one sample (on this controller's objects only)."""
    solver, qp = ctrl.solver, ctrl.solver.qp
    sens = sqp_module.rk4_with_sensitivities

    def rk4_sens(*args, **kwargs):  # the module's name, as _linearize calls it
        t0 = time.perf_counter()
        out = sens(*args, **kwargs)
        timers.add("rk4 sensitivities", time.perf_counter() - t0)
        return out

    sqp_module.rk4_with_sensitivities = rk4_sens

    def clarabel_details(t, result):
        t.add("clarabel own solve time", result.get_solver_details().solve_time)
        t.add("ipm iterations", result.get_solver_details().iterations)

    for key, name in (("stage costs", "_stage"), ("terminal cost", "_terminal_value"),
                      ("violations", "_violations"), ("finish", "_finish"),
                      ("linearize (all)", "_linearize")):
        timers.wrap(solver, name, key)
    timers.wrap(qp, "set_costs", "set_costs (UpdateCoefficients)")
    timers.wrap(qp, "set_constraints", "set_constraints (UpdateCoefficients, set_bounds)")
    timers.wrap(qp, "set_initial_state", "set_initial_state")
    timers.wrap(qp, "solve", "Clarabel Solve in Drake", after=clarabel_details)
    timers.wrap(qp, "step", "read solution")
    timers.wrap(ctrl._rti, "prepare", "preparation (all)")
    timers.wrap(ctrl._rti, "feedback", "feedback (all)")
    timers.wrap(ctrl, "_predicted_state", "predicted state")
    return lambda: setattr(sqp_module, "rk4_with_sensitivities", sens)


def export_qp(prog):
    """(P upper, q, A, b, cone sizes) of the program in Clarabel's form A x + s = b."""
    n = prog.num_vars()
    rows, cols, vals, q = [], [], [], np.zeros(n)
    for c in prog.GetAllCosts():
        idx = prog.FindDecisionVariableIndices(c.variables())
        e = c.evaluator()
        if hasattr(e, "Q"):
            Q = sp.coo_matrix(e.Q())
            rows.append(np.asarray(idx)[Q.row])
            cols.append(np.asarray(idx)[Q.col])
            vals.append(Q.data)
            q[idx] += e.b()
        else:
            q[idx] += e.a()
    P = sp.triu(sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                      np.concatenate(cols))), (n, n))).tocsc()
    eq, ineq, cones = [], [], []

    def embed(A, idx):
        A = sp.coo_matrix(A)
        return sp.csr_matrix((A.data, (A.row, np.asarray(idx)[A.col])), (A.shape[0], n))

    for c in prog.GetAllConstraints():
        idx = prog.FindDecisionVariableIndices(c.variables())
        e = c.evaluator()
        if isinstance(e, LorentzConeConstraint):
            cones.append((-embed(e.A(), idx), e.b()))
            continue
        A = embed(sp.identity(len(idx)) if isinstance(e, BoundingBoxConstraint)
                  else e.get_sparse_A(), idx)
        lo, up = e.lower_bound(), e.upper_bound()
        same = lo == up
        if same.any():
            eq.append((A[same], up[same]))
        for sign, bound in ((1.0, up), (-1.0, lo)):
            keep = np.isfinite(bound) & ~same
            if keep.any():
                ineq.append((sign * A[keep], sign * bound[keep]))
    blocks = eq + ineq + cones
    A = sp.vstack([a for a, _ in blocks]).tocsc()
    b = np.concatenate([v for _, v in blocks])
    return P, q, A, b, (sum(v.size for _, v in eq), sum(v.size for _, v in ineq),
                        [v.size for _, v in cones])


def direct_clarabel(rp, tol, steps):
    """Each QP of a short loop solved again by Drake and, right after, exported and solved
    by the ``clarabel`` package directly, whose timers split it; medians per QP [ms]
    (None without the package)."""
    if importlib.util.find_spec("clarabel") is None:
        return None
    import clarabel

    ctrl = make_controller(rp, rti_tol=tol)
    qp = ctrl.solver.qp
    keys = ("presolve", "equilibration", "kktinit", "default start", "kkt update",
            "kkt solve", "IP iteration", "setup", "solve")
    out = {k: [] for k in keys + ("wall", "iterations", "drake", "drake own",
                                  "drake iterations")}
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        setattr(settings, key, tol)
    for key, value in sqp_module.CLARABEL_DEFAULTS.items():
        setattr(settings, key, value)
    original, shapes = qp.solve, {}

    def solve(clarabel_solver, options):
        result = original(clarabel_solver, options)
        t0 = time.perf_counter()
        again = original(clarabel_solver, options)
        out["drake"].append(time.perf_counter() - t0)
        out["drake own"].append(again.get_solver_details().solve_time)
        out["drake iterations"].append(again.get_solver_details().iterations)
        P, q, A, b, (neq, nin, soc) = export_qp(qp.prog)
        shapes.update(n=P.shape[0], m=A.shape[0], nnzA=A.nnz, nnzP=P.nnz)
        cones = [clarabel.ZeroConeT(neq), clarabel.NonnegativeConeT(nin)] + [
            clarabel.SecondOrderConeT(k) for k in soc]
        t0 = time.perf_counter()
        direct = clarabel.DefaultSolver(P, q, A, b, cones, settings)
        solution = direct.solve()
        out["wall"].append(time.perf_counter() - t0)
        out["iterations"].append(solution.iterations)
        text = _captured_stdout(direct.print_timers)
        scale = {"s": 1.0, "ms": 1e-3, "µs": 1e-6, "ns": 1e-9}
        for key in keys:
            m = re.search(rf"^\s*{re.escape(key)} : ([0-9.]+)(ms|µs|s|ns)", text, re.M)
            out[key].append(float(m.group(1)) * scale[m.group(2)] if m else np.nan)
        return result

    qp.solve = solve
    run = Run("direct", ctrl, rp)
    for _ in range(steps):
        run.step()
    per = {k: 1e3 * float(np.median(v[1:])) for k, v in out.items()}
    for k in ("iterations", "drake iterations"):
        per[k] = float(np.median(out[k][1:]))
    return per | shapes | {"version": clarabel.__version__, "qps": len(out["wall"]) - 1,
                           "samples": steps}


def _captured_stdout(fn) -> str:
    """What ``fn`` writes to the process's standard output (Rust prints there)."""
    import tempfile

    with tempfile.TemporaryFile(mode="w+b") as tmp:
        saved = os.dup(1)
        try:
            os.dup2(tmp.fileno(), 1)
            fn()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        tmp.seek(0)
        return tmp.read().decode("utf-8", "replace")


def make_controller(rp, rti_tol=None, qp_options=None, prepared=True, sqp=None, without=()):
    ctrl = rp.controller(SQPOptions(max_iterations=1, **(sqp or {})), rb.PERIOD)
    # (the MPFC's default feedback tolerance is RTI_QP_TOLERANCE; a variant names its own)
    ctrl._rti = RealTimeIteration(ctrl.solver, qp_tolerance=rti_tol or 1e-9,
                                  qp_options=qp_options)
    if not prepared:
        ctrl._rti = None  # one SQP iteration after the measurement, as before the split
    for lever in without:  # a linearisation lever undone (`LINEARISATION_LEVERS`)
        LINEARISATION_LEVERS[lever](ctrl.solver)
    return ctrl


def _terminal_row_alone(solver):
    cost = solver.ocp.stage_cost
    cost.terminal_input = cost.terminal_row = None


LINEARISATION_LEVERS = {
    "terminal row": _terminal_row_alone,
    "eigh on all": lambda solver: setattr(
        solver, "_project_nodes", lambda H, floor=0.0: _project_psd(H, floor)),
}
"""How to undo each lever of the linearisation: the terminal error evaluated in the
stage's call (`ResidualCost.terminal_input`), eigh on every node block while the last
linearisation clipped them all (`_NodeProjection`)."""


class Run:
    """One controller's closed loop, stepped one sample at a time."""

    def __init__(self, name, ctrl, rp):
        self.name, self.ctrl = name, ctrl
        self.loop = rb.Loop(name, ctrl.ocp.dynamics, np.r_[rp.x0, rp.z0], 0)
        self.previous, self.k = None, 0
        self.call, self.feedback, self.prep, self.ipm, self.u = [], [], [], [], []
        self.clarabel = []  # Clarabel's Solves (inside Drake) per sample
        self.fallbacks, self.dead = 0, False
        self.limited = 0  # samples whose SQP stopped at its time limit

    def step(self):
        t0 = time.perf_counter()
        d = self.ctrl.solve(self.loop.xa[:4], self.loop.xa[4:], self.k * rb.PERIOD,
                            self.previous)
        self.call.append(time.perf_counter() - t0)
        self.feedback.append(d.status.solve_time)
        self.prep.append(d.status.preparation_time)
        self.ipm.append(d.solution.qp_iterations if d.solution is not None else np.nan)
        self.clarabel.append(d.solution.qp_time if d.solution is not None else np.nan)
        self.fallbacks += d.status.fallback
        self.limited += d.status.time_limited
        ua = np.r_[d.u, d.v]
        self.u.append(ua)
        self.loop.advance(self.k, ua, 0.0, d.status.iterations, not d.status.fallback)
        self.previous, self.k = d, self.k + 1

    def stats(self, reference, span):
        ms = lambda v: 1e3 * np.asarray(v[1:])  # noqa: E731 - the first sample apart
        fb, call = ms(self.feedback), ms(self.call)
        n = min(len(self.u), len(reference.u))
        du = (np.abs(np.array(self.u[:n]) - np.array(reference.u[:n])) / span).max()
        return dict(name=self.name, feedback=float(np.median(fb)),
                    feedback_p99=float(np.percentile(fb, 99)),
                    prep=float(np.median(ms(self.prep))), call=float(np.median(call)),
                    call_p99=float(np.percentile(call, 99)),
                    ipm=float(np.nanmean(self.ipm[1:])), du=float(du),
                    clarabel=float(np.nanmedian(ms(self.clarabel))),
                    theta=self.loop.theta_reached, fallbacks=self.fallbacks,
                    dead=self.dead, limited=self.limited)


PLAIN = dict(bound_screening=0.0)  # every row handed to Clarabel, no condensing
LEVERS = (
    ("RTI, unprepared (one SQP iteration after the measurement), every row",
     dict(prepared=False, sqp=PLAIN)),
    ("prepared RTI, feedback QP tol 1e-9 (as the SQP), every row", dict(sqp=PLAIN)),
    ("prepared, tol 1e-6, every row", dict(rti_tol=1e-6, sqp=PLAIN)),
    ("prepared, tol 1e-6, Clarabel's refinement tolerances (1e-13, 1e-12), every row",
     dict(rti_tol=1e-6, sqp=PLAIN, qp_options={"iterative_refinement_reltol": 1e-13,
                                               "iterative_refinement_abstol": 1e-12})),
    ("prepared, tol 1e-6, equilibrate_enable off, every row",
     dict(rti_tol=1e-6, sqp=PLAIN, qp_options={"equilibrate_enable": 0})),
    ("prepared, tol 1e-6, bound screening (the default)", dict(rti_tol=1e-6)),
    *((f"prepared, tol 1e-6, bound screening, condensing {m}",
       dict(rti_tol=1e-6, sqp=dict(condensing=m))) for m in (2, 3, 4, 6)),
    ("prepared, tol 1e-6, condensing 3, every row",
     dict(rti_tol=1e-6, sqp=dict(PLAIN, condensing=3))),
    # Feasibility converges first (residuals ~1e-11 by the 9th of 12 iterations): the
    # duality gap decides when Clarabel stops.
    ("prepared, tol_feas 1e-6, gap tolerances 1e-4, bound screening, condensing 3",
     dict(rti_tol=1e-6, sqp=dict(condensing=3),
          qp_options={"tol_gap_abs": 1e-4, "tol_gap_rel": 1e-4})),
    ("prepared, tol 1e-6, bound screening, condensing 3, active-set warm start",
     dict(rti_tol=1e-6, sqp=dict(condensing=3, active_set=True))),
    ("prepared, tol 1e-6, bound screening, condensing 3, terminal error in a call of its "
     "own", dict(rti_tol=1e-6, sqp=dict(condensing=3), without=("terminal row",))),
    ("prepared, tol 1e-6, bound screening, condensing 3, eigenvalues first at every "
     "linearisation", dict(rti_tol=1e-6, sqp=dict(condensing=3), without=("eigh on all",))),
)
"""Drake's Clarabel takes no ``direct_solve_method`` (QDLDL only) and wants integers for
its boolean settings."""


def profile(rp, steps, tol):
    ctrl = make_controller(rp, rti_tol=tol)
    timers = Timers()
    restore = instrument(ctrl, timers)
    run = Run("profile", ctrl, rp)
    prof = cProfile.Profile()
    try:
        for k in range(steps):
            if k == 1:
                prof.enable()
            t0 = time.perf_counter()
            run.step()
            timers.add("controller call", time.perf_counter() - t0)
            timers.next_sample()
        prof.disable()
    finally:
        restore()
    stream = io.StringIO()
    pstats.Stats(prof, stream=stream).sort_stats("tottime").print_stats(12)
    return timers.samples[1:], run, stream.getvalue()


SQP_TOLERANCE = 1e-8  # robot_mpfc.py's: the one that keeps the Ipopt agreement
SQP_VARIANTS = (("SQP, prepared (the default)", True, {}),
                ("SQP, unprepared (every QP after the measurement)", False, {}),
                ("SQP, prepared, bound screening 3 (an SQP's default keeps every row)",
                 True, {"bound_screening": 3.0}),
                ("SQP, prepared, active-set warm start", True, {"active_set": True}),
                ("SQP, prepared, active-set warm start, bound screening 3", True,
                 {"active_set": True, "bound_screening": 3.0}),
                *((f"SQP, prepared, time limit {name}", True, {"time_limit": budget})
                  for name, budget in (("2δ", 2 * rb.PERIOD), ("δ", rb.PERIOD),
                                       ("δ/2", rb.PERIOD / 2))))


def sqp_runs(rp, steps):
    """The converged SQP variants of `SQP_VARIANTS` in lockstep."""
    runs = []
    for name, prepared, options in SQP_VARIANTS:
        ctrl = rp.controller(SQPOptions(max_iterations=200, tolerance=SQP_TOLERANCE,
                                        **options), rb.PERIOD, prepare=prepared)
        runs.append(Run(name, ctrl, rp))
    return lockstep(runs, steps)


def lever_runs(rp, steps, names):
    runs = [Run(name, make_controller(rp, **kw), rp) for name, kw in LEVERS if name in names]
    return lockstep(runs, steps)


def lockstep(runs, steps):
    """Step the runs one sample each in turn."""
    for _ in range(steps):
        for r in runs:
            if not r.dead:  # a variant whose loop left the path's domain stops there
                try:
                    r.step()
                except ValueError:
                    r.dead, r.fallbacks = True, r.fallbacks + 1
    return runs


def markdown(args, info, samples, run, top, direct, lever_stats, sqp_stats):
    med = lambda key: median_ms(samples, key)  # noqa: E731
    call = med("controller call")
    lin = med("linearize (all)")
    prep, fb = med("preparation (all)"), med("feedback (all)")
    solve, own = med("Clarabel Solve in Drake"), med("clarabel own solve time")
    parts_lin = ["rk4 sensitivities", "stage costs", "terminal cost",
                 "set_costs (UpdateCoefficients)",
                 "set_constraints (UpdateCoefficients, set_bounds)", "violations"]
    rows = [("preparation (next sample, after the input is applied)", prep, "")]
    rows += [(f"  {k}", med(k), "") for k in parts_lin]
    rest_lin = lin - sum(med(k) for k in parts_lin)
    rows += [("  linearisation's other Python (residual Jacobians' assembly, scaling)",
              rest_lin, ""),
             ("feedback (what a measurement waits for)", fb, ""),
             ("  set_initial_state (UpdateCoefficients of dx_0)", med("set_initial_state"), ""),
             ("  Clarabel Solve inside Drake", solve, ""),
             ("    Clarabel's own solve time (setup + interior point)", own, ""),
             ("    MathematicalProgram -> Clarabel data and back", solve - own, ""),
             ("  read solution", med("read solution"), ""),
             ("  finish (solution record, soft violation)", med("finish"), ""),
             ("  other feedback Python (step, stationarity)",
              fb - solve - med("read solution") - med("finish") - med("set_initial_state"), ""),
             ("controller rest (measurement checks, shift, grid, Decision)",
              call - fb - prep, ""),
             ("  of which the predicted state (RK4 over δ)", med("predicted state"), ""),
             ("whole controller call", call, "")]
    ipm = float(np.median([s.get("ipm iterations", 0) for s in samples]))
    lines = [
        START,
        "## Robot MPFC real-time iteration: where the time goes, and the levers",
        "",
        f"Run {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"`python benchmarks/robot_rti.py --duration {args.duration}"
        f"{' --quick' if args.quick else ''}`. {common.machine_line(info)}; "
        f"1-minute load average {info['load_start']:.1f} at the start, "
        f"{os.getloadavg()[0]:.1f} at the end"
        + (": other processes shared the CPUs, absolute times are those of a loaded "
           "machine; compare within a table." if max(info["load_start"],
                                                     os.getloadavg()[0]) > 1.5 else "."),
        "",
        f"The closed loop of `robot_mpfc.py` (N = 30, RK4, terminal region, δ = 5 ms) over "
        f"{args.duration} s with the prepared RTI (feedback QP tolerance {args.tolerance:g}); "
        "median per sample over samples 2.. of the wall time of each part (timers around "
        f"the calls). Clarabel's interior-point iterations per QP: median {ipm:.0f}.",
        "",
        "| part | median per sample [ms] | share of the call |",
        "|---|---|---|",
    ]
    for name, value, _ in rows:
        lines.append(f"| {name} | {value:.3f} | {100 * value / call:.0f} % |")
    if direct is not None:
        lines += [
            "",
            f"Clarabel inside Drake against the `clarabel` {direct['version']} Python package "
            f"(measurement only): the {direct['qps']} QPs of a {direct['samples']}-sample "
            "loop (the first sample's converged SQP included), each solved once more by "
            "Drake and right after exported from the program "
            f"(n = {direct['n']} variables, m = {direct['m']} rows, nnz(A) = "
            f"{direct['nnzA']}, nnz(P) = {direct['nnzP']}) and solved directly with the same "
            "settings; medians per QP, the direct solve split by Clarabel's own timers:",
            "",
            "| Clarabel part | [ms] |",
            "|---|---|",
            f"| Drake: Solve, wall | {direct['drake']:.3f} |",
            f"| Drake: Clarabel's own solve time | {direct['drake own']:.3f} |",
            f"| Drake: interior-point iterations | {direct['drake iterations']:.0f} |",
        ]
        for key, label in (("presolve", "setup: presolve"),
                           ("equilibration", "setup: equilibration"),
                           ("kktinit", "setup: KKT init (ordering, symbolic factorisation)"),
                           ("default start", "solve: initial point"),
                           ("kkt update", "solve: KKT numeric factorisations"),
                           ("kkt solve", "solve: KKT solves (with refinement)"),
                           ("IP iteration", "solve: all interior-point iterations"),
                           ("wall", "direct: wall time of the Python call (setup + solve)")):
            lines.append(f"| direct: {label} | {direct[key]:.3f} |"
                         if not label.startswith("direct") else f"| {label} | {direct[key]:.3f} |")
        lines.append(f"| direct: interior-point iterations | {direct['iterations']:.0f} |")
    lines += ["", "cProfile of the same loop, top functions by own time:", "", "```"]
    lines += [ln for ln in top.strip().splitlines() if ln.strip()][-14:]
    lines += ["```", ""]
    lines += [
        "Levers: each variant runs the same closed loop, all in lockstep (one sample of "
        "each in turn). Feedback: the time a measurement waits (the unprepared RTI: its "
        "whole solve); call: the whole controller call (feedback, the next sample's "
        "preparation and the controller's bookkeeping); |Δu|: largest input difference to "
        "the prepared RTI at 1e-9 over the loop, relative to the input range; "
        "ratio: feedback median against the unprepared RTI's. The last two rows undo a "
        "lever of the linearisation each (the preparation's column): the terminal "
        "error evaluated in the stage's batched call, and eigh on every node block while "
        "the last linearisation clipped them all (the robot's: all 30).",
        "",
        "| variant | feedback median [ms] | feedback p99 [ms] | ratio | preparation median "
        "[ms] | call median [ms] | call p99 [ms] | IPM iterations per QP | max |Δu| "
        "(relative) | θ > -0.01 at [s] | failed samples |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    base = lever_stats[0]["feedback"]
    for s in lever_stats:
        lines.append(
            f"| {s['name']} | {s['feedback']:.2f} | {s['feedback_p99']:.2f} "
            f"| {s['feedback'] / base:.2f} | {s['prep']:.2f} | {s['call']:.2f} "
            f"| {s['call_p99']:.2f} | {s['ipm']:.2f} | {s['du']:.1e} "
            f"| {rb._fmt(s['theta'], 3)} | {s['fallbacks']}"
            f"{' (loop left the path domain)' if s['dead'] else ''} |")
    lines += ["", f"The full SQP (relative stationarity {SQP_TOLERANCE:g}, as in robot_mpfc.py) "
              "with its first QP prepared before the measurement and without, prepared "
              "with bound screening, with the active-set warm start (`SQPOptions.active_set`"
              ") and with both, and prepared with a wall-time budget for its feedback "
              "(`SQPOptions.time_limit`: no iteration is started that the time spent plus "
              "the longest one so far would take past it; the first always runs), in "
              "lockstep over the same closed loop; |Δu| against the prepared one; Clarabel: "
              "its Solves (inside Drake) per sample; time-limited: samples stopped by the "
              "budget:", "",
              "| variant | feedback median [ms] | feedback p99 [ms] | preparation median [ms] "
              "| call median [ms] | Clarabel median [ms] | QPs per sample "
              "| IPM iterations per sample | max |Δu| (relative) | time-limited samples "
              "| θ > -0.01 at [s] | failed samples |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in sqp_stats:
        lines.append(f"| {s['name']} | {s['feedback']:.2f} | {s['feedback_p99']:.2f} "
                     f"| {s['prep']:.2f} | {s['call']:.2f} | {s['clarabel']:.2f} "
                     f"| {s['qps']:.2f} | {s['ipm']:.1f} | {s['du']:.1e} | {s['limited']} "
                     f"| {rb._fmt(s['theta'], 3)} | {s['fallbacks']} |")
    lines += ["", END]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=3.5, help="closed-loop time [s]")
    ap.add_argument("--quick", action="store_true", help="a short run (0.25 s)")
    ap.add_argument("--tolerance", type=float, default=None,
                    help="feedback QP tolerance of the profiled RTI (default: the MPFC's)")
    ap.add_argument("--levers", default="all",
                    help="comma-separated indices into the lever list, or 'all'")
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    args = ap.parse_args(argv)
    if args.quick:
        args.duration = min(args.duration, 0.25)
    steps = int(round(args.duration / rb.PERIOD))
    info = common.machine() | {"load_start": os.getloadavg()[0]}
    rp = rb.load_peer().robot_problem()
    if args.tolerance is None:
        args.tolerance = RTI_QP_TOLERANCE
    samples, run, top = profile(rp, steps, args.tolerance)
    direct = direct_clarabel(rp, args.tolerance, min(steps, 40))
    names = [name for name, _ in LEVERS]
    if args.levers != "all":
        names = [names[int(i)] for i in args.levers.split(",")]
    runs = lever_runs(rp, steps, names)
    reference = next(r for r in runs if r.name == LEVERS[1][0]) if LEVERS[1][0] in names \
        else runs[0]
    box = runs[0].ctrl.ocp.input_bounds
    span = box.upper - box.lower
    stats = [r.stats(reference, span) for r in runs]
    sqp = sqp_runs(rp, steps)
    sqp_stats = [r.stats(sqp[0], span) | {"qps": float(np.mean(r.loop.iterations[1:]))}
                 for r in sqp]
    text = markdown(args, info, samples, run, top, direct, stats, sqp_stats)
    print(text)
    if not args.no_write:
        common.write_section("robot_rti", text)


if __name__ == "__main__":
    main()
