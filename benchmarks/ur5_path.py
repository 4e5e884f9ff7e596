"""The UR5's real-time iteration at δ = 10 ms: where a sample's time goes.

The closed loop of the scenario `ur5_path` (the UR5's URDF MultibodyPlant simulated,
`MultibodyPlantModel` predicting; T_p = 0.4 s, 16 intervals of RK4, the tool circle at
0.2 m/s) with the sampling period δ = 10 ms instead of the scenario's 25 ms, as a
prepared real-time iteration. Timers around the parts of every controller call (as in
benchmarks/robot_rti.py): the model's derivatives (f with ∂f/∂(x, u); the output h, its
Jacobian, its rate and their curvatures), the RK4 sensitivities around them, the QP's
coefficient updates and Clarabel's solve; medians per sample over the samples after the
first, and the feedback and preparation times the run's metrics report.

The table goes into benchmarks/RESULTS.md between ``<!-- ur5_path:start -->`` and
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

from drake_mpfc.scenarios import ur5_path as ur

START, END = common.markers("ur5_path")

MODEL_PARTS = {
    "linearize": "f, ∂f/∂x, ∂f/∂u (M(q), τ(q, v) from the plant, ∂ID/∂x, batched solves)",
    "f": "f alone (RK4 stages)",
    "h": "h",
    "output_jacobian": "∂h/∂x",
    "output_rate": "y' = (∂h/∂x) f and its Jacobians",
    "output_curvature": "Σ λ ∂²h/∂x²",
    "output_rate_curvature": "Σ μ ∂²y'/∂(x, u)²",
}


class Instrumented:
    """`ur.controller` replaced by one whose parts are timed, sample by sample."""

    def __init__(self):
        self.timers, self.ctrl = robot_rti.Timers(), None
        self.original = ur.controller

    def __call__(self, config):
        ctrl = self.original(config)
        self.restore_rk4 = robot_rti.instrument(ctrl, self.timers)
        model = ctrl.problem.plant
        for name in MODEL_PARTS:
            self.timers.wrap(model, name, "model: " + name)
        solve = ctrl.solve

        def timed_solve(*args, **kwargs):
            t0 = time.perf_counter()
            out = solve(*args, **kwargs)
            self.timers.add("controller call", time.perf_counter() - t0)
            self.timers.next_sample()
            return out

        ctrl.solve = timed_solve
        self.ctrl = ctrl
        return ctrl


def run(duration: float, period: float):
    probe = Instrumented()
    ur.controller = probe
    try:
        config = ur.Config(meshcat=False, duration=duration, period=period)
        result = ur.run(config, progress=False)
    finally:
        ur.controller = probe.original
        getattr(probe, "restore_rk4", lambda: None)()
    return config, result, probe.timers.samples[1:]


def table(config, result, samples) -> str:
    s, m = result.metrics["solver"], result.metrics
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
    ipm = np.median([x.get("ipm iterations", np.nan) for x in samples])
    delta = 1e3 * config.period
    verdict = ("meets" if s["feedback_ms_median"] <= delta / 2 else "misses")
    return "\n".join([
        f"The closed loop of `ur5_path` over {config.duration} s with δ = {delta:.0f} ms, "
        f"T_p = {config.horizon} s, N = {config.intervals} (RK4), as a prepared real-time "
        f"iteration; {len(samples)} samples after the first. Clarabel's interior-point "
        f"iterations per QP: median {ipm:.0f}.",
        "",
        *rows,
        "",
        f"From the run's metrics: feedback median {s['feedback_ms_median']:.1f} ms and p99 "
        f"{s['feedback_ms_p99']:.1f} ms, preparation median "
        f"{s['preparation_ms_median']:.1f} ms; failures {s['failures']}; tool error "
        f"once converged {1e3 * m['tool_error_max_converged']:.2f} mm. The feedback "
        f"{verdict} the target δ/2 = {delta / 2:.0f} ms on this machine.",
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
    info = common.machine()
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    config, result, samples = run(args.duration, args.period)
    text = "\n".join([
        "## UR5 real-time iteration at δ = 10 ms: where the time goes",
        "",
        f"Run {stamp}, `python benchmarks/ur5_path.py --duration {args.duration} "
        f"--period {args.period}`. {common.machine_line(info)}; 1-minute load average "
        f"{os.getloadavg()[0]:.1f} at the end.",
        "",
        table(config, result, samples),
    ])
    print(text)
    if not args.no_write:
        common.write_section("ur5_path", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
