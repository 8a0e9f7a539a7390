"""Charts of metrics: grouped bars (``tgn real-eval``), error by horizon (``tgn evaluate``)."""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from .backend import pyplot


def bar_chart(out_png: str, groups: Sequence[str], series: Sequence[str], values: Sequence[Sequence[float]],
              ylabel: str = "", title: str = "") -> None:
    """Grouped bar chart: ``values[s][g]`` for series s in group g (NaN bars left out) -> PNG."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 5.2), dpi=100)
    n = max(len(series), 1)
    width = 0.8 / n
    x = np.arange(len(groups))
    for i, (name, vals) in enumerate(zip(series, values)):
        v = np.array([np.nan if x is None else float(x) for x in vals])
        ax.bar(x - 0.4 + (i + 0.5) * width, np.nan_to_num(v, nan=0.0), width, label=name)
    ax.set_xticks(x)
    ax.set_xticklabels(groups)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png)
    plt.close(fig)


def horizon_curves(out_png: str, curves: Mapping[str, Sequence[float]], dt: float = 0.5) -> None:
    """Displacement error by horizon, one line per name of ``curves`` (error at steps 1..T, m;
    step k at k * ``dt`` s; empty curves left out) -> PNG."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, h in curves.items():
        if h:
            ax.plot(dt * np.arange(1, len(h) + 1), h, marker=".", label=name)
    ax.set_xlabel("horizon (s)")
    ax.set_ylabel("displacement error (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
