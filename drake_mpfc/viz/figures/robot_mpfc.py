"""Figures of the robot's output MPFC (Section 5.2.2): Figs. 5.7 and 5.8."""

from __future__ import annotations

import numpy as np

from drake_mpfc.viz.plots import save, subplots


def closed_loop(path, logs: dict, out_dir) -> list:
    """Fig. 5.7: q with p(θ), q' with bounds, z and v, torques with bounds.

    ``logs`` of one closed loop (`drake_mpfc.scenarios.path_following.collect_logs`);
    the joints are drawn on the path's 2π-branch (``branch_offset``).
    """
    t, x, z = logs["t"], logs["x"] + logs["branch_offset"], logs["z"]
    ref = path(np.clip(z[:, 0], *path.domain))
    fig, ax = subplots(2, 2, figsize=(10, 6))
    for i, c in enumerate(("C0", "C1")):
        ax[0, 0].plot(t, x[:, 2 + i], c, label=f"q{i + 1}'")
        ax[0, 1].plot(t, x[:, i], c, label=f"q{i + 1}")
        ax[0, 1].plot(t, ref[:, i], c + "--", lw=1, label=f"p{i + 1}(θ)")
        ax[1, 1].plot(t, logs["u"][:, i], c, label=f"u{i + 1}")
    for b in (-1.5 * np.pi, 1.5 * np.pi):
        ax[0, 0].axhline(b, color="k", ls="--", lw=0.8)
    for b in (-4000, 4000):
        ax[1, 1].axhline(b, color="k", ls="--", lw=0.8)
    ax[1, 0].plot(t, z[:, 0], label="z1 = θ")
    ax[1, 0].plot(t, z[:, 1], label="z2 = θ'")
    ax[1, 0].plot(t, logs["v"][:, 0] / 10, label="v / 10")
    titles = (("joint speeds [rad/s]", "joints [rad] and reference"),
              ("path state and virtual input", "torques [N m]"))
    for i in range(2):
        for j in range(2):
            ax[i, j].set_title(titles[i][j])
            ax[i, j].set_xlabel("t [s]")
            ax[i, j].legend(fontsize=7)
            ax[i, j].grid(alpha=0.3)
    return [save(fig, out_dir, "robot_fig_5_7")]


def initial_conditions(path, model, runs: list, out_dir) -> list:
    """Fig. 5.8: closed loops from several initial conditions in the joint plane and, by
    ``model.tool_position``, in Cartesian space; ``runs`` is a list of logs."""
    th = np.linspace(*path.domain, 400)
    fig, ax = subplots(1, 2, figsize=(11, 4.5))
    ax[0].plot(*path(th).T, "k--", lw=1.2, label="path p(θ)")
    ax[1].plot(*model.tool_position(path(th)).T, "k--", lw=1.2, label="path image")
    for lg in runs:
        q = lg["x"][:, :2] + lg["branch_offset"][:2]
        ax[0].plot(*q.T, lw=1)
        ax[0].annotate("", xy=q[len(q) // 20], xytext=q[0],
                       arrowprops=dict(arrowstyle="->", color="k"))
        ax[1].plot(*model.tool_position(q).T, lw=1)
    ax[0].set_xlabel("q1 [rad]")
    ax[0].set_ylabel("q2 [rad]")
    ax[1].set_xlabel("tool x [m]")
    ax[1].set_ylabel("tool z [m]")
    ax[1].set_aspect("equal")
    for a in ax:
        a.legend()
        a.grid(alpha=0.3)
    return [save(fig, out_dir, "robot_fig_5_8")]
