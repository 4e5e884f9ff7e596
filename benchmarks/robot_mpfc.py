"""Compute times of the robot's output MPFC (Section 5.2.2, (5.19)) in closed loop.

Three controllers run the same closed loop from the thesis's initial state
x(0) = (-5.86, 2.43, 0, 0), z(0) = (-5.3, 0) (angles on the path's 2π-branch,
docs/thesis_examples.md erratum ER9) with δ = 5 ms on the OCP grid N = 30, T_p = 0.75 s (h = 25 ms):

- ``sqp``: our `MPFC`, SQP with Clarabel iterated to convergence each sample, its first
  QP prepared before the measurement (and once unprepared, every QP after it, and once
  with a time limit of 2δ for its feedback, `SQPOptions.time_limit`);
- ``rti``: our `MPFC` as a real-time iteration (one SQP iteration per sample; the
  first sample still converges);
- ``ipopt``: the CasADi + Ipopt peer (benchmarks/peers/robot_ipopt.py), warm-started by
  the previous solution shifted by δ (states interpolated, inputs held), once with
  primal values only and once with Ipopt's ``warm_start_init_point`` (multipliers too).

All three use the MPFC's OCP grid fixed in time (nodes at multiples of h, the first
interval ending at the next one).

The plant is the augmented model (5.21) + θ'' = v integrated by RK4 with 5 substeps
per sample. Reported: per-sample compute time (median, p99, max; the first sample
apart), iterations, the time θ first exceeds -0.01, for our SQP the split between
Clarabel's Solve and the rest (and Clarabel's time per sample against the peer's over 15,
the bound a 15-fold speed-up sets), and the per-iteration time for N = 15, 30, 60, 120, 240
(T_p fixed). The numbers go into benchmarks/RESULTS.md between the markers
``<!-- robot_mpfc:start -->`` and ``<!-- robot_mpfc:end -->``; other sections are kept.
benchmarks/figures/robot_compute_times.png plots each sample's wait for its input.

    python benchmarks/robot_mpfc.py [--duration 3.5] [--quick]
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import common
import numpy as np

from drake_mpfc.controllers.base import shift_prediction
from drake_mpfc.ocp.shooting import rk4
from drake_mpfc.ocp.sqp import SQPOptions

HERE = Path(__file__).resolve().parent
START, END = common.markers("robot_mpfc")
PERIOD = 0.005
PLANT_SUBSTEPS = 5
THETA_END = -0.01
SQP, PEER = "our SQP (Clarabel)", "Ipopt, primal shift"


def load_peer():
    spec = importlib.util.spec_from_file_location("robot_ipopt_peer",
                                                  HERE / "peers" / "robot_ipopt.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(module)
    return module


class Loop:
    """Closed-loop bookkeeping shared by the controllers."""

    def __init__(self, name, dynamics, xa0, steps):
        self.name, self.dynamics, self.xa, self.steps = name, dynamics, xa0.copy(), steps
        self.times, self.iterations, self.failures = [], [], 0
        self.feedback, self.preparation = [], []  # our controllers' two phases
        self.qp_time = self.sqp_time = 0.0
        self.qp_times = []  # Clarabel Solve (inside Drake) per sample, our controllers
        self.theta_reached = None
        self.time_limited = 0  # our SQP's samples stopped by its time limit

    def advance(self, k, ua, elapsed, iterations, ok):
        self.times.append(elapsed)
        self.iterations.append(iterations)
        self.failures += not ok
        self.xa = rk4(self.dynamics, self.xa, ua, PERIOD, PLANT_SUBSTEPS)
        if self.theta_reached is None and self.xa[4] > THETA_END:
            self.theta_reached = (k + 1) * PERIOD

    def summary(self):
        t = np.array(self.times[1:]) * 1e3
        return dict(name=self.name, samples=len(self.times), first=self.times[0] * 1e3,
                    median=float(np.median(t)), p99=float(np.percentile(t, 99)),
                    max=float(t.max()), mean_iterations=float(np.mean(self.iterations[1:])),
                    failures=self.failures, theta_reached=self.theta_reached,
                    clarabel_share=(self.qp_time / self.sqp_time if self.sqp_time else None),
                    feedback=(float(np.median(1e3 * np.array(self.feedback[1:])))
                              if self.feedback else None),
                    feedback_p99=(float(np.percentile(1e3 * np.array(self.feedback[1:]), 99))
                                  if self.feedback else None),
                    preparation=(float(np.median(1e3 * np.array(self.preparation[1:])))
                                 if self.feedback else None),
                    clarabel=(float(np.nanmedian(1e3 * np.array(self.qp_times[1:])))
                              if self.qp_times else None),
                    theta_final=float(self.xa[4]), time_limited=self.time_limited)


def run_ours(name, rp, options, steps, prepare=True):
    """Our `MPFC`'s closed loop as a generator: first its `Loop`, then one sample a step."""
    ctrl = rp.controller(options, PERIOD, prepare=prepare)
    x, z = rp.x0.copy(), rp.z0.copy()
    loop = Loop(name, ctrl.ocp.dynamics, np.r_[x, z], steps)
    yield loop
    previous = None
    for k in range(steps):
        t0 = time.perf_counter()
        d = ctrl.solve(loop.xa[:4], loop.xa[4:], k * PERIOD, previous)
        elapsed = time.perf_counter() - t0
        loop.feedback.append(d.status.solve_time)
        loop.preparation.append(d.status.preparation_time)
        loop.time_limited += d.status.time_limited
        if d.solution is not None:
            loop.qp_time += d.solution.qp_time
            loop.sqp_time += d.solution.solve_time
        loop.qp_times.append(d.solution.qp_time if d.solution is not None else np.nan)
        loop.advance(k, np.r_[d.u, d.v], elapsed, d.status.iterations, not d.status.fallback)
        previous = d
        yield


def lockstep(runs, steps):
    """The closed loops of the generators ``runs`` one sample each in turn, the order
    rotated every sample: a machine whose speed drifts slows them alike."""
    loops = [next(r) for r in runs]
    for k in range(steps):
        for r in common.turn_order(runs, k):
            next(r)
    return loops


FIGURE = Path(__file__).resolve().parent / "figures" / "robot_compute_times.png"
PLOTTED = (SQP, "our SQP, time limit 2δ", "our RTI, condensing 3", PEER,
           "Ipopt, primal + dual warm start")


def plot_waits(loops, path: Path) -> Path:
    """Per sample, the time the measurement waits for its input (our controllers: the
    feedback; Ipopt: its whole solve) against δ/2, δ and 2δ, log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    for lp in loops:
        if lp.name not in PLOTTED:
            continue
        wait = 1e3 * np.asarray(lp.feedback if lp.feedback else lp.times)[1:]
        t = PERIOD * np.arange(1, wait.size + 1)
        ax.plot(t, wait, lw=0.8, label=f"{lp.name} (median {np.median(wait):.1f} ms)")
    for level, name in ((PERIOD / 2, "δ/2"), (PERIOD, "δ"), (2 * PERIOD, "2δ")):
        ax.axhline(1e3 * level, color="k", lw=0.6, ls=":")
        ax.annotate(name, (0, 1e3 * level), xytext=(2, 2), textcoords="offset points",
                    fontsize=8)
    ax.set(yscale="log", xlabel="t [s]", ylabel="time the measurement waits [ms]",
           title="Robot output MPFC (N = 30, δ = 5 ms), one closed loop each, samples 2..")
    ax.legend(fontsize=8, loc="upper right")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_ipopt(name, rp, peer_module, steps, tol, dual_warm_start):
    """The peer's closed loop as a generator, as `run_ours`."""
    ctrl = rp.controller(SQPOptions(), PERIOD)  # only for the branch shift and the rollout
    r = rp.region
    peer = peer_module.RobotIpoptMPFC(r.P_xi, r.c, r.A_z, r.b_z, params=rp.params,
                                      horizon=rp.problem.horizon,
                                      intervals=rp.problem.intervals, tol=tol,
                                      warm_start_init_point=dual_warm_start)
    offset = ctrl.branch_offset(rp.x0, rp.z0)
    loop = Loop(name, ctrl.ocp.dynamics, np.r_[rp.x0, rp.z0], steps)
    yield loop
    x_pred = u_pred = grid = None
    for k in range(steps):
        t0 = time.perf_counter()
        xa = np.r_[loop.xa[:4] + offset, loop.xa[4:]]
        h, new_grid = ctrl.grid(k * PERIOD, 0.0)  # the same grid, fixed in time, as ours
        if x_pred is None:
            xg, ug = ctrl._cold_start(xa, h)
        else:
            xg, ug = shift_prediction(x_pred, u_pred, grid, PERIOD + new_grid, ctrl.ocp.step,
                                      ctrl.ocp.dynamics, ctrl.ocp.substeps,
                                      ctrl.ocp.state_bounds)
            xg[0] = xa
        d = peer.solve(xa, xg, ug, steps=h)
        grid = new_grid
        if d["success"]:
            x_pred, u_pred = d["x"], d["u"]
        else:  # the shifted previous prediction (or the rollout) as the fallback
            x_pred, u_pred = xg, ug
        elapsed = time.perf_counter() - t0
        loop.advance(k, u_pred[0], elapsed, d["iterations"], d["success"])
        yield


def scaling(peer_module, region, intervals, repeats, sqp_options, tol):
    """Per-iteration time of the first (cold-started) solve for several N."""
    rows = []
    for N in intervals:
        rp = peer_module.robot_problem(N, region=region)
        ctrl = rp.controller(sqp_options, PERIOD)
        xa0 = np.r_[rp.x0 + ctrl.branch_offset(rp.x0, rp.z0), rp.z0]
        xg, ug = ctrl._cold_start(xa0)
        peer = peer_module.RobotIpoptMPFC(region.P_xi, region.c, region.A_z, region.b_z,
                                          params=rp.params, intervals=N, tol=tol)
        ours, theirs = [], []
        for _ in range(repeats):
            s = ctrl.solver.solve(xa0, xg, ug)
            ours.append((s.solve_time, s.qp_time, s.iterations, s.objective, s.success,
                         s.qp_iterations))
            d = peer.solve(xa0, xg, ug)
            theirs.append((d["solve_time"], d["iterations"], d["objective"],
                           d["success"]))
        o, t = np.array(ours), np.array(theirs)
        it = o[0, 2]
        rows.append(dict(N=N, sqp_iterations=int(it), sqp_ms=1e3 * np.median(o[:, 0]) / it,
                         qp_ms=1e3 * np.median(o[:, 1]) / it,
                         rest_ms=1e3 * np.median(o[:, 0] - o[:, 1]) / it,
                         ipm_per_it=o[0, 5] / it, ipm_ms=1e3 * np.median(o[:, 1]) / o[0, 5],
                         sqp_objective=o[0, 3], sqp_success=bool(o[0, 4]),
                         ipopt_iterations=int(t[0, 1]), ipopt_ms=1e3 * np.median(t[:, 0]) / t[0, 1],
                         ipopt_objective=t[0, 2], ipopt_success=bool(t[0, 3])))
    return rows


def _fmt(v, digits=1):
    return "null" if v is None else f"{v:.{digits}f}"


def markdown(info, args, loops, rows, sqp_tol, ipopt_tol):
    summaries = [lp.summary() for lp in loops]
    m = info
    lines = [
        START,
        "## Robot output MPFC (5.19), Section 5.2.2: compute times",
        "",
        f"Run {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"`python benchmarks/robot_mpfc.py --duration {args.duration}"
        f"{' --quick' if args.quick else ''}`.",
        f"Machine: {m['nproc']} CPUs available ({m['cpu']}), Python {m['python']}, "
        f"drake {m['drake']}, casadi {m['casadi']} (Ipopt with MUMPS), numpy {m['numpy']}. "
        f"1-minute load average {m['load_start']:.1f} at the start, {m['load']:.1f} at the end"
        + (": other processes shared the CPUs, the times are those of a loaded machine."
           if max(m["load_start"], m["load"]) > 1.5 else "."),
        "",
        f"Closed loop over {args.duration} s (δ = 5 ms, {loops[0].steps} samples) from "
        "x(0) = (-5.86, 2.43 - 2π, 0, 0), z(0) = (-5.3, 0); N = 30, T_p = 0.75 s, one RK4 "
        f"step per interval; plant: the augmented model, RK4 with {PLANT_SUBSTEPS} substeps "
        f"per sample. Our SQP: relative stationarity {sqp_tol:g}, at most 200 iterations; "
        f"Ipopt: tol = constr_viol_tol = {ipopt_tol:g}, exact Hessian. Both on the OCP grid "
        "fixed in time (nodes at multiples of h = 25 ms, the first interval ending at the "
        "next one), warm-started by the previous solution shifted by δ onto it; our RTI "
        "takes the full step. The closed loops run in lockstep (one sample of each in "
        "turn, the order rotated every sample), so a machine whose speed drifts slows "
        "them alike. Compute time is the wall time of the whole "
        "controller call per sample; statistics over samples 2.., the first sample (a "
        "cold start from the rollout under (ũ, 0)) apart; Ipopt's first sample includes "
        "Opti's construction of the solver.",
        "",
        "| controller | median [ms] | p99 [ms] | max [ms] | first sample [ms] "
        "| mean iterations | failed samples | θ > -0.01 at [s] | θ at the end |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        lines.append(f"| {s['name']} | {s['median']:.1f} | {s['p99']:.1f} | {s['max']:.1f} "
                     f"| {s['first']:.0f} | {s['mean_iterations']:.2f} | {s['failures']} "
                     f"| {_fmt(s['theta_reached'], 3)} | {s['theta_final']:.4f} |")
    lines += ["", "Our controllers' solves in their phases (median and p99 over samples 2..): "
              "the feedback is what a measurement waits for (the RTI's QP with the "
              "measured initial state; the SQP from that QP to convergence, or, unprepared, "
              "its whole solve), the preparation the next sample's first QP set up after "
              "the input is applied (benchmarks/robot_rti.py splits both further for the "
              "RTI); time-limited: samples whose SQP its budget (`SQPOptions.time_limit`, "
              "counted from the measurement) stopped:", "",
              "| controller | feedback median [ms] | feedback p99 [ms] | preparation median [ms] "
              "| of the feedback: Clarabel Solve median [ms] | time-limited samples |",
              "|---|---|---|---|---|---|"]
    for s in summaries:
        if s["feedback"] is not None:
            lines.append(f"| {s['name']} | {s['feedback']:.1f} | {s['feedback_p99']:.1f} "
                         f"| {s['preparation']:.1f} | {s['clarabel']:.1f} "
                         f"| {s['time_limited']} |")
    peer = next((s for s in summaries if s["name"] == PEER), None)
    ours = next((s for s in summaries if s["name"] == SQP), None)
    if peer is not None and ours is not None:
        lines += ["", f"The SQP's Clarabel Solves alone take {ours['clarabel']:.1f} ms a "
                  f"sample (median): {ours['clarabel'] / (peer['median'] / 15):.2f} times "
                  f"the {peer['median'] / 15:.1f} ms (the peer's median over 15) that a "
                  "15-fold speed-up over the peer leaves for the whole solve."]
    lines += ["", "Where our SQP's time goes (closed loop, summed over all samples):", "",
              "| controller | Clarabel Solve | rest (linearisation, QP update, line search) |",
              "|---|---|---|"]
    for s in summaries:
        if s["clarabel_share"] is not None:
            lines.append(f"| {s['name']} | {100 * s['clarabel_share']:.0f} % "
                         f"| {100 * (1 - s['clarabel_share']):.0f} % |")
    lines += ["", "Per-iteration time of a cold-started solve at the initial state against the "
              "number of intervals N (T_p = 0.75 s fixed; median of "
              f"{args.repeats} solves); Clarabel's share split into its interior-point "
              "iterations per QP and the time of one of them:", "",
              "| N | SQP iterations | SQP [ms/it] | Clarabel [ms/it] | rest [ms/it] "
              "| Clarabel IPM its/QP | Clarabel [ms/IPM it] "
              "| Ipopt iterations | Ipopt [ms/it] | objective SQP | objective Ipopt |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        flag = lambda ok: "" if ok else " (failed)"  # noqa: E731
        lines.append(
            f"| {r['N']} | {r['sqp_iterations']}{flag(r['sqp_success'])} | {r['sqp_ms']:.1f} "
            f"| {r['qp_ms']:.1f} | {r['rest_ms']:.1f} "
            f"| {r['ipm_per_it']:.1f} | {r['ipm_ms']:.3f} "
            f"| {r['ipopt_iterations']}{flag(r['ipopt_success'])} | {r['ipopt_ms']:.1f} "
            f"| {r['sqp_objective']:.6f} | {r['ipopt_objective']:.6f} |")
    if len(rows) > 1:
        n = np.log([r["N"] for r in rows])

        def slope(key):
            return np.polyfit(n, np.log([r[key] for r in rows]), 1)[0]

        lines += ["", "Growth with N as the slope of a least-squares line through log(time) "
                  "against log(N) (1 = linear): SQP per iteration "
                  f"{slope('sqp_ms'):.2f}, of which Clarabel {slope('qp_ms'):.2f} (its "
                  f"interior-point iterations per QP {slope('ipm_per_it'):.2f}, one of them "
                  f"{slope('ipm_ms'):.2f}) and the rest {slope('rest_ms'):.2f}; Ipopt per "
                  f"iteration {slope('ipopt_ms'):.2f}."]
    lines += ["", END]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=3.5, help="closed-loop time [s]")
    ap.add_argument("--quick", action="store_true",
                    help="a short run (0.25 s, one solve per N) to check the script")
    ap.add_argument("--repeats", type=int, default=3, help="solves per N in the scaling study")
    ap.add_argument("--sqp-tolerance", type=float, default=1e-8)
    ap.add_argument("--ipopt-tolerance", type=float, default=1e-8)
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    args = ap.parse_args(argv)
    if args.quick:
        args.duration, args.repeats = min(args.duration, 0.25), 1
    steps = int(round(args.duration / PERIOD))
    if steps < 2:
        raise SystemExit("--duration must cover at least two samples")
    load_start = os.getloadavg()[0]
    peer = load_peer()
    rp = peer.robot_problem()
    sqp = SQPOptions(max_iterations=200, tolerance=args.sqp_tolerance)
    t0 = time.perf_counter()
    loops = lockstep([
        run_ours(SQP, rp, sqp, steps),
        run_ours("our SQP, unprepared", rp, sqp, steps, prepare=False),
        run_ours("our SQP, time limit 2δ", rp, replace(sqp, time_limit=2 * PERIOD), steps),
        run_ours("our SQP, active-set warm start", rp, replace(sqp, active_set=True), steps),
        run_ours("our RTI (1 SQP iteration)", rp, SQPOptions(max_iterations=1), steps),
        run_ours("our RTI, condensing 3", rp, SQPOptions(max_iterations=1, condensing=3),
                 steps),
        run_ipopt(PEER, rp, peer, steps, args.ipopt_tolerance, False),
        run_ipopt("Ipopt, primal + dual warm start", rp, peer, steps, args.ipopt_tolerance,
                  True)], steps)
    print(f"closed loops in lockstep: {time.perf_counter() - t0:.0f} s", flush=True)
    for lp in loops:
        s = lp.summary()
        print(f"{s['name']}: median {s['median']:.1f} ms, p99 {s['p99']:.1f} ms, first "
              f"{s['first']:.0f} ms, iterations {s['mean_iterations']:.2f}, failures "
              f"{s['failures']}, feedback {s['feedback']}, preparation {s['preparation']}, "
              f"θ > {THETA_END} at {s['theta_reached']}, θ_end "
              f"{s['theta_final']:.4f}, Clarabel share {s['clarabel_share']}", flush=True)
    rows = scaling(peer, rp.region, (15, 30, 60, 120, 240), args.repeats, sqp,
                   args.ipopt_tolerance)
    for r in rows:
        print({k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()})
    text = markdown(common.machine() | {"load_start": load_start}, args, loops, rows,
                    args.sqp_tolerance, args.ipopt_tolerance)
    print(text)
    if not args.no_write:
        common.write_section("robot_mpfc", text)
        print(f"figure: {plot_waits(loops, FIGURE)}")


if __name__ == "__main__":
    main()
