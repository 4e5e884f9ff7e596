"""Figures of a campaign of closed loops, from plain arrays: outcome and value maps over two
swept components, histograms of solve times and final errors."""

from __future__ import annotations

import numpy as np

from .plots import save, subplots

OUTCOME_COLOURS = ("tab:green", "tab:olive", "tab:orange", "tab:red", "black")


def outcome_map(x, y, outcome, labels, xlabel: str, ylabel: str, out_dir, name: str,
                title: str = "", curve=None, curve_label: str = ""):
    """Each run at (x, y), coloured by ``outcome`` (an index into ``labels``; the colours
    of `OUTCOME_COLOURS` in order); ``curve`` an (n, 2) polyline drawn over it."""
    x, y, outcome = np.asarray(x, float), np.asarray(y, float), np.asarray(outcome, int)
    fig, ax = subplots(figsize=(6.4, 6.2))
    for k, label in enumerate(labels):
        hit = outcome == k
        ax.scatter(x[hit], y[hit], s=60, marker="s", color=OUTCOME_COLOURS[k],
                   label=f"{label} ({int(hit.sum())})")
    if curve is not None:
        ax.plot(*np.asarray(curve, float).T, "k--", lw=1.2, label=curve_label)
    _finish(ax, xlabel, ylabel, title)
    # below the axes: on the grid it hides runs
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    return save(fig, out_dir, name)


def value_map(x, y, value, xlabel: str, ylabel: str, value_label: str, out_dir, name: str,
              title: str = ""):
    """Each run at (x, y) coloured by ``value``; runs without one (NaN) as grey crosses."""
    x, y, value = (np.asarray(a, float) for a in (x, y, value))
    fig, ax = subplots(figsize=(6.4, 5.2))
    has = np.isfinite(value)
    if has.any():
        dots = ax.scatter(x[has], y[has], c=value[has], s=60, marker="s", cmap="viridis")
        fig.colorbar(dots, ax=ax, label=value_label)
    if (~has).any():
        ax.scatter(x[~has], y[~has], s=40, marker="x", color="0.5",
                   label=f"none ({int((~has).sum())})")
        ax.legend(fontsize=8)
    _finish(ax, xlabel, ylabel, title)
    return save(fig, out_dir, name)


def histograms(panels, out_dir, name: str, title: str = ""):
    """One histogram per panel ``(values, xlabel, log)``; NaN values left out; ``log``
    bins logarithmically (positive values)."""
    fig, axes = subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), squeeze=False)
    for ax, (values, xlabel, log) in zip(axes.flat, panels):
        values = np.asarray(values, float)
        values = values[np.isfinite(values)]
        if log:
            values = values[values > 0]
        if values.size:
            bins = (np.geomspace(values.min(), values.max() * 1.0001, 20)
                    if log and values.max() > values.min() else 20)
            ax.hist(values, bins=bins, color="C0", alpha=0.8)
        if log:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return save(fig, out_dir, name)


def _finish(ax, xlabel, ylabel, title):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
