"""The figures: learning curves with a 1-sd band, bars with error bars, and the prior map.

Matplotlib runs on the Agg backend (files only, no display), and every figure is closed
once saved so long runs and tests do not accumulate them. A figure travels without its
results.json, so it says what it shows: the run's prior use and sizes and whether it was a
quick run (`run_note`), what its error bars are, and where an axis cuts a curve off.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from actionpriors.experiments.protocol import EARLY, THRESHOLD, Context

#: Unit vectors (dx, dy) of N, S, E, W in plot coordinates (y grows upwards).
_ARROWS = ((0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0))


SD_ACROSS_TASKS = "1 sd across tasks"
NARROW_BAR = 0.35  # bars narrower than this (in x units) carry their notes upright
GROUP_LABEL_WIDTH = 14  # characters a line of a bar group's name: four groups sit side by side


def run_note(ctx: Context) -> str:
    """The run a figure comes from: its prior use (when the run has one), its sizes, and
    "quick run" for a --quick one."""
    parts = [] if ctx.prior_use is None else [f"prior use: {ctx.prior_use}"]
    sizes = ctx.recorded_sizes or {}
    parts += [f"{name.replace('_', ' ')} {_size(value)}" for name, value in sizes.items()]
    if ctx.quick:
        parts.append("quick run")
    return ", ".join(parts)


def _size(value: Any) -> str:
    return "/".join(map(str, value)) if isinstance(value, list | tuple) else str(value)


def _title(ax: Any, title: str, note: str, fontsize: float = 10) -> None:
    """The figure's title, and under it the run's note in smaller type (the axes' title)."""
    ax.figure.suptitle(title, fontsize=fontsize)
    ax.set_title(textwrap.fill(note, 110), fontsize=7, color="0.3")


def _with_error(ylabel: str, error: str | None) -> str:
    return ylabel if error is None else f"{ylabel}\n(error bars: {error})"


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
    note: str = "",
) -> Path:
    """Return per episode: a line for the mean and a band of +-1 sd for each series. A curve
    that ``ylim_bottom`` cuts off (Q-learning's first episodes) is named under the axis."""
    fig, ax = plt.subplots(figsize=(7, 4.4))
    for name, (mean, sd) in series.items():
        x = np.arange(1, len(mean) + 1)
        (line,) = ax.plot(x, mean, label=name, linewidth=1.2)
        ax.fill_between(x, mean - sd, mean + sd, color=line.get_color(), alpha=0.2, linewidth=0)
    if optimal is not None:
        ax.axhline(optimal, color="black", linestyle=":", linewidth=1, label="optimal (mean)")
    xlabel = "episode"
    if ylim_bottom is not None:
        ax.set_ylim(bottom=ylim_bottom)
        xlabel += _cut_off(series, ylim_bottom)
    ax.set(xlabel=xlabel, ylabel=f"return (mean, band: {SD_ACROSS_TASKS})")
    _title(ax, title, note)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def _cut_off(series: Mapping[str, tuple[np.ndarray, np.ndarray]], bottom: float) -> str:
    """Where the y axis cuts a mean curve off, or "" when every mean is in frame."""
    lowest = {name: float(np.min(mean)) for name, (mean, _) in series.items() if len(mean)}
    below = {name: low for name, low in lowest.items() if low < bottom}
    if not below:
        return ""
    name = min(below, key=below.__getitem__)
    episode = int(np.argmin(series[name][0])) + 1
    return f"\ny axis cut at {bottom:g}: the mean of '{name}' reaches {below[name]:.0f} (episode {episode})"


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
    error: str | None = None,
    note: str = "",
) -> Path:
    """Bars with error bars (``error`` says what they are, in the y label); with ``groups``,
    bars sharing a label sit side by side, under group names wrapped to fit.

    ``reached`` is each bar's share of runs that got there: a bar below 1 is a lower bound
    (the misses count as their whole budget), so it is hatched and labelled with the share.
    """
    fig, ax = plt.subplots(figsize=(7, 4.4))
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
        wrapped = [textwrap.fill(g, GROUP_LABEL_WIDTH, break_long_words=False) for g in group_names]
        ax.set_xticks(range(len(group_names)), wrapped, fontsize=8)
        ax.legend(fontsize=8)
    if reached is not None and min(reached) < 1:
        ax.set_xlabel("hatched: a lower bound (a run that never got there counts as its whole budget)")
    ax.set_ylabel(_with_error(ylabel, error))
    _title(ax, title, note)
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
                rotation=90 if patch.get_width() < NARROW_BAR else 0,  # side by side, they would overlap
                xytext=(0, -4),  # inside the bar, clear of its error bar's cap
                textcoords="offset points",
                ha="center",
                va="top",
                fontsize=7,
                bbox={"facecolor": "white", "edgecolor": "none", "pad": 1},
            )


def summary_bars(
    out: Path, rows: Sequence[Mapping[str, Any]], groups: Sequence[str] | None = None, *, note: str = ""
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
            ylabel=f"{ylabel} (mean)",
            reached=reached if name == "episodes_to_90" else None,
            error=SD_ACROSS_TASKS,
            note=note,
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
    error: str = SD_ACROSS_TASKS,
    note: str = "",
) -> Path:
    """One line with error bars (``error`` says what they are) per series over a shared x
    (e.g. tasks in the store)."""
    fig, ax = plt.subplots(figsize=(7, 4.4))
    for name, (mean, sd) in series.items():
        ax.errorbar(x, mean, yerr=sd, marker="o", capsize=3, label=name)
    if logx:
        ax.set_xscale("symlog", linthresh=1)
        ax.set_xticks(list(x), [str(v) for v in x])
    ax.set(xlabel=xlabel, ylabel=_with_error(ylabel, error))
    _title(ax, title, note)
    ax.legend(fontsize=8)
    return _save(fig, path)


#: The two measures drawn against a store's contents: (summary column, title, y label).
MEASURES = (
    ("early_return", f"mean return over the first {EARLY} episodes", "return (higher is better)"),
    ("episodes_to_90", f"episodes to {THRESHOLD:.0%} of optimal return", "episodes (lower is better)"),
)


def measure_lines(
    out: Path,
    x: Sequence[float],
    rows: Mapping[str, Sequence[Mapping[str, Any]]],
    *,
    title: str,
    xlabel: str,
    note: str,
) -> list[Path]:
    """`lines` of each of `MEASURES` (``NAME.png`` in ``out``): one line per series of summary
    rows (one row per x), titled ``title`` followed by the measure's."""
    return [
        lines(
            out / f"{measure}.png",
            x,
            {
                name: ([r[f"{measure}_mean"] for r in got], [r[f"{measure}_sd"] for r in got])
                for name, got in rows.items()
            },
            title=f"{title}: {what}",
            xlabel=xlabel,
            ylabel=ylabel,
            logx=True,
            note=note,
        )
        for measure, what, ylabel in MEASURES
    ]


def prior_map(path: Path, blocked: np.ndarray, means: np.ndarray, *, title: str, note: str = "") -> Path:
    """The paper's Figure 1: per free cell, an arrow per move with length = prior mean."""
    h, w = blocked.shape
    fig, ax = plt.subplots(figsize=(5, 5.6))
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
    _title(ax, title, note, fontsize=9)
    legend = [
        Line2D([], [], color="black", marker=r"$\rightarrow$", markersize=12, linestyle="none"),
        Patch(facecolor=matplotlib.colormaps["Greys"](1 / 1.3), edgecolor="none"),
    ]
    ax.legend(
        legend,
        ["arrow length: the prior mean of that move (half a cell: 1)", "wall"],
        loc="upper center",
        bbox_to_anchor=(0.5, -0.01),
        ncol=2,
        fontsize=7,
        frameon=False,
    )
    return _save(fig, path)
