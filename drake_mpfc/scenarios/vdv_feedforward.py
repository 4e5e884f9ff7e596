"""Minimum-time exact feedforward path following of the Van de Vusse reactor (Section 4.4.2).

The set-point change y_SP1 = (110 °C, 2.2) -> y_SP2 = (114.21 °C, 2.69) in the flat output
y = (T, (c_In - c_A)/c_B) (4.63) along P1 (y2 from 2.2 to 2.69 at 110 °C) and then P2 (the
path of maximal stationary c_B), each rest to rest: the OCP (4.57) with F = 0 and the timing
law θ''' = v (Ψ (4.64d,e) needs y2''), solved on the SQP core with Clarabel. The feedforward
u(t) = Ψ(z(t)) is sampled finely, applied by a `TrajectorySource` (first-order hold) to the
reactor (4.62) simulated by Drake from the consistent steady state p(θ0), and the simulated
output is compared with the path. Time in hours.

The thesis does not state the bound V on v; P1's time barely depends on it above
|v| ~ 1e5, P2's does (|v| <= 1e6 gives the thesis's ≈ 0.06 h). P1 ends at y2 = 2.69 and P2
starts at 2.696 (docs/thesis_examples.md, erratum ER3), so each path is simulated from its own
consistent initial state (Lemma 4.2 ii), in one diagram with a reactor per path.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource

from drake_mpfc.design.feedforward_solution import FeedforwardSolution
from drake_mpfc.design.minimum_time import MinimumTimeFeedforward
from drake_mpfc.design.path_projection import PathProjection
from drake_mpfc.plants.van_de_vusse import VanDeVusse, VanDeVusseModel
from drake_mpfc.thesis.van_de_vusse import VanDeVusseFlat, vdv_path_p1, vdv_path_p2

from .base import Result, read_logs

THESIS_SECTION = "4.4.2"
PATHS = ("P1", "P2")
THESIS_TIMES = {"P1": "< 0.2", "P2": 0.06, "total": 0.26, "heuristic": 1.0}
"""Transition times [h] the thesis reports (Section 4.4.2) and the earlier heuristic's."""


@dataclass(frozen=True)
class Config:
    """Settings of Section 4.4.2 (docs/thesis_examples.md, "Van de Vusse") and of the
    discretisation."""

    v_max_p1: float = 1e6
    """|v| = |θ'''| <= v_max on P1 [1/h³] (V is not given in the thesis)."""
    v_max_p2: float = 1e6
    """|v| <= v_max on P2 [°C/h³]."""
    intervals: int = 80
    """N: v piecewise constant on N intervals of T/N."""
    constraint_points: tuple[float, ...] = (0.0, 0.5, 1.0)
    """Fractions of every interval where u = Ψ(z) ∈ U and x = Φ(z) ∈ X are imposed."""
    samples_per_interval: int = 50
    """Samples of u(t) = Ψ(z(t)) per interval for the feedforward and the fine-grid checks."""
    accuracy: float = 1e-9
    """Target accuracy of Drake's error-controlled integrator."""
    hold: float = 0.02
    """Simulated time [h] after the longer transition, with u held at its final steady value."""

    def __post_init__(self):
        if not (self.v_max_p1 > 0 and self.v_max_p2 > 0):
            raise ValueError("v_max_p1 and v_max_p2 must be positive")
        if self.intervals < 4:
            raise ValueError(f"intervals must be >= 4, got {self.intervals}")
        if self.samples_per_interval < 1:
            raise ValueError("samples_per_interval must be >= 1")
        if not 0 < self.accuracy < 1:
            raise ValueError(f"accuracy must lie in (0, 1), got {self.accuracy}")
        if self.hold < 0:
            raise ValueError(f"hold must be >= 0, got {self.hold}")


def problems(config: Config, model: VanDeVusseModel | None = None) -> dict:
    """The OCPs (4.57) of P1 and P2."""
    flat = VanDeVusseFlat(model)
    out = {}
    for name, path, vmax in (("P1", vdv_path_p1(), config.v_max_p1),
                             ("P2", vdv_path_p2(), config.v_max_p2)):
        out[name] = MinimumTimeFeedforward(PathProjection(flat, path), (-vmax, vmax),
                                           intervals=config.intervals,
                                           constraint_points=config.constraint_points)
    return out


def solve(config: Config) -> dict:
    """{name: (FeedforwardSolution, solve time [s])} for P1 and P2."""
    out = {}
    for name, pb in problems(config).items():
        t0 = time.perf_counter()
        sol = pb.solve(per_interval=config.samples_per_interval)
        out[name] = (sol, time.perf_counter() - t0)
    return out


@dataclass
class Handles:
    diagram: object
    reactors: dict
    loggers: dict
    solutions: dict = field(default_factory=dict)
    duration: float = 0.0
    """Simulated time [h]."""


def build(config: Config, solutions: dict | None = None) -> Handles:
    """One reactor per path, each fed by its feedforward u(t) (first-order hold)."""
    if solutions is None:
        solutions = {k: s for k, (s, _) in solve(config).items()}
    builder = DiagramBuilder()
    reactors, loggers = {}, {}
    for name in PATHS:
        sol: FeedforwardSolution = solutions[name]
        x0 = sol.evaluate(0.0)[2][0]  # Φ(z0): the consistent steady state at p(θ0)
        reactor = builder.AddNamedSystem(f"reactor_{name}", VanDeVusse(x0=x0))
        source = builder.AddNamedSystem(
            f"feedforward_{name}", TrajectorySource(sol.input_trajectory(
                config.samples_per_interval)))
        builder.Connect(source.get_output_port(), reactor.get_control_input_port())
        loggers[name] = (LogVectorOutput(reactor.get_state_output_port(), builder),
                         LogVectorOutput(source.get_output_port(), builder))
        reactors[name] = reactor
    diagram = builder.Build()
    diagram.set_name("vdv_feedforward")
    duration = max(s.duration for s in solutions.values()) + config.hold
    return Handles(diagram, reactors, loggers, solutions, duration)


def _simulate(h: Handles, config: Config, duration: float):
    sim = Simulator(h.diagram)
    max_step = min(s.duration for s in h.solutions.values()) / (4 * config.intervals)
    integrator = ResetIntegratorFromFlags(sim, "runge_kutta5", max_step)
    integrator.set_target_accuracy(config.accuracy)
    sim.Initialize()
    sim.AdvanceTo(duration)
    return sim


def run(config: Config = Config(), out_dir=None, duration=None, progress=True) -> Result:
    """Solve (4.57) for P1 and P2, apply the feedforward to the simulated reactor (4.62)."""
    result = simulate_feedforward(config, solve(config), duration)
    if out_dir is not None:
        from drake_mpfc.viz.diagram import render_diagram

        render_diagram(result.diagram, f"{out_dir}/diagram.svg")
        result.figures = plot_run(result.logs, out_dir)
    return result


def simulate_feedforward(config: Config, timed: dict, duration=None) -> Result:
    """Simulate the reactors under the feedforward of ``timed`` = {name: (solution, solve
    time)} (from `solve`) and compute the metrics."""
    h = build(config, {k: s for k, (s, _) in timed.items()})
    sim = _simulate(h, config, h.duration if duration is None else float(duration))
    ctx = sim.get_context()
    model = VanDeVusseModel()
    logs, metrics = {}, {"transition_times": {}, "path_error": {}, "solver": {},
                         "fine_grid": {}, "steady_state_consistency": {}}
    worst_u = worst_x = worst_e = 0.0
    for name in PATHS:
        sol, solve_time = timed[name]
        xlog, ulog = (lg.FindLog(ctx) for lg in h.loggers[name])
        t, x, u = xlog.sample_times(), xlog.data().T, ulog.data().T
        z = sol.path_state(t)[0]
        error = model.h(x) - sol.problem.projection.path(z[:, 0])  # h(x(t)) - p(θ(t))
        inside = t <= sol.duration
        e = float(np.max(np.abs(error[inside])))
        worst_e = max(worst_e, e)
        worst_u = max(worst_u, float(np.max(model.input_bounds.violation(u))))
        worst_x = max(worst_x, float(np.max(model.state_bounds.violation(x))))
        tf = sol.fine_times(config.samples_per_interval)
        zf, vf, xf, uf = sol.evaluate(tf)
        logs.update({f"{name}_t": t, f"{name}_x": x, f"{name}_u": u, f"{name}_error": error,
                     f"{name}_plan_t": tf, f"{name}_plan_z": zf, f"{name}_plan_x": xf,
                     f"{name}_plan_u": uf, f"{name}_plan_v": vf,
                     f"{name}_steady_theta": sol.problem.consistency.theta,
                     f"{name}_steady_x": sol.problem.consistency.x,
                     f"{name}_steady_u": sol.problem.consistency.u})
        metrics["transition_times"][name] = sol.duration
        metrics["path_error"][name] = e
        metrics["fine_grid"][name] = sol.check(config.samples_per_interval)
        metrics["steady_state_consistency"][name] = (
            "strong" if sol.problem.consistency.strong else
            "weak" if sol.problem.consistency.weak else "none")
        metrics["solver"][name] = {
            "status": sol.ocp.status.value, "iterations": sol.iterations,
            "kkt_residual": sol.ocp.kkt_residual, "solve_time_s": solve_time,
            "initial_duration": sol.initial_duration,
            "max_backoff": float(np.max(sol.problem.backoff, initial=0.0)),
            "v_max": float(sol.problem.v_bounds.upper[0])}
    metrics["transition_times"]["total"] = sum(metrics["transition_times"][n] for n in PATHS)
    metrics["thesis_transition_times"] = THESIS_TIMES
    metrics["max_path_error"] = worst_e
    metrics["max_input_violation"] = worst_u
    metrics["max_state_violation"] = worst_x
    p1_end = vdv_path_p1()(vdv_path_p1().domain[1])
    p2_start = vdv_path_p2()(vdv_path_p2().domain[0])
    metrics["junction_gap_y2"] = float(abs(p2_start[1] - p1_end[1]))
    return Result(metrics, logs, h.diagram)


# ----------------------------------------------------------------------------- figures

def _stationary_c_b(model: VanDeVusseModel, T, y2):
    """c_B of the steady state with output (T, y2), NaN where there is none."""
    with np.errstate(invalid="ignore"):
        k1, k2 = model.k1(T), model.k2(T)
        disc = (y2 * k1) ** 2 - 4.0 * k2 * k1 * model.params.c_in
        c_a = 2.0 * k1 * model.params.c_in / (y2 * k1 + np.sqrt(disc))
        return np.where(disc >= 0, (model.params.c_in - c_a) / y2, np.nan)


def plot_run(logs: dict, out_dir) -> list:
    """Figs. 4.6 (paths on the stationary c_B surface), 4.7 (steady states along the paths
    and the optimised x, u against the path), 4.8 (states and inputs over time)."""
    from drake_mpfc.viz.plots import pyplot, save

    plt = pyplot()
    model = VanDeVusseModel()
    paths = {"P1": vdv_path_p1(), "P2": vdv_path_p2()}
    figs = []

    # Fig. 4.6: the surface c_B,s(T, y2) with both paths on it.
    T, Y2 = np.meshgrid(np.linspace(105, 118, 80), np.linspace(1.9, 3.4, 80))
    fig = plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(T, Y2, _stationary_c_b(model, T, Y2), cmap="viridis", alpha=0.6, lw=0)
    for name, style in (("P1", "r-"), ("P2", "k-")):
        p = paths[name](np.linspace(*paths[name].domain, 200))
        ax.plot(p[:, 0], p[:, 1], _stationary_c_b(model, p[:, 0], p[:, 1]), style, lw=3,
                label=name)
    ax.set_xlabel("T [°C]")
    ax.set_ylabel("y2 = (c_In - c_A)/c_B")
    ax.set_zlabel("stationary c_B [mol/l]")
    ax.legend()
    figs.append(save(fig, out_dir, "vdv_fig_4_6"))

    # Fig. 4.7: steady states along the paths (black) and the optimised motion (red).
    fig, axes = plt.subplots(2, 4, figsize=(14, 5.5))
    labels = (("c_A [mol/l]", "x", 0, (2.0,)), ("c_B [mol/l]", "x", 1, ()),
              ("u1 [1/h]", "u", 0, (0.0,)), ("u2 [°C]", "u", 1, (106.2, 115.0)))
    for row, name in enumerate(PATHS):
        th_s = logs[f"{name}_steady_theta"]
        th = logs[f"{name}_plan_z"][:, 0]
        for col, (label, kind, i, bounds) in enumerate(labels):
            ax = axes[row, col]
            ax.plot(th_s, logs[f"{name}_steady_{kind}"][:, i], "k-", lw=1.5, label="steady state")
            ax.plot(th, logs[f"{name}_plan_{kind}"][:, i], "r-", lw=1, label="optimised")
            for b in bounds:
                ax.axhline(b, color="k", ls="--", lw=0.8)
            ax.set_xlabel("θ" + (" = y2" if name == "P1" else " = T [°C]"))
            ax.set_ylabel(label)
            ax.set_title(f"{name}: {label.split()[0]}")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    figs.append(save(fig, out_dir, "vdv_fig_4_7"))

    # Fig. 4.8: P1 then P2 over time; plan (lines) and Drake simulation (dots).
    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5))
    offset = 0.0
    for name in PATHS:
        t, tp = logs[f"{name}_plan_t"] + offset, logs[f"{name}_t"] + offset
        keep = logs[f"{name}_t"] <= logs[f"{name}_plan_t"][-1]
        step = max(1, int(keep.sum() // 40))
        for i, label in enumerate(("c_A [mol/l]", "c_B [mol/l]", "T [°C]")):
            axes[i, 0].plot(t, logs[f"{name}_plan_x"][:, i], label=f"{name} plan")
            axes[i, 0].plot(tp[keep][::step], logs[f"{name}_x"][keep][::step, i], "k.", ms=3)
            axes[i, 0].set_ylabel(label)
        for i, label in enumerate(("u1 [1/h]", "u2 [°C]")):
            axes[i, 1].plot(t, logs[f"{name}_plan_u"][:, i], label=name)
            axes[i, 1].set_ylabel(label)
        axes[2, 1].semilogy(tp[keep], np.max(np.abs(logs[f"{name}_error"][keep]), axis=1)
                            + 1e-16, label=name)
        offset = t[-1]
    axes[0, 0].axhline(2.0, color="k", ls="--", lw=0.8)
    for b in (106.2, 115.0):
        axes[1, 1].axhline(b, color="k", ls="--", lw=0.8)
    axes[0, 1].axhline(0.0, color="k", ls="--", lw=0.8)
    axes[2, 1].set_ylabel("|h(x) - p(θ)| (Drake)")
    for ax in axes.flat:
        ax.set_xlabel("t [h]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[2, 1].legend(fontsize=7)
    figs.append(save(fig, out_dir, "vdv_fig_4_8"))
    return figs


def figures(out_dir) -> list:
    """Figs. 4.6-4.8 from a stored run (or a fresh one if there is none)."""
    try:
        logs = read_logs(out_dir)
    except FileNotFoundError:
        logs = run(Config(), progress=False).logs
    return plot_run(logs, out_dir)
