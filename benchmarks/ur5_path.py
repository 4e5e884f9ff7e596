"""The UR5's real-time iteration at δ = 10 ms: where a sample's time goes, and the levers.

The closed loop of the scenario `ur5_path` (the UR5's URDF MultibodyPlant simulated,
`MultibodyPlantModel` predicting; T_p = 0.4 s, 16 intervals of RK4, the tool circle at
0.2 m/s) with the sampling period δ = 10 ms instead of the scenario's 25 ms, as a
prepared real-time iteration, in variants stepped in lockstep (one sample of each in
turn, the order rotated every sample, so a loaded machine slows them alike):

- the partial condensing of each QP (`SQPOptions.condensing`) 1, 2, 3 and 4 with bound
  screening (`SQPOptions.bound_screening`, the default);
- every box row handed to Clarabel, no condensing (the baseline before both);
- the RK4 stage Jacobians one ``linearize`` call per stage instead of one call on all
  4 N stage points (the baseline before `MultibodyPlantModel.batched_stages`).

Reported per variant: feedback median and p99, preparation median, the whole controller
call, Clarabel's interior-point iterations per feedback QP, failed samples, the tool
error once converged and the largest input difference to the scenario's default
configuration (relative to the torque range). The default configuration's samples are
also split by timers around the parts of every controller call (as in
benchmarks/robot_rti.py): the model's derivatives (f with ∂f/∂(x, u); the output h, its
Jacobian, its rate and their curvatures), the RK4 sensitivities around them, the QP's
coefficient updates and Clarabel's solve; medians per sample over the samples after the
first.

The tables go into benchmarks/RESULTS.md between ``<!-- ur5_path:start -->`` and
``<!-- ur5_path:end -->``.

    python benchmarks/ur5_path.py [--duration 1.0] [--period 0.01] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from importlib import metadata

import common
import numpy as np
import robot_rti

START, END = common.markers("ur5_path")

MODEL_PARTS = {
    "linearize": "f, ∂f/∂x, ∂f/∂u (M(q), τ(q, v) from the plant, ∂ID/∂x, batched solves)",
    "f": "f alone (RK4 stages, predicted state)",
    "h": "h",
    "output_jacobian": "∂h/∂x",
    "output_rate": "y' = (∂h/∂x) f and its Jacobians",
    "output_curvature": "Σ λ ∂²h/∂x²",
    "output_rate_curvature": "Σ μ ∂²y'/∂(x, u)²",
}

VARIANTS = (
    ("the default, one linearize per RK4 stage (before batched_stages)",
     dict(condensing=None, batched=False)),
    *((f"condensing {m}, screening", dict(condensing=m)) for m in (1, 2, 3, 4)),
    ("condensing 1, every row (no screening: the old baseline)",
     dict(condensing=1, screening=0.0)),
    ("another grid: T_p = 0.3 s, N = 12, condensing 3, screening",
     dict(condensing=3, horizon=0.3, intervals=12)),
)
"""(name, settings): ``condensing`` (None: the scenario's default), ``screening``
(`SQPOptions.bound_screening`, default its default), ``batched`` (the model's
``batched_stages``, default its own) and the grid ``horizon``, ``intervals`` (default
the scenario's)."""


class GatedTimers(robot_rti.Timers):
    """`robot_rti.Timers` that count only while ``active`` (the wrapped model and module
    functions are shared by every variant)."""

    active = False

    def add(self, key, dt):
        if self.active:
            super().add(key, dt)


class Variant:
    """One configuration's closed loop (its own Diagram and Simulator), stepped sample by
    sample; with ``timers`` its controller's parts timed."""

    def __init__(self, name, config, settings, timers=None):
        from pydrake.systems.analysis import Simulator

        from drake_mpfc.controllers.mpfc import MPFC
        from drake_mpfc.ocp.sqp import SQPOptions
        from drake_mpfc.scenarios import ur5_path as ur

        self.name, self.config, self.timers = name, config, timers
        self.batched = settings.get("batched")
        options = SQPOptions(max_iterations=1, hessian="gauss_newton",
                             condensing=settings["condensing"],
                             bound_screening=settings.get("screening",
                                                          SQPOptions.bound_screening))
        original = ur.controller
        ur.controller = lambda c: MPFC(ur.problem(c), c.period, options)
        try:
            self.h = ur.build(config)
        finally:
            ur.controller = original
        ctrl = self.h.loop.controller
        self.model = ctrl.problem.plant
        self.restore = robot_rti.instrument(ctrl, timers) if timers is not None else None
        self.call, self.ipm, self.error = [], [], None
        solve = ctrl.solve

        def timed_solve(*args, **kwargs):
            t0 = time.perf_counter()
            out = solve(*args, **kwargs)
            dt = time.perf_counter() - t0
            self.call.append(dt)
            self.ipm.append(out.solution.qp_iterations if out.solution is not None
                            else np.nan)
            if timers is not None:
                timers.add("controller call", dt)
                timers.next_sample()
            return out

        ctrl.solve = timed_solve
        self.sim = Simulator(self.h.diagram)
        self.context = self.sim.get_context()
        self.h.plant.SetPositionsAndVelocities(
            self.h.plant.GetMyMutableContextFromRoot(self.context),
            np.r_[config.q0, np.zeros(ur.NQ)])
        self.sim.get_mutable_integrator().set_target_accuracy(1e-8)  # as ur5_path.run
        self.sim.Initialize()

    def advance(self, t, rk4_original, rk4_timed):
        """Simulate to t; its own model setting and timers only while it runs."""
        if self.error is not None:
            return
        import drake_mpfc.ocp.sqp as sqp_module

        if self.batched is not None:
            self.model.batched_stages = self.batched
        if self.timers is not None:
            self.timers.active = True
            sqp_module.rk4_with_sensitivities = rk4_timed
        try:
            self.sim.AdvanceTo(t)
        except (RuntimeError, ValueError) as err:
            self.error = str(err).splitlines()[0]
        finally:
            if self.batched is not None:
                del self.model.batched_stages
            if self.timers is not None:
                self.timers.active = False
                sqp_module.rk4_with_sensitivities = rk4_original

    def metrics(self):
        from drake_mpfc.scenarios import ur5_path as ur
        from drake_mpfc.scenarios.path_following import collect_logs

        self.logs = collect_logs(self.h.loop, self.context)
        return ur.loop_metrics(self.h, self.logs, self.error)


def run(duration: float, period: float):
    """Every variant's closed loop in lockstep: (default config, variants, the default's
    per-sample parts after the first sample)."""
    import drake_mpfc.ocp.sqp as sqp_module
    from drake_mpfc.scenarios import ur5_path as ur

    default = ur.Config(meshcat=False, duration=duration, period=period)
    rk4_original = sqp_module.rk4_with_sensitivities
    timers = GatedTimers()
    variants = []
    for name, settings in VARIANTS:
        settings = dict(settings, condensing=settings["condensing"] or default.condensing)
        grid = {k: settings[k] for k in ("horizon", "intervals") if k in settings}
        config = ur.Config(meshcat=False, duration=duration, period=period,
                           condensing=settings["condensing"], **grid)
        is_default = (settings["condensing"] == default.condensing and set(settings)
                      == {"condensing"})
        variants.append(Variant(name, config, settings, timers if is_default else None))
    # instrument() put its timed RK4 into the module; the variants swap it in and out
    rk4_timed, sqp_module.rk4_with_sensitivities = (sqp_module.rk4_with_sensitivities,
                                                    rk4_original)
    model = variants[0].model
    for key in MODEL_PARTS:
        timers.wrap(model, key, "model: " + key)
    try:
        steps = int(round(duration / period))
        for k in range(1, steps + 1):
            t = min(k * period, duration)
            for v in common.turn_order(variants, k):
                v.advance(t, rk4_original, rk4_timed)
    finally:
        sqp_module.rk4_with_sensitivities = rk4_original
        for key in MODEL_PARTS:
            delattr(model, key)
    return default, variants, timers.samples[1:]


def parts_table(samples) -> list[str]:
    keys = sorted({k for sample in samples for k in sample})
    rows = ["| part | median per sample [ms] |", "|---|---|"]
    order = (["controller call", "preparation (all)", "feedback (all)", "linearize (all)",
              "rk4 sensitivities"] + ["model: " + k for k in MODEL_PARTS]
             + ["stage costs", "terminal cost", "violations",
                "set_costs (UpdateCoefficients)",
                "set_constraints (UpdateCoefficients, set_bounds)", "set_initial_state",
                "Clarabel Solve in Drake", "clarabel own solve time", "read solution",
                "finish", "predicted state"])
    for key in order:
        if key in keys:
            note = MODEL_PARTS.get(key.removeprefix("model: "), "") if key.startswith(
                "model: ") else ""
            label = f"{key} ({note})" if note else key
            rows.append(f"| {label} | {robot_rti.median_ms(samples, key):.3f} |")
    return rows


def variant_rows(variants, reference) -> list[str]:
    span = reference.model.input_bounds.upper - reference.model.input_bounds.lower
    u_ref = reference.logs["sample_u"]
    rows = ["| variant | feedback median [ms] | feedback p99 [ms] | preparation median "
            "[ms] | call median [ms] | IPM iterations per QP (median) | failed samples "
            "| tool error once converged [mm] | max abs Δu to the default (relative) |",
            "|---|---|---|---|---|---|---|---|---|"]
    for v in variants:
        m = v.stats
        feedback = common.stats_ms(1e-3 * v.logs["solve_ms"][1:])
        preparation = common.stats_ms(1e-3 * v.logs["preparation_ms"][1:])
        u = v.logs["sample_u"]
        n = min(len(u), len(u_ref))
        du = float((np.abs(u[:n] - u_ref[:n]) / span).max())
        mark = " **(default)**" if v is reference else ""
        rows.append(
            f"| {v.name}{mark} | {feedback[0]:.2f} | {feedback[1]:.2f} "
            f"| {preparation[0]:.2f} | {1e3 * np.median(v.call[1:]):.2f} "
            f"| {np.nanmedian(v.ipm[1:]):.0f} | {m['solver']['failures']}"
            f"{' (' + v.error + ')' if v.error else ''} "
            f"| {1e3 * m['tool_error_max_converged']:.2f} | {du:.1e} |")
    return rows


def markdown(default, variants, samples) -> str:
    reference = next(v for v in variants if v.timers is not None)
    for v in variants:
        v.stats = v.metrics()
    feedback = common.stats_ms(1e-3 * reference.logs["solve_ms"][1:])
    delta = 1e3 * default.period
    verdict = "meets" if feedback[0] <= delta / 2 else "misses"
    ipm = np.nanmedian(reference.ipm[1:])
    return "\n".join([
        f"The closed loop of `ur5_path` over {default.duration} s with δ = {delta:.0f} ms, "
        f"T_p = {default.horizon} s, N = {default.intervals} (RK4, one substep), as a "
        f"prepared real-time iteration; {len(variants)} variants in lockstep, "
        f"{len(reference.call)} samples each (medians and p99 over those after the first, "
        f"whose converged SQP starts the loop). The "
        f"scenario's default: condensing {default.condensing}, bound screening on.",
        "",
        *variant_rows(variants, reference),
        "",
        f"The default configuration's samples split by part ({len(samples)} samples after "
        f"the first; Clarabel's interior-point iterations per QP: median {ipm:.0f}):",
        "",
        *parts_table(samples),
        "",
        f"The default's feedback median {feedback[0]:.1f} ms (p99 "
        f"{feedback[1]:.1f} ms) {verdict} the target δ/2 = {delta / 2:.0f} ms on "
        f"this machine.",
    ])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--period", type=float, default=0.01)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    try:
        metadata.version("example-robot-data")
    except metadata.PackageNotFoundError:
        print("ur5_path: the extra robots (example-robot-data) is not installed",
              file=sys.stderr)
        return 1
    if not (args.duration > 0 and 0 < args.period <= args.duration):
        print("ur5_path: need --duration > 0 and 0 < --period <= --duration", file=sys.stderr)
        return 2
    info = common.machine()
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    default, variants, samples = run(args.duration, args.period)
    text = "\n".join([
        "## UR5 real-time iteration at δ = 10 ms: where the time goes, and the levers",
        "",
        f"Run {stamp}, `python benchmarks/ur5_path.py --duration {args.duration} "
        f"--period {args.period}`. {common.machine_line(info)}; 1-minute load average "
        f"{os.getloadavg()[0]:.1f} at the end.",
        "",
        markdown(default, variants, samples),
    ])
    print(text)
    if not args.no_write:
        common.write_section("ur5_path", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
