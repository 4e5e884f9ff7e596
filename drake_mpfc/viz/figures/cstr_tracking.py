"""Figures of the CSTR's tracking NMPC (Section 3.5.5): Figs. 3.4-3.6."""

from __future__ import annotations

import numpy as np

from drake_mpfc.viz.plots import save, subplots


def all_figures(data, out_dir) -> list:
    """Figs. 3.4, 3.5 and 3.6 of ``data`` (`drake_mpfc.scenarios.cstr_tracking.FigureData`)."""
    return [reference(data, out_dir), level_sets(data, out_dir), closed_loops(data, out_dir)]


def reference(data, out_dir):
    """Fig. 3.4: the reference and the reference input."""
    fig, ax = subplots(3, 1, figsize=(7, 6), sharex=True)
    x_ref, u_ref = data.reference_x, data.reference_u
    for a, y, label in zip(ax, (x_ref[:, 0], x_ref[:, 1], u_ref[:, 0]),
                           ("c_A,r [mol/l]", "T_r [K]", "T_C,r [K]")):
        a.plot(data.reference_t, y)
        a.axvline(data.transition, color="k", ls=":", lw=0.8)  # end of the transition
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[-1].set_xlabel("t [min]")
    return save(fig, out_dir, "cstr_fig_3_4_reference")


def level_sets(data, out_dir):
    """Fig. 3.5: π, π~ over t, the volumes of the level sets against the largest constant
    level, and the level sets along the reference in the c_A-T plane."""
    fig, ax = subplots(1, 3, figsize=(15, 4.2))
    ax[0].plot(data.level_t, data.pi, "r", label="π(t), LP (3.39)")
    ax[0].plot(data.level_t, data.pi_tilde, "b", label="π~(t), (3.44)")
    ax[0].axhline(data.constant_level, color="k", ls=":", label="largest constant level c")
    ax[0].set_xlabel("t [min]")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    ax[1].semilogy(data.volume_t, data.volume_time_varying, "b", label="vol L~_t")
    ax[1].semilogy(data.volume_t, data.volume_constant, "k:", label="vol {V <= c²}")
    ax[1].set_xlabel("t [min]")
    ax[1].set_title(f"mean volume ratio {data.volume_ratio_mean:.2f}")
    ax[1].legend()
    ax[1].grid(alpha=0.3)
    x_plane = data.plane_reference
    ax[2].plot(x_plane[:, 0], x_plane[:, 1], "k", lw=1.2, label="reference")
    for k, pair in enumerate(data.ellipses):
        for pts, color, name in zip(pair, ("r", "b"), ("L_t", "L~_t")):
            ax[2].plot(pts[:, 0], pts[:, 1], color, lw=0.8, label=name if k == 0 else None)
    ax[2].set_xlabel("c_A [mol/l]")
    ax[2].set_ylabel("T [K]")
    ax[2].legend()
    ax[2].grid(alpha=0.3)
    return save(fig, out_dir, "cstr_fig_3_5_level_sets")


def closed_loops(data, out_dir):
    """Fig. 3.6: the closed loops from every initial state, 2-DoF left, NMPC right, with
    the reference, the terminal tube and the constraints."""
    t, tube = data.t, data.tube
    (c_lo, c_hi), (T_lo, T_hi) = data.state_bounds
    fig, ax = subplots(4, 2, figsize=(12, 10), sharex=True)
    for j, kind in enumerate(("two_dof", "nmpc")):
        x, u = data.loops[kind]
        rows = ((x[..., 0], data.x_r[:, 0], tube[:, 0], (c_lo, c_hi), "c_A [mol/l]"),
                (x[..., 1], data.x_r[:, 1], tube[:, 1], (T_lo, T_hi), "T [K]"),
                (x[..., 1] - data.x_r[:, 1:2], 0 * t, tube[:, 1], None, "T - T_r [K] (zoom)"),
                (u[..., 0], data.u_r[:, 0], None, data.input_bounds, "T_C [K]"))
        for a, (y, y_r, half, bounds, label) in zip(ax[:, j], rows):
            a.plot(t, y, lw=1)
            a.plot(t, y_r, "k--", lw=0.8)
            if half is not None:
                a.fill_between(t, y_r - half, y_r + half, color="orange", alpha=0.5, lw=0)
            if bounds is not None:
                lo, hi = bounds
                span = hi - lo
                a.axhspan(lo - span, lo, color="tab:blue", alpha=0.15, lw=0)
                a.axhspan(hi, hi + span, color="tab:blue", alpha=0.15, lw=0)
                values = np.concatenate([np.ravel(y), np.ravel(y_r)])
                a.set_ylim(min(values.min(), lo) - 0.05 * span,
                           max(values.max(), hi) + 0.05 * span)
            else:
                a.set_ylim(-2.0, 2.0)
            a.set_ylabel(label)
            a.grid(alpha=0.3)
        ax[0, j].set_title("2-DoF u = clip(K e + u_r)" if kind == "two_dof"
                           else f"NMPC (3.15), T_p = {data.horizon} min, δ = {data.period}")
        ax[-1, j].set_xlabel("t [min]")
    return save(fig, out_dir, "cstr_fig_3_6_closed_loops")
