"""Figures of the ship's path followability (Section 4.3.2): Figs. 4.3 and 4.4."""

from __future__ import annotations

import numpy as np

from drake_mpfc.viz.plots import save, subplots


def phase_portrait(portrait, out_dir):
    """Fig. 4.3: the zero dynamics (4.45a) in the (θ, x3) plane with δ = 0 and both
    oscillations; ``portrait`` a `drake_mpfc.thesis.ship.PhasePortrait`."""
    pp = portrait
    fig, ax = subplots(figsize=(8, 4.5))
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
    return save(fig, out_dir, "ship_fig_4_3")


def nominal_solution(nominal, out_dir):
    """Fig. 4.4: θ, x3, u_P and v_P over time along the nominal solution ``nominal`` (a
    `drake_mpfc.thesis.ship.NominalSolution`)."""
    fig, ax = subplots(3, 1, figsize=(8, 6), sharex=True)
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
    return save(fig, out_dir, "ship_fig_4_4")
