"""Writing an experiment's results: a summary CSV, per-episode curves CSV, one JSON, a table."""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def write_rows(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """One CSV row per dict; the columns are the union of keys, in first-seen order."""
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    return path


def write_curves(path: Path, curves: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> Path:
    """Long format: series, episode (1-based), mean, sd."""
    rows = [
        {"series": name, "episode": i + 1, "mean": float(m), "sd": float(s)}
        for name, (mean, sd) in curves.items()
        for i, (m, s) in enumerate(zip(mean, sd, strict=True))
    ]
    return write_rows(path, rows)


def write_json(path: Path, payload: Mapping[str, Any]) -> Path:
    path.write_text(json.dumps(payload, indent=2, default=_plain) + "\n")
    return path


def write_results(
    out: Path,
    header: Mapping[str, Any],
    rows: Sequence[Mapping[str, Any]],
    series: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    **details: Any,
) -> list[Path]:
    """What every experiment writes: summary.csv and results.json (header, details, summary),
    and for a learner comparison's ``series`` curves.csv, its curves also in the JSON."""
    files = [write_rows(out / "summary.csv", rows)]
    payload = {**header, **details, "summary": rows}
    if series is not None:
        files.append(write_curves(out / "curves.csv", series))
        payload["curves"] = {name: {"mean": mean, "sd": sd} for name, (mean, sd) in series.items()}
    return [*files, write_json(out / "results.json", payload)]


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A fixed-width text table of the chosen columns; floats get one decimal (or three below 1)."""
    cells = [[_cell(row.get(column, "")) for column in columns] for row in rows]
    widths = [max(len(column), *(len(r[i]) for r in cells)) for i, column in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(lines)


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 1 else f"{value:.1f}"
    return str(value)
