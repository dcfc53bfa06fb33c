"""What the dashboard's figures show, computed from a counts table with numpy, vectorised
over every observation (a million rows take tens of milliseconds, once per read)."""

from dataclasses import dataclass

import numpy as np

from ..reads.history import CountsTable

ENTROPY_BINS = 10
TOP = 10


@dataclass(frozen=True)
class Certainty:
    """One observation's place in the informativeness figures."""

    key: str
    entropy: float  # of the mean, over log |A|: 0 = one action, 1 = uniform
    total: float  # the sum of its counts (the pseudocount not included)


@dataclass(frozen=True)
class Informativeness:
    n_observations: int
    entropy_edges: list[float]
    entropy_counts: list[int]
    count_edges: list[float]  # powers of two: [1, 2), [2, 4), ...; the first bin is (0, 1)
    count_counts: list[int]
    most_certain: list[Certainty]
    least_certain: list[Certainty]


def normalised_entropy(alpha: np.ndarray) -> np.ndarray:
    """H(mean) / log |A| per row of alpha. Every alpha is positive (alpha0 > 0, counts >= 0),
    so every mean is too and needs no guard against log 0."""
    mean = alpha / alpha.sum(axis=1, keepdims=True)
    terms = np.log(mean)
    terms *= mean
    return np.asarray(terms.sum(axis=1) / -np.log(alpha.shape[1]))


def informativeness(table: CountsTable, pseudocount: np.ndarray) -> Informativeness:
    entropy = normalised_entropy(table.counts + pseudocount)
    totals = table.counts.sum(axis=1)
    entropy_counts, edges = np.histogram(entropy, bins=ENTROPY_BINS, range=(0.0, 1.0))
    top = max(1.0, float(totals.max())) if totals.size else 1.0
    count_edges = np.concatenate([[0.0], 2.0 ** np.arange(0, int(np.ceil(np.log2(top))) + 2)])
    count_counts, _ = np.histogram(totals, bins=count_edges)

    def rows(index: np.ndarray) -> list[Certainty]:
        return [Certainty(str(table.keys[i]), float(entropy[i]), float(totals[i])) for i in index]

    return Informativeness(
        n_observations=int(table.keys.shape[0]),
        entropy_edges=edges.tolist(),
        entropy_counts=entropy_counts.tolist(),
        count_edges=count_edges.tolist(),
        count_counts=count_counts.tolist(),
        # Most certain: lowest entropy, then the most counts; least certain the other way round.
        most_certain=rows(smallest(entropy, -totals, TOP)),
        least_certain=rows(smallest(-entropy, totals, TOP)),
    )


def smallest(primary: np.ndarray, secondary: np.ndarray, k: int) -> np.ndarray:
    """The indices of the k smallest rows by (primary, secondary), in that order, in linear
    time: a full sort of a million rows cost most of a domain page's first view."""
    if primary.shape[0] <= k:
        return np.lexsort((secondary, primary))
    kth = np.partition(primary, k - 1)[k - 1]
    below = np.flatnonzero(primary < kth)
    tied = np.flatnonzero(primary == kth)
    need = k - below.shape[0]
    if tied.shape[0] > need:
        tied = tied[np.argpartition(secondary[tied], need - 1)[:need]]
    chosen = np.concatenate([below, tied])
    return chosen[np.lexsort((secondary[chosen], primary[chosen]))]


@dataclass(frozen=True)
class Moved:
    key: str
    distance: float  # total variation between the two means
    before: list[float]
    after: list[float]


def diff(
    before: CountsTable,
    pseudocount_before: np.ndarray,
    after: CountsTable,
    pseudocount_after: np.ndarray,
    top: int,
) -> tuple[int, list[Moved]]:
    """The observations whose mean moved most between two reads (total variation distance),
    and how many moved at all; a key one read lacks has the pseudocount there."""
    keys = np.union1d(before.keys, after.keys)
    a = _aligned(before, keys) + pseudocount_before
    b = _aligned(after, keys) + pseudocount_after
    mean_a = a / a.sum(axis=1, keepdims=True)
    mean_b = b / b.sum(axis=1, keepdims=True)
    distance = 0.5 * np.abs(mean_a - mean_b).sum(axis=1)
    moved = int(np.count_nonzero(distance > 1e-12))
    order = np.argsort(-distance, kind="stable")[: min(top, moved)]
    return moved, [
        Moved(str(keys[i]), float(distance[i]), mean_a[i].tolist(), mean_b[i].tolist()) for i in order
    ]


def _aligned(table: CountsTable, keys: np.ndarray) -> np.ndarray:
    """The table's counts for each of these keys (zeros where it has none): the lookup of
    `CountsTable.lookup` on an array, without a million-item list in between."""
    position = np.searchsorted(table.keys, keys)
    known = position < table.keys.shape[0]
    known[known] = table.keys[position[known]] == keys[known]
    counts = np.zeros((keys.shape[0], table.counts.shape[1]))
    counts[known] = table.counts[position[known]]
    return counts
