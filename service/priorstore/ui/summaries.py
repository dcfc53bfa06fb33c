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


#: The counts histogram's edges, as many as any total needs: [0, 1), [1, 2), [2, 4), ... A page
#: shows the first bins up to the largest total; kept counts per bin move with the changed keys.
COUNT_EDGES = np.concatenate([[0.0], 2.0 ** np.arange(0, 1024)])


@dataclass(frozen=True)
class LiveSummary:
    """What the informativeness figures are drawn from, row by row with a counts table: each
    observation's entropy and total, and how many fall in each bin. A write moves only its
    keys' rows and bins (`moved`), not a million entropies computed again."""

    entropy: np.ndarray
    totals: np.ndarray
    entropy_counts: np.ndarray  # ENTROPY_BINS bins over [0, 1]
    count_counts: np.ndarray  # one per bin of COUNT_EDGES

    @classmethod
    def of(cls, table: CountsTable, pseudocount: np.ndarray) -> "LiveSummary":
        entropy = normalised_entropy(table.counts + pseudocount)
        totals = table.counts.sum(axis=1)
        return cls(entropy, totals, _entropy_bins(entropy), _count_bins(totals))

    @property
    def nbytes(self) -> int:
        return int(self.entropy.nbytes + self.totals.nbytes)

    def moved(
        self, before: CountsTable, after: CountsTable, keys: np.ndarray, pseudocount: np.ndarray
    ) -> "LiveSummary":
        """This summary of `before`, moved to `after`, which differs from it only in `keys`
        (sorted, distinct): their old rows leave their bins, their new rows join theirs, and
        every other row keeps its entropy and total."""
        old = _rows_of(before.keys, keys)
        new = _rows_of(after.keys, keys)
        entropy_new = normalised_entropy(after.counts[new] + pseudocount)
        totals_new = after.counts[new].sum(axis=1)
        entropy = np.empty(after.keys.shape[0])
        totals = np.empty(after.keys.shape[0])
        kept_after = np.ones(after.keys.shape[0], dtype=bool)
        kept_after[new] = False
        kept_before = np.ones(before.keys.shape[0], dtype=bool)
        kept_before[old] = False
        entropy[kept_after] = self.entropy[kept_before]
        totals[kept_after] = self.totals[kept_before]
        entropy[new] = entropy_new
        totals[new] = totals_new
        return LiveSummary(
            entropy,
            totals,
            self.entropy_counts - _entropy_bins(self.entropy[old]) + _entropy_bins(entropy_new),
            self.count_counts - _count_bins(self.totals[old]) + _count_bins(totals_new),
        )

    def informativeness(self, table: CountsTable) -> "Informativeness":
        totals = self.totals
        top = max(1.0, float(totals.max())) if totals.size else 1.0
        n_bins = int(np.ceil(np.log2(top))) + 2
        entropy = self.entropy

        def rows(index: np.ndarray) -> list[Certainty]:
            return [Certainty(str(table.keys[i]), float(entropy[i]), float(totals[i])) for i in index]

        return Informativeness(
            n_observations=int(table.keys.shape[0]),
            entropy_edges=np.linspace(0.0, 1.0, ENTROPY_BINS + 1).tolist(),
            entropy_counts=self.entropy_counts.tolist(),
            count_edges=COUNT_EDGES[: n_bins + 1].tolist(),
            count_counts=self.count_counts[:n_bins].tolist(),
            # Most certain: lowest entropy, then the most counts; least certain the other way round.
            most_certain=rows(smallest(entropy, -totals, TOP)),
            least_certain=rows(smallest(-entropy, totals, TOP)),
        )


def _rows_of(keys: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """The rows of `keys` (sorted) that hold any of `wanted`."""
    position = np.searchsorted(keys, wanted)
    found = position < keys.shape[0]
    found[found] = keys[position[found]] == wanted[found]
    return position[found]


def _entropy_bins(entropy: np.ndarray) -> np.ndarray:
    return np.histogram(entropy, bins=ENTROPY_BINS, range=(0.0, 1.0))[0]


def _count_bins(totals: np.ndarray) -> np.ndarray:
    return np.histogram(totals, bins=COUNT_EDGES)[0]


def informativeness(table: CountsTable, pseudocount: np.ndarray) -> Informativeness:
    return LiveSummary.of(table, pseudocount).informativeness(table)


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


def diff_of_keys(
    before: CountsTable,
    pseudocount_before: np.ndarray,
    after: CountsTable,
    pseudocount_after: np.ndarray,
    keys: np.ndarray,
    top: int,
) -> tuple[int, list[Moved]]:
    """`diff` when the two reads can differ only in `keys` (sorted): a change of a few
    contributions compares their keys, not a million rows."""
    return diff(
        CountsTable(keys, _aligned(before, keys)),
        pseudocount_before,
        CountsTable(keys, _aligned(after, keys)),
        pseudocount_after,
        top,
    )


def _aligned(table: CountsTable, keys: np.ndarray) -> np.ndarray:
    """The table's counts for each of these keys (zeros where it has none): the lookup of
    `CountsTable.lookup` on an array, without a million-item list in between."""
    position = np.searchsorted(table.keys, keys)
    known = position < table.keys.shape[0]
    known[known] = table.keys[position[known]] == keys[known]
    counts = np.zeros((keys.shape[0], table.counts.shape[1]))
    counts[known] = table.counts[position[known]]
    return counts
