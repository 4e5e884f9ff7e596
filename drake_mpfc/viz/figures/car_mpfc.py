"""Figures of the car's MPFC (Section 5.1.4): Figs. 5.2-5.5."""

from __future__ import annotations

import numpy as np

from drake_mpfc.viz.plots import save, signal_panels, subplots


def closed_loops(path, runs: dict, out_dir) -> list:
    """x1-x2 plane with the path (Fig. 5.2/5.5 top) and θ, v, u1, u2 (Fig. 5.5 bottom).

    ``runs`` maps a label (the end penalty) to the logs of a closed loop
    (`drake_mpfc.scenarios.path_following.collect_logs`).
    """
    th = np.linspace(*path.domain, 600)
    fig, ax = subplots(figsize=(9, 3.2))
    ax.plot(path(th)[:, 0], path(th)[:, 1], "k--", lw=1, label="path p(θ)")
    for label, logs in runs.items():
        line, = ax.plot(logs["x"][:, 0], logs["x"][:, 1], label=f"car, {label}")
        # the start, marked: a car that never moves draws no line
        ax.plot(logs["x"][0, 0], logs["x"][0, 1], "o", ms=4, color=line.get_color())
    ax.set_xlabel("x1 [m]")
    ax.set_ylabel("x2 [m]")
    ax.set_aspect("equal")
    ax.legend(loc="best")
    paths = [save(fig, out_dir, "car_plane")]
    series = {label: {"theta": (lg["t"], lg["z"][:, 0]), "v": (lg["t"], lg["v"][:, 0]),
                      "u1": (lg["t"], lg["u"][:, 0]), "u2": (lg["t"], lg["u"][:, 1])}
              for label, lg in runs.items()}
    fig = signal_panels(series, [("θ", "theta", [0.0]), ("v", "v", [0.0, 6.0]),
                                 ("u1 [m/s]", "u1", [0.0, 6.0]),
                                 ("u2 [rad]", "u2", [-0.63, 0.63])])
    paths.append(save(fig, out_dir, "car_signals"))
    return paths


def exact_path_following(trajectory, penalty_terms, out_dir) -> list:
    """Fig. 5.3 (exact path-following inputs for v = 0) and Fig. 5.4 (F and dE_k/dθ·g).

    ``trajectory`` has ``t`` and ``u`` (the inputs over time), ``penalty_terms`` is
    (θ, F(θ), (dE1/dθ·g, dE2/dθ·g)) along the path.
    """
    fig, ax = subplots(1, 2, figsize=(10, 3.2))
    for i, (label, bound) in enumerate((("u1 [m/s]", (0.0, 6.0)), ("u2 [rad]", (-0.63, 0.63)))):
        ax[i].plot(trajectory.t, trajectory.u[:, i])
        for b in bound:
            ax[i].axhline(b, color="k", ls="--", lw=0.8)
        ax[i].set_xlabel("t [s]")
        ax[i].set_ylabel(label)
        ax[i].grid(alpha=0.3)
    fig.suptitle("exact path-following inputs, v = 0 (Fig. 5.3)")
    paths = [save(fig, out_dir, "car_fig_5_3")]
    theta, F, rates = penalty_terms
    fig, ax = subplots(figsize=(6.5, 3.4))
    ax.plot(theta, F, "k", label="F along the path")
    for rate, label in zip(rates, ("E1 = -1900 θ", "E2 = 225 θ²")):
        ax.plot(theta, rate, label=f"dE/dθ · g, {label}")
        ax.plot(theta, rate + F, ls=":", label=f"(5.12a) left side, {label}")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("θ")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.suptitle("stage cost and end-penalty rate along the path (Fig. 5.4)")
    paths.append(save(fig, out_dir, "car_fig_5_4"))
    return paths
