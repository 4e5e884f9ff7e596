"""Figures of the ship's output MPFC (Section 5.2.3): Figs. 5.9-5.11."""

from __future__ import annotations

import numpy as np

from drake_mpfc.viz.plots import save, subplots


def all_figures(data, out_dir) -> list:
    """Figs. 5.9, 5.10 and 5.11 of ``data`` (`drake_mpfc.scenarios.ship_mpfc.FigureData`)."""
    return [plane(data, out_dir), inputs(data, out_dir), headings(data, out_dir)]


def plane(data, out_dir):
    """Fig. 5.9: the runs in the plane, the whole run and its first part enlarged with the
    headings every 30 s over the first 4 min."""
    fig, axes = subplots(2, 1, figsize=(11, 7), gridspec_kw={"height_ratios": [1, 1.6]})
    for ax, th_end in zip(axes, (data.theta[-1], data.zoom)):
        ax.plot(*data.path_points[data.theta <= th_end].T, "k--", lw=1, label="path p(θ)")
        for i, (label, lg) in enumerate(data.runs.items()):
            x = lg["x"][lg["x"][:, 0] <= th_end + 500.0]
            ax.plot(x[:, 0], x[:, 1], f"C{i}", lw=1.2, label=label)
            if ax is axes[1]:
                k = np.searchsorted(lg["t"], np.arange(0.0, 240.0, 30.0))
                h = lg["x"][k[k < lg["t"].size]]
                h = h[h[:, 0] <= th_end + 500.0]
                ax.quiver(h[:, 0], h[:, 1], np.cos(h[:, 2]), np.sin(h[:, 2]), color="k",
                          width=0.0025, scale=35, zorder=3)
        ax.set_xlabel("x1 [m]")
        ax.set_ylabel("x2 [m]")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="upper right", ncols=2)
    return save(fig, out_dir, "ship_fig_5_9")


def inputs(data, out_dir):
    """Fig. 5.10: u and v over θ against u_P, v_P (4.47) along the loops' own (θ, x3) and
    along the nominal solution."""
    fig, ax = subplots(1, 2, figsize=(11, 3.8))
    for i, (label, (theta, u, v, theta_e, u_p, v_p)) in enumerate(data.inputs.items()):
        ax[0].step(theta, u, f"C{i}", where="pre", lw=1, label=f"u, {label}")
        ax[1].step(theta, v, f"C{i}", where="pre", lw=1, label=f"v, {label}")
        ax[0].plot(theta_e, u_p, "r.", ms=1.5, label="u_P (4.47) on the loop's (θ, x3)"
                   if i == 0 else None)
        ax[1].plot(theta_e, v_p, "r.", ms=1.5, label="v_P (4.47) on the loop's (θ, x3)"
                   if i == 0 else None)
    theta, _, u_nominal, v_nominal = data.nominal
    ax[0].plot(theta, u_nominal, "k:", lw=0.8, label="nominal u_P")
    ax[1].plot(theta, v_nominal, "k:", lw=0.8, label="nominal v_P")
    for a, b, name in ((ax[0], data.u_max, "u [rad]"), (ax[1], data.v_bound, "v [m/s²]")):
        a.axhline(b, color="k", ls="--", lw=0.8)
        a.axhline(-b, color="k", ls="--", lw=0.8)
        a.set_ylim(-1.3 * b, 1.3 * b)
        a.set_xlabel("θ")
        a.set_ylabel(name)
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    return save(fig, out_dir, "ship_fig_5_10")


def headings(data, out_dir):
    """Fig. 5.11: each run's (θ, x3), x3 on the branch it ends on, with the nominal
    solution of the zero dynamics (4.45a) and the singular set δ = 0."""
    fig, ax = subplots(figsize=(11, 4.2))
    for k, c in enumerate(data.singular_curves):
        ax.plot(data.theta, c, "k-.", lw=0.8, label="δ(x3, θ) = 0" if k == 0 else None)
    theta, x3, _, _ = data.nominal
    ax.plot(theta, x3, "r", lw=2, label="nominal zero dynamics (4.45a)")
    for i, (theta, x3) in enumerate(data.headings.values()):
        ax.plot(theta, x3, "C0", lw=1, label="MPFC" if i == 0 else None)
        ax.plot(theta[0], x3[0], "C0o", ms=4)
    ax.set_ylim(*data.heading_range)
    ax.set_xlabel("θ")
    ax.set_ylabel("x3 [rad]")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    return save(fig, out_dir, "ship_fig_5_11")
