"""Figures of the Van de Vusse feedforward (Section 4.4.2): Figs. 4.6-4.8."""

from __future__ import annotations

import numpy as np

from drake_mpfc.viz.plots import new_figure, save, subplots

PATHS = ("P1", "P2")


def stationary_surface(surface, paths: dict, out_dir):
    """Fig. 4.6: the stationary c_B over (T, y2) with the paths on it.

    ``surface`` is (T, y2, c_B) on a grid, ``paths`` {name: (T, y2, c_B)} along each path.
    """
    fig = new_figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(*surface, cmap="viridis", alpha=0.6, lw=0)
    for name, style in (("P1", "r-"), ("P2", "k-")):
        ax.plot(*paths[name], style, lw=3, label=name)
    ax.set_xlabel("T [°C]")
    ax.set_ylabel("y2 = (c_In - c_A)/c_B")
    ax.set_zlabel("stationary c_B [mol/l]")
    ax.legend()
    return save(fig, out_dir, "vdv_fig_4_6")


def along_the_paths(logs: dict, out_dir):
    """Fig. 4.7: steady states along the paths (black) and the optimised x, u (red) over θ;
    ``logs`` of `drake_mpfc.scenarios.vdv_feedforward.run`."""
    fig, axes = subplots(2, 4, figsize=(14, 5.5))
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
    return save(fig, out_dir, "vdv_fig_4_7")


def over_time(logs: dict, out_dir):
    """Fig. 4.8: P1 then P2 over time; plan (lines) and Drake's simulation (dots), and the
    simulated path error."""
    fig, axes = subplots(3, 2, figsize=(11, 7.5))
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
    return save(fig, out_dir, "vdv_fig_4_8")
