"""Matplotlib helpers for the scenarios' figures (imported only when drawing).

Figures are `matplotlib.figure.Figure` objects made without pyplot: no backend is
selected and no global figure registry is touched, so drawing works the same in a
script, a test or a notebook, and `save` writes PNG files through Agg.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def new_figure(**kwargs):
    """A `matplotlib.figure.Figure` (keyword arguments as for ``Figure``, e.g. figsize)."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def subplots(*args, figsize=None, **kwargs):
    """(figure, axes) like ``pyplot.subplots``, without pyplot."""
    fig = new_figure(figsize=figsize)
    return fig, fig.subplots(*args, **kwargs)


def save(fig, out_dir, name: str) -> Path:
    """Write ``fig`` as OUT/name.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def signal_panels(t_series: dict, panels: list[tuple[str, str, list]], title: str = "",
                  ncols: int = 2):
    """One axis per panel: (label, key, bounds) with series {run label: (t, data)}.

    ``t_series`` maps a run label to a dict of key -> (t, y); ``bounds`` are drawn
    as dashed horizontal lines.
    """
    n = len(panels)
    nrows = int(np.ceil(n / ncols))
    fig, axes = subplots(nrows, ncols, figsize=(5.2 * ncols, 2.4 * nrows), squeeze=False)
    for ax, (label, key, bounds) in zip(axes.flat, panels):
        for run, series in t_series.items():
            t, y = series[key]
            ax.plot(t, y, label=run)
        for b in bounds:
            ax.axhline(b, color="k", ls="--", lw=0.8)
        ax.set_ylabel(label)
        ax.set_xlabel("t")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    if len(t_series) > 1:
        axes.flat[0].legend()
    if title:
        fig.suptitle(title)
    return fig
