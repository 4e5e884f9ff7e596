"""Path followability of the ship: zero dynamics and exact path-following inputs (Section 4.3.2).

The augmented ship (4.37) with θ'' = v is in transverse normal form on the
zero-path-error manifold; its zero dynamics (4.45a) in η = (θ, x3) are singular on
δ(x3, θ) = 0 (4.40). The run computes the phase portrait (Fig. 4.3) with the forward
and backward oscillations, the nominal solution with u_P, v_P of (4.47) (Fig. 4.4), and
checks them against the full ship: the 4-state model simulated by Drake under u_P
from a point on the manifold stays on the path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_mpfc.plants.ship import Ship, ShipModel
from drake_mpfc.thesis.ship import ShipPathFollowing, ship_path

from .base import Result

THESIS_SECTION = "4.3.2"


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
        result.figures = plot(analysis, nominal, out_dir)
    return result


def plot(analysis, nominal, out_dir) -> list:
    """Fig. 4.3 (phase portrait with δ = 0 and both oscillations) and Fig. 4.4."""
    from drake_mpfc.viz.plots import pyplot, save

    plt = pyplot()
    pp = analysis.phase_portrait()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    TH, X3 = np.meshgrid(pp.theta, pp.x3)
    # directions in the plot's own scale (θ spans km, x3 radians), unit length
    span = np.array([np.ptp(pp.theta), np.ptp(pp.x3)])
    d = pp.field / span
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    ax.quiver(TH, X3, d[..., 0] * span[0] / 50, d[..., 1] * span[1] / 50, angles="xy",
              scale_units="xy", scale=1.0, color="0.65", width=0.0018)
    for k, curve in enumerate(pp.singular_curves):
        ax.plot(curve[:, 0], curve[:, 1], "k--", lw=1, label="δ = 0" if k == 0 else None)
    ax.plot(*pp.forward_cycle.T, "C0", lw=2, label="forward oscillation (δ > 0)")
    ax.plot(*pp.backward_cycle.T, "C3", lw=2, label="backward oscillation (δ < 0)")
    for _, eta, sign in pp.trajectories:
        ax.plot(*eta.T, "C0" if sign > 0 else "C3", lw=0.7, alpha=0.7)
    ax.set_xlim(pp.theta[0], pp.theta[-1])
    ax.set_ylim(pp.x3[0], pp.x3[-1])
    ax.set_xlabel("θ [m]")
    ax.set_ylabel("x3 [rad]")
    ax.legend(fontsize=7, loc="upper right")
    paths = [save(fig, out_dir, "ship_fig_4_3")]
    fig, ax = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    ax[0].plot(nominal.t, nominal.eta[:, 0] / 1e3, label="θ [km]")
    ax[0].plot(nominal.t, nominal.eta[:, 1], label="x3 [rad]")
    ax[1].plot(nominal.t, nominal.u)
    ax[1].set_ylabel("u_P [rad]")
    ax[2].plot(nominal.t, nominal.v)
    ax[2].set_ylabel("v_P [m/s²]")
    ax[2].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    paths.append(save(fig, out_dir, "ship_fig_4_4"))
    return paths


def figures(out_dir) -> list:
    """Figs. 4.3 and 4.4 (no closed loop needed)."""
    analysis = ShipPathFollowing()
    return plot(analysis, analysis.nominal_solution(), out_dir)
