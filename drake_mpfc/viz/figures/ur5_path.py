"""Figures of the UR5 drawing a circle at a prescribed tool speed (output MPFC in 3-D)."""

from __future__ import annotations

import numpy as np

from drake_mpfc.viz.loop_plots import draw_path_error
from drake_mpfc.viz.plots import save, subplots


def closed_loop(logs: dict, speed: float, torque_limits, speed_limits, out_dir) -> list:
    """Tool error |h(q) - p(θ)| (log scale), tool speed |J(q) q'| against the reference,
    the joint torques and the joint speeds as fractions of their limits."""
    t = logs["t"]
    fig, ax = subplots(2, 2, figsize=(11, 6.5))
    draw_path_error(ax[0, 0], {"t": t, "path_error": logs["tool_error"]})
    ax[0, 0].axhline(1e-3, color="k", ls=":", lw=0.8, label="1 mm")
    ax[0, 0].set_title("tool error |h(q) - p(θ)| [m]")
    ax[0, 1].plot(t, logs["tool_speed"], "C2", label="|J(q) q'|")
    ax[0, 1].plot(t, logs["z"][:, 1], "C0--", lw=0.8, label="θ'")
    ax[0, 1].axhline(speed, color="k", ls=":", lw=0.8, label=f"reference {speed:g} m/s")
    ax[0, 1].set_title("tool speed [m/s]")
    u = logs["sample_u"] / np.asarray(torque_limits)
    for i in range(u.shape[1]):
        ax[1, 0].step(logs["sample_t"], u[:, i], where="post", lw=0.9, label=f"u{i + 1}")
    w = logs["x"][:, u.shape[1]:] / np.asarray(speed_limits)
    for i in range(w.shape[1]):
        ax[1, 1].plot(t, w[:, i], lw=0.9, label=f"q{i + 1}'")
    for a, name in ((ax[1, 0], "joint torques / effort limits"),
                    (ax[1, 1], "joint speeds / speed limits")):
        for b in (-1.0, 1.0):
            a.axhline(b, color="k", ls="--", lw=0.8)
        a.set_ylim(-1.1, 1.1)
        a.set_title(name)
    for a in ax.flat:
        a.grid(alpha=0.3)
        a.legend(fontsize=7, ncol=2)
        a.set_xlabel("t [s]")
    return [save(fig, out_dir, "ur5_path_closed_loop")]
