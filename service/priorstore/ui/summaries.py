"""What the dashboard's figures show, computed from a counts table with numpy, vectorised
over every observation (a million rows take tens of milliseconds, once per read)."""

from dataclasses import dataclass

import numpy as np

from ..reads.history import CountsTable, positions
from ..store.key_arrays import key_array
from . import key_merge
from .split_tables import SplitTable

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
    mean = alpha / row_sums(alpha)[:, None]
    terms = np.log(mean)
    terms *= mean
    return np.asarray(row_sums(terms) / -np.log(alpha.shape[1]))


def row_sums(values: np.ndarray) -> np.ndarray:
    """Each row's sum, a column at a time: `sum(axis=1)` over a few columns per row costs
    numpy 75 ms for a million rows, adding the columns 5 ms."""
    total = values[:, 0].copy()  # every domain has an action at least
    for column in range(1, values.shape[1]):
        total += values[:, column]
    return total


#: The counts histogram's edges, as many as any total needs: [0, 1), [1, 2), [2, 4), ... A page
#: shows the first bins up to the largest total; kept counts per bin move with the changed keys.
COUNT_EDGES = np.concatenate([[0.0], 2.0 ** np.arange(0, 1024)])
#: The rows a `Ranking` keeps in each order: a read moved from its table by a few keys finds
#: its top lists among these and those keys' new rows, unless the keys held more of them.
CANDIDATES = 512


@dataclass(frozen=True)
class Ranked:
    """Rows of a table in one of the orders the figures rank them by."""

    keys: np.ndarray
    entropy: np.ndarray
    totals: np.ndarray

    def take(self, index: np.ndarray | slice) -> "Ranked":
        return Ranked(self.keys[index], self.entropy[index], self.totals[index])

    def without(self, keys: np.ndarray) -> "Ranked":
        """These rows but those of `keys` (sorted), in the same order."""
        return self.take(~positions(keys, self.keys)[1])

    def joined(self, other: "Ranked") -> "Ranked":
        return Ranked(
            np.concatenate([self.keys, other.keys]),
            np.concatenate([self.entropy, other.entropy]),
            np.concatenate([self.totals, other.totals]),
        )


@dataclass(frozen=True)
class Ranking:
    """A table's first CANDIDATES live rows as each figure ranks them (most certain, least
    certain, largest total), ties in key order; `complete` when those are all its rows."""

    most: Ranked
    least: Ranked
    largest: Ranked
    complete: bool


def _most_first(rows: Ranked) -> np.ndarray:
    """Lowest entropy, then the most counts, then the key."""
    by_key = np.argsort(rows.keys, kind="stable")
    return by_key[np.lexsort((-rows.totals[by_key], rows.entropy[by_key]))]


def _least_first(rows: Ranked) -> np.ndarray:
    by_key = np.argsort(rows.keys, kind="stable")
    return by_key[np.lexsort((rows.totals[by_key], -rows.entropy[by_key]))]


def _largest_first(rows: Ranked) -> np.ndarray:
    by_key = np.argsort(rows.keys, kind="stable")
    return by_key[np.argsort(-rows.totals[by_key], kind="stable")]


def figures(
    n_observations: int, entropy_counts: np.ndarray, count_counts: np.ndarray, ranking: Ranking
) -> "Informativeness":
    """The informativeness figures from a table's bins and its ranked rows."""
    largest = ranking.largest.totals
    top = max(1.0, float(largest[0])) if largest.size else 1.0
    n_bins = int(np.ceil(np.log2(top))) + 2

    def certain(rows: Ranked) -> list[Certainty]:
        return [
            Certainty(str(key), float(entropy), float(total))
            for key, entropy, total in zip(
                rows.keys[:TOP].tolist(), rows.entropy[:TOP], rows.totals[:TOP], strict=True
            )
        ]

    return Informativeness(
        n_observations=n_observations,
        entropy_edges=np.linspace(0.0, 1.0, ENTROPY_BINS + 1).tolist(),
        entropy_counts=entropy_counts.tolist(),
        count_edges=COUNT_EDGES[: n_bins + 1].tolist(),
        count_counts=count_counts[:n_bins].tolist(),
        most_certain=certain(ranking.most),
        least_certain=certain(ranking.least),
    )


@dataclass(frozen=True)
class LiveSummary:
    """What the informativeness figures are drawn from, row by row with a split table: each
    observation's entropy and total (NaN and 0 on a dead row), and how many fall in each bin.
    A write moves only its keys' rows and bins (`moved`), not a million entropies computed
    again; the side's few rows are computed afresh."""

    entropy: np.ndarray  # per main row
    totals: np.ndarray
    side_entropy: np.ndarray  # per side row
    side_totals: np.ndarray
    entropy_counts: np.ndarray  # ENTROPY_BINS bins over [0, 1]
    count_counts: np.ndarray  # one per bin of COUNT_EDGES

    @classmethod
    def of(cls, table: SplitTable, pseudocount: np.ndarray) -> "LiveSummary":
        entropy, totals = _rows_summary(table.main.counts, table.dead, pseudocount)
        side_entropy, side_totals = _rows_summary(table.side.counts, None, pseudocount)
        alive = ~table.dead
        return cls(
            entropy,
            totals,
            side_entropy,
            side_totals,
            _entropy_bins(entropy[alive]) + _entropy_bins(side_entropy),
            _count_bins(totals[alive]) + _count_bins(side_totals),
        )

    @property
    def nbytes(self) -> int:
        arrays = (self.entropy, self.totals, self.side_entropy, self.side_totals)
        return sum(int(a.nbytes) for a in arrays)

    def moved(
        self, before: SplitTable, after: SplitTable, keys: np.ndarray, pseudocount: np.ndarray
    ) -> "LiveSummary":
        """This summary of `before`, moved to `after`, which shares its main keys and differs
        from it only in `keys` (sorted, distinct): their old main rows leave their bins, their
        new ones join theirs, and every other main row keeps its entropy and total."""
        if after.main.keys is not before.main.keys:
            return LiveSummary.of(after, pseudocount)
        change = self._change(before, after, keys, pseudocount)
        entropy, totals = self.entropy.copy(), self.totals.copy()
        entropy[change.rows], totals[change.rows] = change.entropy, change.totals
        return LiveSummary(
            entropy,
            totals,
            change.side_entropy,
            change.side_totals,
            change.entropy_counts,
            change.count_counts,
        )

    def moved_figures(
        self,
        ranking: Ranking,
        before: SplitTable,
        after: SplitTable,
        keys: np.ndarray,
        pseudocount: np.ndarray,
    ) -> "Informativeness | None":
        """The figures of `after` as `moved(...).informativeness(after)` draws them, from the
        rows of `keys` and the rows `ranking` holds of `before` alone, not every row ranked
        again; None when the keys held too many of those (or `after` has other main keys)."""
        if after.main.keys is not before.main.keys:
            return None
        change = self._change(before, after, keys, pseudocount)
        alive = ~after.dead[change.rows]
        side_rows, in_side = positions(after.side.keys, keys)
        new = Ranked(
            np.concatenate([after.main.keys[change.rows[alive]], after.side.keys[side_rows[in_side]]]),
            np.concatenate([change.entropy[alive], change.side_entropy[side_rows[in_side]]]),
            np.concatenate([change.totals[alive], change.side_totals[side_rows[in_side]]]),
        )
        ranked = []
        for rows, order, k in [
            (ranking.most, _most_first, TOP),
            (ranking.least, _least_first, TOP),
            (ranking.largest, _largest_first, 1),
        ]:
            # An unchanged row that is not ranked comes after every ranked one, before and after.
            kept = rows.without(keys)
            if not ranking.complete and kept.keys.shape[0] < k:
                return None
            pool = kept.take(slice(k)).joined(new)
            ranked.append(pool.take(order(pool)[:k]))
        moved = Ranking(ranked[0], ranked[1], ranked[2], complete=False)
        return figures(after.n_observations, change.entropy_counts, change.count_counts, moved)

    def _change(
        self, before: SplitTable, after: SplitTable, keys: np.ndarray, pseudocount: np.ndarray
    ) -> "_Change":
        """What `keys` change between this summary of `before` and one of `after`, which
        shares its main keys: their main rows' new entropies and totals, the side's, and the bins."""
        rows = _rows_of(after.main.keys, keys)
        was_alive, is_alive = ~before.dead[rows], ~after.dead[rows]
        entropy_new, totals_new = _rows_summary(after.main.counts[rows], after.dead[rows], pseudocount)
        side_entropy, side_totals = self.side_entropy, self.side_totals
        if after.side is not before.side:
            side_entropy, side_totals = _rows_summary(after.side.counts, None, pseudocount)
        return _Change(
            rows,
            entropy_new,
            totals_new,
            side_entropy,
            side_totals,
            self.entropy_counts
            - _entropy_bins(self.entropy[rows][was_alive])
            + _entropy_bins(entropy_new[is_alive])
            - _entropy_bins(self.side_entropy)
            + _entropy_bins(side_entropy),
            self.count_counts
            - _count_bins(self.totals[rows][was_alive])
            + _count_bins(totals_new[is_alive])
            - _count_bins(self.side_totals)
            + _count_bins(side_totals),
        )

    def compacted(self, table: SplitTable) -> "LiveSummary":
        """This summary of `table`, for `table.compacted()`: the same rows in its one order."""
        empty = np.zeros(0)
        return LiveSummary(
            table.merged_rows(self.entropy, self.side_entropy),
            table.merged_rows(self.totals, self.side_totals),
            empty,
            empty,
            self.entropy_counts,
            self.count_counts,
        )

    def ranking(self, table: SplitTable, size: int = CANDIDATES, largest: int = CANDIDATES) -> Ranking:
        """The table's first `size` live rows as each top list ranks them and its `largest`
        largest totals (`Ranking`), in linear time (a page lists TOP of them; a read moved
        from this one by a few keys ranks its own from them)."""
        entropy = np.concatenate([self.entropy, self.side_entropy])
        totals = np.concatenate([self.totals, self.side_totals])
        rows = np.arange(entropy.shape[0])
        if table.n_dead or table.side.keys.shape[0]:
            # The live rows in key order, so that ties fall as they do in the one sorted table.
            rows = table.merged_rows(rows[: table.n_main], rows[table.n_main :])
            entropy, totals = entropy[rows], totals[rows]

        def ranked(index: np.ndarray) -> Ranked:
            keys = key_array([table.key_at(int(row)) for row in rows[index]])
            return Ranked(keys, entropy[index], totals[index])

        return Ranking(
            # Most certain: lowest entropy, then the most counts; least certain the other way round.
            most=ranked(smallest(entropy, -totals, size)),
            least=ranked(smallest(-entropy, totals, size)),
            largest=ranked(largest_first(totals, largest)),
            complete=entropy.shape[0] <= min(size, largest),
        )

    def informativeness(self, table: SplitTable) -> "Informativeness":
        return figures(table.n_observations, self.entropy_counts, self.count_counts, self.ranking(table))


@dataclass(frozen=True)
class _Change:
    rows: np.ndarray  # the main rows of the changed keys
    entropy: np.ndarray  # theirs, after
    totals: np.ndarray
    side_entropy: np.ndarray  # the side's, after
    side_totals: np.ndarray
    entropy_counts: np.ndarray
    count_counts: np.ndarray


def _rows_summary(
    counts: np.ndarray, dead: np.ndarray | None, pseudocount: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each row's normalised entropy and total; NaN and 0 on dead rows (they are in no bin)."""
    entropy = normalised_entropy(counts + pseudocount)
    totals = row_sums(counts)
    if dead is not None and dead.any():
        entropy[dead], totals[dead] = np.nan, 0.0
    return entropy, totals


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
    split = SplitTable.of(table)
    return LiveSummary.of(split, pseudocount).informativeness(split)


def smallest(primary: np.ndarray, secondary: np.ndarray, k: int) -> np.ndarray:
    """The indices of the k smallest rows by (primary, secondary, index), in that order, in
    linear time: a full sort of a million rows cost most of a domain page's first view."""
    if primary.shape[0] <= k:
        return np.lexsort((secondary, primary))
    # NaN is in no top: partition puts it last, and no comparison holds for it.
    kth = np.partition(primary, k - 1)[k - 1]
    below = np.flatnonzero(primary < kth)
    tied = np.flatnonzero(primary == kth)
    need = k - below.shape[0]
    if tied.shape[0] > need:  # the least secondaries, then the first rows of those tied in both
        kept = secondary[tied]
        last = np.partition(kept, need - 1)[need - 1]
        under = tied[kept < last]
        tied = np.concatenate([under, tied[kept == last][: need - under.shape[0]]])
    chosen = np.sort(np.concatenate([below, tied]))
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
    return diff_of_tables(
        SplitTable.of(before), pseudocount_before, SplitTable.of(after), pseudocount_after, top
    )


def diff_of_tables(
    before: SplitTable,
    pseudocount_before: np.ndarray,
    after: SplitTable,
    pseudocount_after: np.ndarray,
    top: int,
) -> tuple[int, list[Moved]]:
    """`diff` of two split tables, without merging either into one sorted copy of its keys
    and counts (for a live table with dead rows, that copy alone took 40-200 ms). Ties fall
    by the keys' order, as in one table of their sorted union. A key one read lacks has the
    pseudocount alone there: one mean for all such rows, not a matrix of pseudocounts."""
    meeting = key_merge.meeting(before, after)
    before, after = meeting.first, meeting.second
    shared = np.flatnonzero(meeting.match >= 0)
    if np.array_equal(pseudocount_before, pseudocount_after):
        # A row with the same counts in both has the same mean, to the bit: only the others
        # are compared (two past reads share most of their rows).
        differs = _counts(before, meeting.rows_first[shared]) != _counts(after, meeting.match[shared])
        shared = shared[row_sums(differs)]
    only_before = np.flatnonzero(meeting.match < 0)
    # The rows compared: those of both, then those of `before` alone, then of `after` alone.
    rows_before = meeting.rows_first[np.concatenate([shared, only_before])]
    rows_after = np.concatenate([meeting.match[shared], meeting.only_second])
    n_shared, n_before = shared.shape[0], rows_before.shape[0]
    alone_before, alone_after = pseudocount_before[None, :], pseudocount_after[None, :]
    distance = np.concatenate(
        [
            _distance(
                _alpha(before, rows_before[:n_shared], pseudocount_before),
                _alpha(after, rows_after[:n_shared], pseudocount_after),
            ),
            _distance(_alpha(before, rows_before[n_shared:], pseudocount_before), alone_after),
            _distance(alone_before, _alpha(after, rows_after[n_shared:], pseudocount_after)),
        ]
    )
    moved = int(np.count_nonzero(distance > 1e-12))
    order = np.concatenate(
        [meeting.order_first[shared], meeting.order_first[only_before], meeting.order_only_second]
    )
    chosen = largest_first(distance, min(top, moved), order)
    # The chosen rows' counts (none where a read lacks the key), summed with the pseudocount
    # as their distances were.
    in_before, in_after = chosen[chosen < n_before], chosen[(chosen < n_shared) | (chosen >= n_before)]
    a = np.zeros((chosen.shape[0], before.main.counts.shape[1]))
    b = np.zeros((chosen.shape[0], after.main.counts.shape[1]))
    a[chosen < n_before] = _counts(before, rows_before[in_before])
    b[(chosen < n_shared) | (chosen >= n_before)] = _counts(
        after, rows_after[np.where(in_after < n_shared, in_after, in_after - n_before + n_shared)]
    )
    a += pseudocount_before
    b += pseudocount_after
    mean_a, mean_b = a / row_sums(a)[:, None], b / row_sums(b)[:, None]

    def key(row: int) -> str:
        if row < n_before:
            return before.key_at(int(rows_before[row]))
        return after.key_at(int(rows_after[row - n_before + n_shared]))

    return moved, [
        Moved(key(row), float(distance[row]), mean_a[i].tolist(), mean_b[i].tolist())
        for i, row in enumerate(chosen.tolist())
    ]


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Total variation between the means of rows of counts (pseudocount included); either
    may be one row, for every row of the other. Column by column in `row_sums`' order, so
    each mean has the bits of that row's mean in one table of the union (into two buffers:
    fresh arrays of half a million rows cost more in page faults than in arithmetic)."""
    total_a, total_b = row_sums(a), row_sums(b)
    distance = np.zeros(np.broadcast_shapes(total_a.shape, total_b.shape))
    term = np.empty_like(distance)
    for column in range(a.shape[1]):
        np.subtract(a[:, column] / total_a, np.divide(b[:, column], total_b), out=term)
        distance += np.abs(term, out=term)
    distance *= 0.5
    return distance


def _alpha(table: SplitTable, rows: np.ndarray, pseudocount: np.ndarray) -> np.ndarray:
    """The counts of rows (as `_counts`) plus the pseudocount."""
    counts = _counts(table, rows)
    counts += pseudocount
    return counts


def _counts(table: SplitTable, rows: np.ndarray) -> np.ndarray:
    """The counts of rows numbered as `key_at` numbers them: main's taken at once, then the
    few of side's put in (masks over every row cost five times as much, and `take` a third
    of what indexing with the rows costs)."""
    if not table.n_main:
        return table.side.counts[rows]
    counts = np.take(table.main.counts, rows, axis=0, mode="clip")  # side's rows: put in below
    in_side = np.flatnonzero(rows >= table.n_main)
    counts[in_side] = table.side.counts[rows[in_side] - table.n_main]
    return counts


def largest_first(values: np.ndarray, count: int, ties: np.ndarray | None = None) -> np.ndarray:
    """The indices of the `count` largest values, largest first and ties by `ties` (default:
    by index), as a stable argsort of `-values` orders them, without sorting all of them
    (half a million rows of a diff can share one distance: only as many as `count` are
    sorted)."""
    if count <= 0:
        return np.zeros(0, dtype=np.int64)
    if count == 1 and ties is None and values.shape[0]:
        return np.array([np.argmax(values)])  # the first of the largest
    order = np.arange(values.shape[0]) if ties is None else ties
    if count < values.shape[0]:
        threshold = np.partition(values, values.shape[0] - count)[values.shape[0] - count]
        above = np.flatnonzero(values > threshold)
        tied = np.flatnonzero(values == threshold)
        need = count - above.shape[0]
        if tied.shape[0] > need:  # the first of them in `order`
            tied = tied[np.argpartition(order[tied], need - 1)[:need]]
        candidates = np.concatenate([above, tied])
    else:
        candidates = np.arange(values.shape[0])
    return candidates[np.lexsort((order[candidates], -values[candidates]))][:count]


def diff_of_keys(
    before: SplitTable,
    pseudocount_before: np.ndarray,
    after: SplitTable,
    pseudocount_after: np.ndarray,
    keys: np.ndarray,
    top: int,
) -> tuple[int, list[Moved]]:
    """`diff` when the two reads can differ only in `keys` (sorted): a change of a few
    contributions compares their keys, not a million rows."""
    return diff(
        CountsTable(keys, before.aligned(keys)[0]),
        pseudocount_before,
        CountsTable(keys, after.aligned(keys)[0]),
        pseudocount_after,
        top,
    )
