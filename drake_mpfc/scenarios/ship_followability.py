"""Path followability of the ship: zero dynamics and exact path-following inputs (Section 4.3.2).

The augmented ship (4.37) with θ'' = v is in transverse normal form on the
zero-path-error manifold; its zero dynamics (4.45a) in η = (θ, x3) are singular on
δ(x3, θ) = 0 (4.40). The run computes the nominal solution with u_P, v_P of (4.47)
(Fig. 4.4) and checks it against the full ship: the 4-state model simulated by Drake
under u_P from a point on the manifold stays on the path. The figures add the phase
portrait (Fig. 4.3) with the forward and backward oscillations.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_mpfc.plants.ship import Ship, ShipModel
from drake_mpfc.thesis.ship import ShipPathFollowing, ship_path

from .base import Result

THESIS_SECTION = "4.3.2"

METRICS: dict[str, str] = {
    "scenario": "the scenario's name",
    "sim_time": "length of the nominal solution [s]",
    "max_path_error": "largest distance of the simulated ship from the path with u_P [m]",
    "max_abs_u_P": "largest |u_P| of the exact path-following input (4.47) [rad]",
    "max_abs_v_P": "largest |v_P| of the exact path-following virtual input [m/s²]",
    "min_delta": "smallest δ(x3, θ) of (4.40) along the nominal solution (> 0: regular)",
    "theta_final": "θ at the end of the nominal solution [m]",
}
"""The keys of this scenario's metrics.json (nested records as ``outer.inner``)."""


@dataclass(frozen=True)
class Config:
    duration: float = 2000.0
    """Length of the nominal solution [s] (Fig. 4.4)."""
    samples: int = 4001
    """Samples of the nominal solution (u_P is applied as a cubic spline through them)."""

    def __post_init__(self):
        if not self.duration > 0 or self.samples < 10:
            raise ValueError("need duration > 0 and samples >= 10")


def build(config: Config):
    """The ship driven by the feedforward u_P(t) of the nominal solution."""
    analysis = ShipPathFollowing()
    nominal = analysis.nominal_solution(t_final=config.duration, num=config.samples)
    x0, _ = analysis.inverse(np.zeros(4), nominal.eta[0])  # on the manifold: ξ = 0
    builder = DiagramBuilder()
    ship = builder.AddNamedSystem("ship", Ship(x0=np.ravel(x0)))
    u = PiecewisePolynomial.CubicShapePreserving(nominal.t, nominal.u[None, :], True)
    source = builder.AddNamedSystem("u_P", TrajectorySource(u))
    builder.Connect(source.get_output_port(), ship.get_control_input_port())
    log = LogVectorOutput(ship.get_state_output_port(), builder, 1.0)
    return builder.Build(), log, analysis, nominal


def run(config: Config = Config(), out_dir=None, duration=None, progress=True) -> Result:
    """Simulate the ship under u_P; the path error measures the followability analysis."""
    if duration is not None:
        config = Config(duration=duration, samples=config.samples)
    diagram, log, analysis, nominal = build(config)
    sim = Simulator(diagram)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    sim.AdvanceTo(nominal.t[-1])
    data = log.FindLog(sim.get_context())
    theta = np.interp(data.sample_times(), nominal.t, nominal.eta[:, 0])
    y = ShipModel().h(data.data().T)
    errors = np.linalg.norm(y - ship_path(theta1=1e6)(theta), axis=1)
    metrics = {
        "scenario": "ship_followability",
        "sim_time": float(nominal.t[-1]),
        "max_path_error": float(errors.max()),
        "max_abs_u_P": float(np.abs(nominal.u).max()),
        "max_abs_v_P": float(np.abs(nominal.v).max()),
        "min_delta": float(nominal.delta.min()),
        "theta_final": float(nominal.eta[-1, 0]),
    }
    logs = {"t": nominal.t, "eta": nominal.eta, "u_P": nominal.u, "v_P": nominal.v,
            "theta_dot": nominal.theta_dot, "path_error": errors}
    result = Result(metrics, logs, diagram)
    if out_dir is not None:
        result.figures = draw_figures(analysis, nominal, out_dir)
    return result


def draw_figures(analysis: ShipPathFollowing, nominal, out_dir) -> list:
    """Fig. 4.3 (the phase portrait of ``analysis``) and Fig. 4.4 (``nominal``)."""
    from drake_mpfc.viz.figures import ship_followability as draw

    return [draw.phase_portrait(analysis.phase_portrait(), out_dir),
            draw.nominal_solution(nominal, out_dir)]


def figures(out_dir, config: Config | None = None, duration=None) -> list:
    """Figs. 4.3 and 4.4: the phase portrait and the nominal solution over ``duration``
    (default: ``config.duration``) with ``config.samples`` samples; no simulation needed."""
    config = Config() if config is None else config
    if duration is not None:
        config = replace(config, duration=float(duration))
    analysis = ShipPathFollowing()
    return draw_figures(analysis, analysis.nominal_solution(t_final=config.duration,
                                                            num=config.samples), out_dir)
