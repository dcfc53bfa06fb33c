"""The diff of two reads merges their sorted keys as integers when the keys allow it and as
strings otherwise; either way each key's place and match are those of numpy's sorted union,
and the diff is the one over that union's table, row by row."""

import numpy as np
import pytest

from priorstore.reads.history import CountsTable
from priorstore.ui import key_merge, summaries
from priorstore.ui.split_tables import SplitTable

N_ACTIONS = 3

#: Key shapes: short after a shared prefix (integers), empty and NUL-holding keys, long
#: after the prefix, beyond U+00FF, and prefixes that vary (the last two: strings).
POOLS = {
    "state": [f"state.v1:{i}" for i in range(120)],
    "short": [str(i) for i in range(90)] + ["", "a\x00b", "\xff"],
    "latin": [f"é{i}" + "è" * (i % 3) for i in range(60)],
    "long": [f"occ24.v1:{i:024b}" for i in range(80)],
    "wide": [f"ключ{i}" for i in range(60)],
    "mixed": [f"p{i % 7}" * (i % 5) + str(i) for i in range(90)],
}


def _table(rng: np.random.Generator, pool: list[str]) -> CountsTable:
    keys = np.unique(rng.choice(np.array(pool), rng.integers(0, len(pool) + 1)))
    if rng.random() < 0.3:  # wider than its keys need, as a table moved from another is
        keys = keys.astype(f"U{keys.itemsize // 4 + 3}")
    if rng.random() < 0.2:  # long keys among them make the table's keys objects
        keys = keys.astype(object)
    counts = rng.choice([0.0, 0.5, 1.0, 2.0], size=(keys.shape[0], N_ACTIONS))
    counts[~counts.any(axis=1), 0] = 1.0  # every row of a table has a count
    return CountsTable(keys, counts)


def _reference_diff(
    before: CountsTable, pb: np.ndarray, after: CountsTable, pa: np.ndarray, top: int
) -> tuple[int, list[tuple[str, float, list[float], list[float]]]]:
    """Every key of the sorted union in one table, compared, then fully sorted."""
    union = np.union1d(before.keys.astype(str), after.keys.astype(str))
    a, b = np.zeros((union.shape[0], N_ACTIONS)), np.zeros((union.shape[0], N_ACTIONS))
    a[np.searchsorted(union, before.keys.astype(str))] = before.counts
    b[np.searchsorted(union, after.keys.astype(str))] = after.counts
    a, b = a + pb, b + pa
    mean_a, mean_b = a / summaries.row_sums(a)[:, None], b / summaries.row_sums(b)[:, None]
    distance = 0.5 * summaries.row_sums(np.abs(mean_a - mean_b))
    moved = int(np.count_nonzero(distance > 1e-12))
    order = np.argsort(-distance, kind="stable")[: min(top, moved)]
    return moved, [(str(union[i]), float(distance[i]), mean_a[i].tolist(), mean_b[i].tolist()) for i in order]


@pytest.mark.parametrize("pool", POOLS)
@pytest.mark.parametrize("seed", range(15))
def test_a_merge_places_and_matches_keys_as_numpys_union(pool: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    first, second = _table(rng, POOLS[pool]).keys, _table(rng, POOLS[pool]).keys
    found = key_merge.merged(first, second)
    union = np.union1d(first.astype(str), second.astype(str))
    assert union[found.place_first].tolist() == [str(k) for k in first]
    assert union[found.place_second].tolist() == [str(k) for k in second]
    rows = {str(k): i for i, k in enumerate(second)}
    assert found.match.tolist() == [rows.get(str(k), -1) for k in first]


def test_keys_become_integers_only_when_they_fit_one() -> None:
    def codes(first: list[str], second: list[str]) -> tuple[np.ndarray, np.ndarray] | None:
        return key_merge.order_codes(np.array(first), np.array(second))

    assert codes(["state.v1:1", "state.v1:123456"], ["state.v1:10", "state.v1:99999999"]) is not None
    assert codes(["state.v1:0"], ["state.v1:123456789"]) is None  # nine characters after the prefix
    assert codes(["k1", "k\u0100"], ["k2"]) is None  # past U+00FF
    assert codes([], ["k2"]) is None
    assert key_merge.order_codes(np.array(["a"], dtype=object), np.array(["b"])) is None


@pytest.mark.parametrize("pool", POOLS)
@pytest.mark.parametrize("seed", range(15))
def test_a_diff_is_the_diff_over_every_key_of_the_union(pool: str, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    before, after = _table(rng, POOLS[pool]), _table(rng, POOLS[pool])
    shared = np.intersect1d(before.keys.astype(str), after.keys.astype(str))
    for key in shared[: shared.shape[0] // 2]:  # rows equal in both, which are not compared
        after.counts[np.flatnonzero(after.keys == key)[0]] = before.counts[
            np.flatnonzero(before.keys == key)[0]
        ]
    pb = np.full(N_ACTIONS, 0.5)
    pa = pb if seed % 3 else np.array([0.5, 1.0, 0.5])  # another pseudocount: every row differs
    top = int(rng.integers(0, 15))
    moved, rows = summaries.diff(before, pb, after, pa, top)
    assert (moved, [(m.key, m.distance, m.before, m.after) for m in rows]) == _reference_diff(
        before, pb, after, pa, top
    )


@pytest.mark.parametrize("seed", range(20))
def test_the_sorted_union_and_its_rows_are_numpys(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pool = np.array([f"k{i:0{rng.integers(1, 4)}d}" for i in range(60)])
    first = np.unique(rng.choice(pool, rng.integers(0, 40)))
    second = np.unique(rng.choice(pool, rng.integers(0, 40))).astype("U8")  # wider keys too
    source, rows_first, rows_second = key_merge.sorted_union(first, second)
    union = np.concatenate([first, second])[source]
    assert union.tolist() == np.union1d(first, second).tolist()
    assert union[rows_first].tolist() == first.tolist() and union[rows_second].tolist() == second.tolist()


def _split(rng: np.random.Generator, pool: list[str]) -> SplitTable:
    """A split table as a live one is after writes: some main rows dead, some keys aside."""
    base = _table(rng, pool)
    table = SplitTable.of(base)
    if base.keys.shape[0] and rng.random() < 0.7:
        gone = np.unique(rng.choice(base.keys.astype(str), rng.integers(1, base.keys.shape[0] + 1)))
        rows = np.searchsorted(base.keys.astype(str), gone)
        table = table.changed([], [CountsTable(base.keys[rows], base.counts[rows]).to_delta()])
    if rng.random() < 0.7:
        extra = _table(rng, pool)
        table = table.changed([extra.to_delta()], [])
    return table


@pytest.mark.parametrize("pool", POOLS)
@pytest.mark.parametrize("seed", range(15))
def test_a_diff_of_split_tables_is_the_diff_of_their_merged_tables(pool: str, seed: int) -> None:
    """Dead main rows are no key, and side rows are keys between main's, whichever way the
    keys meet: the diff is that of each table merged into one sorted table first."""
    rng = np.random.default_rng(200 + seed)
    before, after = _split(rng, POOLS[pool]), _split(rng, POOLS[pool])
    pb = np.full(N_ACTIONS, 0.5)
    pa = pb if seed % 3 else np.array([0.5, 1.0, 0.5])
    top = int(rng.integers(0, 15))
    moved, rows = summaries.diff_of_tables(before, pb, after, pa, top)
    assert (moved, [(m.key, m.distance, m.before, m.after) for m in rows]) == _reference_diff(
        before.merged(), pb, after.merged(), pa, top
    )
