"""The figures: learning curves with a 1-sd band, bars with error bars, and the prior map.

Matplotlib runs on the Agg backend (files only, no display), and every figure is closed
once saved so long runs and tests do not accumulate them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from actionpriors.experiments.protocol import EARLY, THRESHOLD

#: Unit vectors (dx, dy) of N, S, E, W in plot coordinates (y grows upwards).
_ARROWS = ((0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0))


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def curves(
    path: Path,
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    title: str,
    optimal: float | None = None,
    ylim_bottom: float | None = None,
) -> Path:
    """Return per episode: a line for the mean and a band of +-1 sd for each series."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, (mean, sd) in series.items():
        x = np.arange(1, len(mean) + 1)
        (line,) = ax.plot(x, mean, label=name, linewidth=1.2)
        ax.fill_between(x, mean - sd, mean + sd, color=line.get_color(), alpha=0.2, linewidth=0)
    if optimal is not None:
        ax.axhline(optimal, color="black", linestyle=":", linewidth=1, label="optimal (mean)")
    if ylim_bottom is not None:
        ax.set_ylim(bottom=ylim_bottom)
    ax.set(xlabel="episode", ylabel="return (mean +- 1 sd across tasks)", title=title)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def bars(
    path: Path,
    labels: Sequence[str],
    means: Sequence[float],
    sds: Sequence[float],
    *,
    title: str,
    ylabel: str,
    groups: Sequence[str] | None = None,
    reached: Sequence[float] | None = None,
) -> Path:
    """Bars with 1-sd error bars; with ``groups``, bars sharing a label sit side by side.

    ``reached`` is each bar's share of runs that got there: a bar below 1 is a lower bound
    (the misses count as their whole budget), so it is hatched and labelled with the share.
    """
    fig, ax = plt.subplots(figsize=(7, 4.2))
    if groups is None:
        drawn = ax.bar(range(len(labels)), means, yerr=sds, capsize=4, color="C0")
        ax.set_xticks(range(len(labels)), labels, rotation=15)
        _mark_lower_bounds(ax, list(drawn), reached)
    else:
        names = list(dict.fromkeys(labels))
        group_names = list(dict.fromkeys(groups))
        width = 0.8 / len(names)
        for i, name in enumerate(names):
            picked = [j for j, label in enumerate(labels) if label == name]
            x = [group_names.index(groups[j]) + (i - (len(names) - 1) / 2) * width for j in picked]
            drawn = ax.bar(
                x, [means[j] for j in picked], width, yerr=[sds[j] for j in picked], capsize=3, label=name
            )
            _mark_lower_bounds(ax, list(drawn), None if reached is None else [reached[j] for j in picked])
        ax.set_xticks(range(len(group_names)), group_names)
        ax.legend(fontsize=8)
    if reached is not None and min(reached) < 1:
        ax.set_xlabel("hatched: a lower bound (a run that never got there counts as its whole budget)")
    ax.set(title=title, ylabel=ylabel)
    return _save(fig, path)


def _mark_lower_bounds(ax: Any, drawn: list[Any], reached: Sequence[float] | None) -> None:
    if reached is None:
        return
    for patch, share in zip(drawn, reached, strict=True):
        if share < 1:
            patch.set_hatch("//")
            patch.set_edgecolor("black")
            ax.annotate(
                f"{share:.0%} reached",
                (patch.get_x() + patch.get_width() / 2, patch.get_height()),
                xytext=(0, -4),  # inside the bar, clear of its error bar's cap
                textcoords="offset points",
                ha="center",
                va="top",
                fontsize=7,
                bbox={"facecolor": "white", "edgecolor": "none", "pad": 1},
            )


def summary_bars(
    out: Path, rows: Sequence[Mapping[str, Any]], groups: Sequence[str] | None = None
) -> list[Path]:
    """The two bar charts every comparison shows: episodes to the threshold, and early return."""
    methods = [str(r["method"]) for r in rows]
    charts = (
        ("episodes_to_90", f"episodes to {THRESHOLD:.0%} of optimal return (lower is better)", "episodes"),
        ("early_return", f"mean return over the first {EARLY} episodes (higher is better)", "return"),
    )
    reached = [float(r["reached"]) for r in rows]
    return [
        bars(
            out / f"{name}.png",
            methods,
            [float(r[f"{name}_mean"]) for r in rows],
            [float(r[f"{name}_sd"]) for r in rows],
            groups=groups,
            title=title,
            ylabel=ylabel,
            reached=reached if name == "episodes_to_90" else None,
        )
        for name, title, ylabel in charts
    ]


def lines(
    path: Path,
    x: Sequence[float],
    series: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    logx: bool = False,
) -> Path:
    """One line with 1-sd error bars per series over a shared x (e.g. tasks in the store)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, (mean, sd) in series.items():
        ax.errorbar(x, mean, yerr=sd, marker="o", capsize=3, label=name)
    if logx:
        ax.set_xscale("symlog", linthresh=1)
        ax.set_xticks(list(x), [str(v) for v in x])
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
    ax.legend(fontsize=8)
    return _save(fig, path)


def prior_map(path: Path, blocked: np.ndarray, means: np.ndarray, *, title: str) -> Path:
    """The paper's Figure 1: per free cell, an arrow per move with length = prior mean."""
    h, w = blocked.shape
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.imshow(blocked, cmap="Greys", vmin=0, vmax=1.3, extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    rows, cols = np.divmod(np.flatnonzero(~blocked.ravel()), w)
    free = np.flatnonzero(~blocked.ravel())
    for a, (dx, dy) in enumerate(_ARROWS):
        length = 0.48 * means[free, a]
        ax.quiver(
            cols,
            rows,
            dx * length,
            -dy * length,
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.006,
            headwidth=3,
            headlength=3,
            headaxislength=2.5,
        )
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)
    return _save(fig, path)
