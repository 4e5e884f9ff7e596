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

from drake_mpfc.design.minimum_time import FeedforwardSolution, MinimumTimeFeedforward
from drake_mpfc.design.path_projection import PathProjection
from drake_mpfc.plants.van_de_vusse import VanDeVusse, VanDeVusseModel
from drake_mpfc.thesis.van_de_vusse import VanDeVusseFlat, vdv_path_p1, vdv_path_p2

from .base import Result, progress_note

THESIS_SECTION = "4.4.2"
PATHS = ("P1", "P2")

METRICS: dict[str, str] = {
    **{f"transition_times.{p}": f"minimum transition time along {p} [h]" for p in PATHS},
    "transition_times.total": "sum of the transition times [h]",
    **{f"path_error.{p}": f"largest path error of the simulated feedforward along {p}"
       for p in PATHS},
    **{f"solver.{p}.{key}": f"{meaning} ({p})" for p in PATHS for key, meaning in (
        ("status", "the minimum-time solve's outcome"), ("iterations", "its iterations"),
        ("kkt_residual", "its KKT residual"), ("solve_time_s", "its solve time [s]"),
        ("initial_duration", "the initial guess of the duration [h]"),
        ("max_backoff", "largest back-off of the bounds"),
        ("v_max", "the bound on |v| it used"))},
    **{f"fine_grid.{p}.{key}": f"{meaning}, {p} on the fine grid" for p in PATHS
       for key, meaning in (
        ("max_input_violation", "largest violation of U"),
        ("max_state_violation", "largest violation of X"),
        ("min_domain_margin", "smallest margin to the flat parametrisation's domain"),
        ("min_path_speed", "smallest θ' (>= 0 up to round-off)"),
        ("max_virtual_input_violation", "largest violation of V"),
        ("end_state_error", "distance of the end state from the path's end"),
        ("theta_range", "[min, max] of θ"))},
    **{f"steady_state_consistency.{p}": f"the steady-state consistency of {p} (4.4.2)"
       for p in PATHS},
    **{f"thesis_transition_times.{k}": "the thesis's value, for comparison [h]"
       for k in (*PATHS, "total", "heuristic")},
    "max_path_error": "largest path error of both transitions",
    "max_input_violation": "largest violation of U of both transitions",
    "max_state_violation": "largest violation of X of both transitions",
    "junction_gap_y2": "|y2| gap between the end of P1 and the start of P2",
}
"""The keys of this scenario's metrics.json (nested records as ``outer.inner``)."""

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


def solve(config: Config, progress: bool = False) -> dict:
    """{name: (FeedforwardSolution, solve time [s])} for P1 and P2 (with ``progress``, a
    line per path on a terminal)."""
    out = {}
    for name, pb in problems(config).items():
        if progress:
            progress_note(f"vdv_feedforward: minimum-time feedforward (4.57) along {name}")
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
    """Solve (4.57) for P1 and P2, apply the feedforward to the simulated reactor (4.62);
    with ``out_dir``: the block diagram and Figs. 4.6-4.8."""
    result = simulate_feedforward(config, solve(config, progress), duration)
    if out_dir is not None:
        from drake_mpfc.viz.diagram import render_diagram

        render_diagram(result.diagram, f"{out_dir}/diagram.svg")
        result.figures = draw_figures(result.logs, out_dir)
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


def stationary_surface(model: VanDeVusseModel | None = None):
    """Fig. 4.6's data: the stationary c_B as (T, y2, c_B) on a grid, and {name: (T, y2,
    c_B)} along P1 and P2."""
    model = VanDeVusseModel() if model is None else model
    T, Y2 = np.meshgrid(np.linspace(105, 118, 80), np.linspace(1.9, 3.4, 80))
    paths = {}
    for name, path in (("P1", vdv_path_p1()), ("P2", vdv_path_p2())):
        p = path(np.linspace(*path.domain, 200))
        paths[name] = (p[:, 0], p[:, 1], _stationary_c_b(model, p[:, 0], p[:, 1]))
    return (T, Y2, _stationary_c_b(model, T, Y2)), paths


def draw_figures(logs: dict, out_dir) -> list:
    """Figs. 4.6 (paths on the stationary c_B surface), 4.7 (steady states along the paths
    and the optimised x, u against the path), 4.8 (states and inputs over time) of a run's
    ``logs``."""
    from drake_mpfc.viz.figures import vdv_feedforward as draw

    return [draw.stationary_surface(*stationary_surface(), out_dir),
            draw.along_the_paths(logs, out_dir), draw.over_time(logs, out_dir)]


def figures(out_dir, config: Config | None = None, duration=None) -> list:
    """Figs. 4.6-4.8: solves (4.57) for P1 and P2 with ``config`` (default: the thesis's)
    and simulates the reactors under the feedforward over ``duration`` [h] (default: the
    longer transition and ``config.hold``), as `run` does."""
    config = Config() if config is None else config
    return draw_figures(run(config, duration=duration).logs, out_dir)
