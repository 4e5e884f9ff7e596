"""State-space MPFC of the kinematic car with end penalties E1, E2 (Section 5.1.4).

The car (5.13) follows the path (5.14) with the first-order timing law θ' = -λθ + v
(λ = +1e-3, erratum in EXAMPLES.md), the zero-path terminal constraint E = P
(Corollary 5.1) and an end penalty E1(θ) = -1900 θ, E2(θ) = 225 θ² or their sum
(Lemma 5.1).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from drake_mpfc.controllers.mpfc import MPFC, MPFCProblem, ZeroPathTerminal
from drake_mpfc.paths import car_path
from drake_mpfc.plants.car import Car, CarModel
from drake_mpfc.timing import FirstOrderTimingLaw

from .base import Result, simulate
from .path_following import (
    AddPathFollowingLoop,
    Mode,
    PathFollowingLoopHandles,
    collect_logs,
    mpfc_controller,
    path_following_metrics,
)

THESIS_SECTION = "5.1.4"


class EndPenalty(enum.Enum):
    E1 = "E1"
    E2 = "E2"
    E1_E2 = "E1+E2"


class Terminal(enum.Enum):
    ZERO_PATH = "zero_path"
    """E = P: x(t_k + T_p) = p(θ(t_k + T_p)) (Corollary 5.1)."""
    NONE = "none"
    """No terminal constraint (the end penalty alone)."""


@dataclass(frozen=True)
class Config:
    """The thesis's settings of 5.1.4 (EXAMPLES.md)."""

    x0: tuple[float, float, float] = (-30.0, 1.0, 0.0)
    """Initial car state (x1, x2, x3) [m, m, rad]."""
    theta0: float | None = -30.0
    """θ(0); None: the minimum-distance initialisation (5.7)."""
    terminal: Terminal = Terminal.ZERO_PATH
    end_penalty: EndPenalty = EndPenalty.E1
    eta1: float = 1900.0
    """E1(θ) = -η1 θ."""
    eta2: float = 225.0
    """E2(θ) = η2 θ²."""
    lam: float = 1e-3
    """λ of the timing law θ' = -λθ + v."""
    horizon: float = 1.0
    """T_p [s]."""
    period: float = 0.05
    """δ [s]."""
    intervals: int = 20
    """OCP intervals (inputs piecewise constant on T_p / intervals = δ)."""
    q_hat: tuple[float, ...] = (8e4, 8e5, 8e4, 0.5)
    """Q^ = 8 diag(1e4, 1e5, 1e4, 1/16) on (x - p(θ), θ)."""
    r: tuple[float, float, float] = (10.0, 10.0, 1.0)
    """R on (u - ũ, v)."""
    u_offset: tuple[float, float] = (0.0, -0.0288)
    """ũ = (0, u2E(0))."""
    v_max: float = 6.0
    mode: Mode = Mode.SQP
    max_iterations: int = 50
    duration: float = 20.0
    """Simulated time [s]."""

    def __post_init__(self):
        if len(self.x0) != 3 or not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0 must be 3 finite numbers, got {self.x0}")
        if self.theta0 is not None and not -30.0 <= self.theta0 <= 0.0:
            raise ValueError(f"theta0 must lie in the path's domain [-30, 0], got {self.theta0}")
        if self.eta1 <= 0 or self.eta2 <= 0:
            raise ValueError("end penalty weights must be positive")
        if self.duration <= 0:
            raise ValueError("duration must be positive")


def end_penalty(config: Config):
    """E(θ) -> (E, E', E'') of Lemma 5.1's superposition of E1 and E2."""
    e1 = config.end_penalty in (EndPenalty.E1, EndPenalty.E1_E2)
    e2 = config.end_penalty in (EndPenalty.E2, EndPenalty.E1_E2)
    a, b = (config.eta1 if e1 else 0.0), (config.eta2 if e2 else 0.0)
    return lambda th: (-a * th + b * th**2, -a + 2 * b * th, 2 * b)


def problem(config: Config) -> MPFCProblem:
    return MPFCProblem(
        plant=CarModel(), path=car_path(), timing=FirstOrderTimingLaw(config.lam),
        Q=np.diag(config.q_hat), R=np.diag(config.r), horizon=config.horizon,
        intervals=config.intervals, u_offset=np.array(config.u_offset),
        v_bounds=(0.0, config.v_max),
        terminal=ZeroPathTerminal() if config.terminal is Terminal.ZERO_PATH else None,
        end_penalty=end_penalty(config))


def controller(config: Config) -> MPFC:
    # The Newton-type Hessian: far from the path (heading off by 1 rad) the curvature of
    # the car's kinematics decides whether the first samples converge.
    return mpfc_controller(problem(config), config.period, config.mode, config.max_iterations,
                           hessian="exact")


@dataclass
class Handles:
    diagram: object
    plant: Car
    loop: PathFollowingLoopHandles
    theta0: float = field(default=0.0)


def build(config: Config) -> Handles:
    """Car + timing law + MPFC + loggers in one Diagram."""
    builder = DiagramBuilder()
    car = builder.AddNamedSystem("car", Car(x0=config.x0))
    ctrl = controller(config)
    theta0 = (ctrl.problem.path.closest_parameter(np.array(config.x0))
              if config.theta0 is None else config.theta0)
    loop = AddPathFollowingLoop(builder, car.get_state_output_port(),
                                car.get_control_input_port(), ctrl, [theta0])
    diagram = builder.Build()
    diagram.set_name("car_mpfc")
    return Handles(diagram, car, loop, theta0)


def run(config: Config = Config(), out_dir=None, duration=None, progress=True) -> Result:
    """Simulate one closed loop; write plots to ``out_dir`` if given."""
    h = build(config)
    sim = simulate(h.diagram, None, config.duration if duration is None else duration,
                   progress, label="car_mpfc")
    logs = collect_logs(h.loop, sim.get_context())
    metrics = path_following_metrics("car_mpfc", h.loop.controller, logs)
    metrics["theta0"] = h.theta0
    result = Result(metrics, logs, h.diagram)
    if out_dir is not None:
        from drake_mpfc.viz.diagram import render_diagram

        render_diagram(h.diagram, f"{out_dir}/diagram.svg")
        result.figures = (plot_run({config.end_penalty.value: logs}, out_dir)
                          + plot_exact_path_following(out_dir))
    return result


def plot_run(runs: dict, out_dir) -> list:
    """x1-x2 plane with the path (Fig. 5.2/5.5 top) and θ, v, u1, u2 (Fig. 5.5 bottom)."""
    from drake_mpfc.viz.plots import pyplot, save, signal_panels

    plt = pyplot()
    path = car_path()
    th = np.linspace(*path.domain, 600)
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(path(th)[:, 0], path(th)[:, 1], "k--", lw=1, label="path p(θ)")
    for label, logs in runs.items():
        ax.plot(logs["x"][:, 0], logs["x"][:, 1], label=f"car, {label}")
    ax.set_xlabel("x1 [m]")
    ax.set_ylabel("x2 [m]")
    ax.set_aspect("equal")
    ax.legend(loc="upper center")
    paths = [save(fig, out_dir, "car_plane")]
    series = {label: {"theta": (lg["t"], lg["z"][:, 0]), "v": (lg["t"], lg["v"][:, 0]),
                      "u1": (lg["t"], lg["u"][:, 0]), "u2": (lg["t"], lg["u"][:, 1])}
              for label, lg in runs.items()}
    fig = signal_panels(series, [("θ", "theta", [0.0]), ("v", "v", [0.0, 6.0]),
                                 ("u1 [m/s]", "u1", [0.0, 6.0]),
                                 ("u2 [rad]", "u2", [-0.63, 0.63])])
    paths.append(save(fig, out_dir, "car_signals"))
    return paths


def plot_exact_path_following(out_dir) -> list:
    """Fig. 5.3 (exact path-following inputs for v = 0) and Fig. 5.4 (F and dE_k/dθ·g)."""
    from drake_mpfc.design.penalties import car_fig_5_3_data, car_fig_5_4_data
    from drake_mpfc.viz.plots import pyplot, save

    plt = pyplot()
    traj = car_fig_5_3_data(np.linspace(0.0, 3000.0, 1500))
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.2))
    for i, (label, bound) in enumerate((("u1 [m/s]", (0.0, 6.0)), ("u2 [rad]", (-0.63, 0.63)))):
        ax[i].plot(traj.t, traj.u[:, i])
        for b in bound:
            ax[i].axhline(b, color="k", ls="--", lw=0.8)
        ax[i].set_xlabel("t [s]")
        ax[i].set_ylabel(label)
        ax[i].grid(alpha=0.3)
    fig.suptitle("exact path-following inputs, v = 0 (Fig. 5.3)")
    paths = [save(fig, out_dir, "car_fig_5_3")]
    theta, F, rates = car_fig_5_4_data()
    fig, ax = plt.subplots(figsize=(6.5, 3.4))
    ax.plot(theta, F, "k", label="F along the path")
    for rate, label in zip(rates, ("E1 = -1900 θ", "E2 = 225 θ²")):
        ax.plot(theta, rate, label=f"dE/dθ · g, {label}")
        ax.plot(theta, rate + F, ls=":", label=f"(5.12a) left side, {label}")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("θ")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.suptitle("stage cost and end-penalty rate along the path (Fig. 5.4)")
    paths.append(save(fig, out_dir, "car_fig_5_4"))
    return paths


def figures(out_dir) -> list:
    """Figs. 5.3-5.5: exact inputs, the (5.12a) terms, closed loops with E1 and E2."""
    runs = {p.value: run(Config(end_penalty=p), progress=False).logs
            for p in (EndPenalty.E1, EndPenalty.E2)}
    return plot_run(runs, out_dir) + plot_exact_path_following(out_dir)
