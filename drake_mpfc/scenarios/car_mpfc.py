"""State-space MPFC of the kinematic car with end penalties E1, E2 (Section 5.1.4).

The car (5.13) follows the path (5.14) with the first-order timing law θ' = -λθ + v
(λ = +1e-3, docs/thesis_examples.md, erratum ER6), the zero-path terminal constraint E = P
(Corollary 5.1) and an end penalty E1(θ) = -1900 θ, E2(θ) = 225 θ² or their sum
(Lemma 5.1).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from drake_mpfc.bounds import check_flag
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.options import check_time_limit
from drake_mpfc.plants.car import Car, CarModel
from drake_mpfc.problems import (
    EndPenalty,
    MPFCProblem,
    PowerEndPenalty,
    SumOfEndPenalties,
    ZeroTerminalConstraint,
)
from drake_mpfc.thesis.car import (
    CAR_E1,
    CAR_E2,
    CAR_LAMBDA,
    CAR_Q_HAT,
    CAR_R,
    car_input_offset,
    car_path,
    car_symbolic_model,
)
from drake_mpfc.timing import FirstOrderTimingLaw

from .base import Result, config_errors, progress_note, simulate_to_failure, with_progress
from .path_following import (
    FAULT_METRICS,
    OPTIONAL_FAULT_METRICS,
    PATH_FOLLOWING_METRICS,
    AddPathFollowingLoop,
    Faults,
    Mode,
    PathFollowingLoopHandles,
    check_faults,
    check_prediction_model,
    check_sampling,
    collect_logs,
    fault_metrics,
    mpfc_controller,
    path_following_metrics,
)

THESIS_SECTION = "5.1.4"

METRICS: dict[str, str] = {
    **PATH_FOLLOWING_METRICS,
    "theta0": "θ(0) the run started from [m] (the minimum-distance point (5.7) if not set)",
    **FAULT_METRICS,
}
"""The keys of this scenario's metrics.json (nested records as ``outer.inner``)."""

OPTIONAL_METRICS = OPTIONAL_FAULT_METRICS


class CarEndPenalty(enum.Enum):
    """Which of the thesis's end penalties (5.12b) the car's OCP has (Lemma 5.1 for both)."""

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
    """The thesis's settings of 5.1.4 (docs/thesis_examples.md, "Car")."""

    x0: tuple[float, float, float] = (-30.0, 1.0, 0.0)
    """Initial car state (x1, x2, x3) [m, m, rad]."""
    theta0: float | None = -30.0
    """θ(0) [m]; None: the minimum-distance initialisation (5.7)."""
    terminal: Terminal = Terminal.ZERO_PATH
    """The terminal constraint: zero path (Corollary 5.1) or none (`Terminal`)."""
    end_penalty: CarEndPenalty = CarEndPenalty.E1
    """The end penalty E1, E2 or E1 + E2 of (5.12b) (`CarEndPenalty`)."""
    eta1: float = CAR_E1.eta
    """E1(θ) = -η1 θ."""
    eta2: float = CAR_E2.eta / 2
    """E2(θ) = η2 θ² (η/2 of (5.12b) with k = 2)."""
    lam: float = CAR_LAMBDA
    """λ of the timing law θ' = -λθ + v [1/s]."""
    horizon: float = 1.0
    """T_p [s]."""
    period: float = 0.05
    """δ [s]."""
    intervals: int = 20
    """OCP intervals (inputs piecewise constant on T_p / intervals = δ)."""
    q_hat: tuple[float, ...] = tuple(np.diag(CAR_Q_HAT).tolist())
    """Q^ = 8 diag(1e4, 1e5, 1e4, 1/16) on (x - p(θ), θ)."""
    r: tuple[float, float, float] = tuple(np.diag(CAR_R).tolist())
    """R on (u - ũ, v)."""
    u_offset: tuple[float, float] = tuple(car_input_offset().tolist())
    """ũ = (0, u2E(0)) ≈ (0, -0.0288)."""
    v_max: float = 6.0
    """V = [0, v_max] on the virtual input v of θ' = -λθ + v [m/s]."""
    mode: Mode = Mode.SQP
    """Full SQP per sample or one real-time iteration (`Mode`)."""
    max_iterations: int = 50
    """SQP iterations per sample at most (a real-time iteration takes one)."""
    time_limit: float | None = None
    """Wall-time budget of each sample's SQP after the first [s] (`SQPOptions.time_limit`;
    None: none)."""
    active_set: bool = False
    """Each QP first solved on the active set of the QP before, checked against the full
    QP (`SQPOptions.active_set`): the car's soft bounds on θ are linear rows, which bound
    screening keeps and a guess leaves out; the real-time iteration's feedback 0.87 at the
    median, 2.3 times as long at the p99 (`benchmarks/car_mpfc.py`)."""
    multistart: bool = False
    """The first sample's SQP also from the rollouts under the corners of the input box,
    the best plan applied (`MPFC` ``multistart``). From x0 = (-20, 5, 1.5), facing away
    from the path, the cold start's SQP keeps the car at rest (a local minimum) for good;
    with the multistart it turns, reaches the path and its end (README, "Far from the
    path"). Without a terminal constraint and with T_p = 1 s, rest is the OCP's best
    plan among them (turning costs path error within T_p): the car does not turn."""
    duration: float = 20.0
    """Simulated time [s]."""
    model: str = "hand_written"
    """The OCP's prediction model: "hand_written" (`CarModel`) or "symbolic" (the same
    (5.13) as a `SymbolicPlantModel`, `car_symbolic_model`). The simulated car is `Car`."""
    measurement_noise: tuple[float, ...] = ()
    """Standard deviation of the noise on each measured state (empty: none; see
    `drake_mpfc.scenarios.path_following.Faults`)."""
    input_bias: tuple[float, ...] = ()
    """A constant added to each input the plant receives (empty: none)."""
    delay: bool = False
    """The input computed at t_k is applied at t_{k+1}."""
    seed: int = 0
    """Seed of the measurement noise."""

    def __post_init__(self):
        check_time_limit(self.time_limit)
        check_flag(self.active_set, "active_set")
        check_flag(self.multistart, "multistart")
        check_prediction_model(self.model)
        check_faults(self, 3, 2)
        check_sampling(self.period, self.horizon, self.intervals)
        if not (np.isfinite(self.lam) and self.lam > 0):
            raise ValueError(f"lam (λ of θ' = -λθ + v) must be positive and finite, got "
                             f"{self.lam}")
        if not (np.isfinite(self.v_max) and self.v_max > 0):
            raise ValueError(f"v_max must be positive and finite, got {self.v_max}")
        if len(self.x0) != 3 or not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0 must be 3 finite numbers, got {self.x0}")
        if self.theta0 is not None and not -30.0 <= self.theta0 <= 0.0:
            raise ValueError(f"theta0 must lie in the path's domain [-30, 0], got {self.theta0}")
        if self.eta1 <= 0 or self.eta2 <= 0:
            raise ValueError("end penalty weights must be positive")
        if self.duration <= 0:
            raise ValueError("duration must be positive")


def end_penalty(config: Config) -> EndPenalty:
    """E1(θ) = -η1 θ, E2(θ) = η2 θ² (5.12b with k = 1, 2), or their sum (Lemma 5.1)."""
    e1, e2 = PowerEndPenalty(config.eta1, 1), PowerEndPenalty(2.0 * config.eta2, 2)
    return {CarEndPenalty.E1: e1, CarEndPenalty.E2: e2,
            CarEndPenalty.E1_E2: SumOfEndPenalties((e1, e2))}[config.end_penalty]


def problem(config: Config) -> MPFCProblem:
    plant = CarModel() if config.model == "hand_written" else car_symbolic_model()
    return MPFCProblem(
        plant=plant, path=car_path(), timing=FirstOrderTimingLaw(config.lam),
        Q=np.diag(config.q_hat), R=np.diag(config.r), horizon=config.horizon,
        intervals=config.intervals, u_offset=np.array(config.u_offset),
        v_bounds=(0.0, config.v_max),
        terminal=ZeroTerminalConstraint() if config.terminal is Terminal.ZERO_PATH else None,
        end_penalty=end_penalty(config),
        # Unit scales, as the thesis's runs were made with: the car's states have no
        # bounds to derive scales from, and the derived ones of θ, u and v would change
        # the SQP's iterates (and the metrics).
        state_scale=np.ones(4), input_scale=np.ones(3))


def controller(config: Config) -> MPFC:
    # The Newton-type Hessian: far from the path (heading off by 1 rad) the curvature of
    # the car's kinematics decides whether the first samples converge.
    return mpfc_controller(problem(config), config.period, config.mode, config.max_iterations,
                           hessian="exact", time_limit=config.time_limit,
                           active_set=config.active_set, multistart=config.multistart)


@dataclass
class Handles:
    diagram: object
    plant: Car
    loop: PathFollowingLoopHandles
    theta0: float = field(default=0.0)


@config_errors
def build(config: Config) -> Handles:
    """Car + timing law + MPFC + loggers in one Diagram."""
    builder = DiagramBuilder()
    car = builder.AddNamedSystem("car", Car(x0=config.x0))
    ctrl = controller(config)
    theta0 = (ctrl.problem.path.closest_parameter(np.array(config.x0))
              if config.theta0 is None else config.theta0)
    loop = AddPathFollowingLoop(builder, car.get_state_output_port(),
                                car.get_control_input_port(), ctrl, [theta0],
                                faults=Faults.of(config))
    diagram = builder.Build()
    diagram.set_name("car_mpfc")
    return Handles(diagram, car, loop, theta0)


def run(config: Config = Config(), out_dir=None, duration=None, progress=True) -> Result:
    """Simulate one closed loop; with ``out_dir``: the block diagram and the figures of
    this run (plane and signals, Figs. 5.3 and 5.4)."""
    h = build(config)
    sim, error = simulate_to_failure(h.diagram, None, config.duration if duration is None
                                     else duration, progress, label="car_mpfc")
    logs = collect_logs(h.loop, sim.get_context())
    metrics = path_following_metrics("car_mpfc", h.loop.controller, logs, error)
    metrics["theta0"] = h.theta0
    metrics["faults"] = fault_metrics(h.loop.faults, config, logs)
    result = Result(metrics, logs, h.diagram)
    if out_dir is not None:
        from drake_mpfc.viz.diagram import render_diagram

        render_diagram(h.diagram, f"{out_dir}/diagram.svg")
        result.figures = draw_figures({config.end_penalty.value: logs}, out_dir)
    return result


def exact_path_following_data():
    """The data of Fig. 5.3, the exact path-following inputs for v = 0 over 3000 s, and of
    Fig. 5.4, (θ, F, (dE1/dθ·g, dE2/dθ·g)) along the path (`drake_mpfc.thesis.car`)."""
    from drake_mpfc.thesis.car import car_fig_5_3_data, car_fig_5_4_data

    return car_fig_5_3_data(np.linspace(0.0, 3000.0, 1500)), car_fig_5_4_data()


def draw_figures(runs: dict, out_dir) -> list:
    """Plane and signals of ``runs`` ({label: logs}), Figs. 5.3 and 5.4, into ``out_dir``."""
    from drake_mpfc.viz.figures import car_mpfc as draw

    return (draw.closed_loops(car_path(), runs, out_dir)
            + draw.exact_path_following(*exact_path_following_data(), out_dir))


def figures(out_dir, config: Config | None = None, duration=None) -> list:
    """Figs. 5.3-5.5: exact inputs, the (5.12a) terms, closed loops with E1 and with E2.

    Runs two closed loops from ``config`` (default: the thesis's), one per end penalty,
    over ``duration`` (default: ``config.duration``).
    """
    config = Config() if config is None else config
    penalties = with_progress((CarEndPenalty.E1, CarEndPenalty.E2),
                              "car_mpfc figures: closed loop", lambda p: f"end penalty {p.value}")
    runs = {p.value: run(replace(config, end_penalty=p), duration=duration).logs
            for p in penalties}
    progress_note("car_mpfc figures: drawing")
    return draw_figures(runs, out_dir)
