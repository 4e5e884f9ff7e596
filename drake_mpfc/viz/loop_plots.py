"""The standard figures of a path-following closed loop, from its logs (plain arrays).

`plot_loop(logs, ...)` draws what every run shows: the path and the output, the path
error, θ and θ', the inputs against their bounds and the solve times. ``logs`` holds the
arrays of `drake_mpfc.controllers.LoopLog.logs` (a scenario's logs.npz): ``t``, ``y``,
``reference``, ``path_error``, ``z``, ``sample_t``, ``sample_u``, ``sample_v``,
``solve_ms`` and, optionally, ``preparation_ms``. Each panel is also a function of one
axis (``draw_*``), so a figure of its own can reuse them.
"""

from __future__ import annotations

import numpy as np

from .plots import save, subplots

FIGURES = ("path", "path_error", "path_state", "inputs", "solver")
"""The keys of `plot_loop`'s figures, in order."""


def draw_path(ax, logs, path_points=None) -> None:
    """A 2-D output: the path curve ``path_points`` (M, 2) dashed, the output trace y and
    its start. Any other dimension: each y_i against t with p_i(θ(t)) dashed."""
    y = np.asarray(logs["y"], dtype=float)
    if y.shape[1] == 2:
        if path_points is not None:
            ax.plot(*np.asarray(path_points, dtype=float).T, "k--", lw=1.2, label="path p(θ)")
        ax.plot(*y.T, "C2", lw=1.2, label="output y")
        ax.plot(*y[0], "C2o", ms=4, label="start")
        ax.set(xlabel="y1", ylabel="y2", aspect="equal", adjustable="datalim",
               title="path and output")
    else:
        t, ref = logs["t"], np.asarray(logs["reference"], dtype=float)
        for i in range(y.shape[1]):
            ax.plot(t, y[:, i], f"C{i % 10}", lw=1.2, label=f"y{i + 1}")
            ax.plot(t, ref[:, i], f"C{i % 10}--", lw=0.9, label=f"p{i + 1}(θ)")
        ax.set(xlabel="t", title="output and reference p(θ(t))")
    ax.legend(fontsize=7)


def draw_path_error(ax, logs) -> None:
    """|e| = |y - p(θ)| against t, log scale."""
    ax.semilogy(logs["t"], np.maximum(logs["path_error"], 1e-12), "C3", label="|y - p(θ)|")
    ax.set(xlabel="t", title="path error")


def draw_path_state(ax, logs) -> None:
    """The path state z = (θ, θ', ...) against t."""
    z = np.asarray(logs["z"], dtype=float)
    for i in range(z.shape[1]):
        ax.plot(logs["t"], z[:, i], label="θ" + "'" * i)
    ax.set(xlabel="t", title="path parameter")
    ax.legend(fontsize=7)


def _bounds(ax, bounds, n) -> None:
    """Dashed lines at the finite entries of ``bounds`` = (lower, upper), one colour per
    entry of n."""
    if bounds is None:
        return
    if hasattr(bounds, "lower"):  # a Box
        bounds = (bounds.lower, bounds.upper)
    lower, upper = (np.broadcast_to(np.asarray(b, dtype=float), (n,)) for b in bounds)
    for i in range(n):
        for b in (lower[i], upper[i]):
            if np.isfinite(b):
                ax.axhline(b, color=f"C{i % 10}", ls="--", lw=0.8)


def draw_inputs(ax, logs, bounds=None, key: str = "sample_u", name: str = "u") -> None:
    """The inputs held at each sample (a step each) and their ``bounds`` (lower, upper)."""
    u = np.asarray(logs[key], dtype=float).reshape(len(logs["sample_t"]), -1)
    for i in range(u.shape[1]):
        ax.step(logs["sample_t"], u[:, i], f"C{i % 10}", where="post", lw=1,
                label=f"{name}{i + 1}" if u.shape[1] > 1 else name)
    _bounds(ax, bounds, u.shape[1])
    ax.set(xlabel="t", title=f"{name} and its bounds" if bounds is not None else name)
    ax.legend(fontsize=7, ncol=2)


def draw_solve_times(ax, logs, period=None) -> None:
    """Per sample: the solve time or, where a preparation phase was logged (a real-time
    iteration), feedback and preparation; the period δ dotted."""
    t, solve = logs["sample_t"], logs["solve_ms"]
    preparation = logs.get("preparation_ms")
    split = preparation is not None and np.any(np.asarray(preparation) > 0)
    ax.plot(t, solve, "C0.", ms=3, label="feedback" if split else "solve")
    if split:
        ax.plot(t, preparation, "C1.", ms=3, label="preparation")
    if period is not None:
        ax.axhline(1e3 * period, color="k", ls=":", lw=0.8, label="δ")
    ax.set(xlabel="t", ylabel="ms", title="solve times")
    ax.legend(fontsize=7)


def plot_loop(logs, path_points=None, input_bounds=None, virtual_input_bounds=None,
              period=None, out_dir=None, prefix: str = "loop") -> dict:
    """The standard figures of one closed loop: {name: `matplotlib.figure.Figure`}.

    Names (`FIGURES`): "path" (`draw_path`; ``path_points`` (M, 2) samples of p for a
    2-D output), "path_error", "path_state" (θ, θ'), "inputs" (u against
    ``input_bounds`` = (lower, upper) or a Box and v against ``virtual_input_bounds``), "solver"
    (solve times; ``period`` δ [s] for reference). With ``out_dir`` each is also written
    as OUT/<prefix>_<name>.png. No pyplot: the figures belong to no backend.
    """
    missing = [k for k in ("t", "y", "reference", "path_error", "z", "sample_t",
                           "sample_u", "sample_v", "solve_ms") if k not in logs]
    if missing:
        raise KeyError(f"logs lack {', '.join(missing)} (the arrays of LoopLog.logs)")
    figures = {}
    for name, draw in (("path", lambda ax: draw_path(ax, logs, path_points)),
                       ("path_error", lambda ax: draw_path_error(ax, logs)),
                       ("path_state", lambda ax: draw_path_state(ax, logs)),
                       ("solver", lambda ax: draw_solve_times(ax, logs, period))):
        fig, ax = subplots(figsize=(5.5, 4.0 if name == "path" else 3.2))
        draw(ax)
        ax.grid(alpha=0.3)
        figures[name] = fig
    fig, (ax_u, ax_v) = subplots(2, 1, figsize=(5.5, 5.0), sharex=True)
    draw_inputs(ax_u, logs, input_bounds)
    draw_inputs(ax_v, logs, virtual_input_bounds, "sample_v", "v")
    for ax in (ax_u, ax_v):
        ax.grid(alpha=0.3)
    figures["inputs"] = fig
    figures = {name: figures[name] for name in FIGURES}
    if out_dir is not None:
        for name, fig in figures.items():
            save(fig, out_dir, f"{prefix}_{name}")
    return figures
