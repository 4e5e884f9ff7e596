"""Figures of the arm's Cartesian tool path (output MPFC with the nonlinear output (5.21g))."""

from __future__ import annotations

import numpy as np

from drake_mpfc.viz.loop_plots import draw_inputs, draw_path, draw_path_error, draw_path_state
from drake_mpfc.viz.plots import save, subplots


def closed_loop(path, tool, logs: dict, torque_limit: float, out_dir) -> list:
    """Tool-space error |h(q) - p(θ)| (log scale), θ and θ', torques against their bounds,
    and the tool in its plane with the path (the panels of `plot_loop`); ``tool(x)`` is
    the output map h."""
    fig, ax = subplots(2, 2, figsize=(10, 6.5))
    draw_path_error(ax[0, 0], {"t": logs["t"], "path_error": logs["tool_error"]})
    ax[0, 0].axhline(1e-3, color="k", ls=":", lw=0.8, label="1 mm")
    ax[0, 0].set_title("tool-space error |h(q) - p(θ)| [m]")
    draw_path_state(ax[0, 1], logs)
    draw_inputs(ax[1, 0], logs, (-torque_limit, torque_limit))
    ax[1, 0].set_title("torques [N m] and their bounds")
    draw_path(ax[1, 1], {"y": tool(logs["x"])}, path(np.linspace(*path.domain, 400)))
    ax[1, 1].set(title="tool in the arm's plane [m]", xlabel="x", ylabel="z")
    for a in ax.flat:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    return [save(fig, out_dir, "arm_cartesian_closed_loop")]


def initial_conditions(path, tool, runs: list, out_dir) -> list:
    """The tool's paths from several initial conditions (``runs``: a list of logs)."""
    th = np.linspace(*path.domain, 400)
    fig, ax = subplots(1, 2, figsize=(11, 4.5))
    ax[0].plot(*path(th).T, "k--", lw=1.2, label="path p(θ)")
    for lg in runs:
        y = tool(lg["x"])
        ax[0].plot(*y.T, lw=1)
        ax[0].plot(*y[0], "ko", ms=3)
        ax[1].semilogy(lg["t"], np.maximum(lg["tool_error"], 1e-12), lw=1)
    ax[0].set_xlabel("tool x [m]")
    ax[0].set_ylabel("tool z [m]")
    ax[0].set_aspect("equal")
    ax[0].legend()
    ax[1].set_xlabel("t [s]")
    ax[1].set_title("tool-space error [m]")
    for a in ax:
        a.grid(alpha=0.3)
    return [save(fig, out_dir, "arm_cartesian_initial_conditions")]
