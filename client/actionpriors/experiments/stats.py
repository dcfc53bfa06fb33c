"""Paired statistics of per-task measures: every learner of a comparison ran the same tasks."""

from __future__ import annotations

import numpy as np


def paired_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of the per-task difference a - b and its standard error."""
    d = a - b
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0


def ratio_interval(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n: int = 2000
) -> tuple[float, float]:
    """A paired bootstrap 95% interval of mean(a) / mean(b), resampling tasks."""
    idx = rng.integers(len(a), size=(n, len(a)))
    ratios = a[idx].mean(axis=1) / b[idx].mean(axis=1)
    low, high = np.percentile(ratios, [2.5, 97.5])
    return float(low), float(high)
