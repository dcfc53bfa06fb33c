"""The dashboard's summaries moved by a write's keys equal those computed from scratch, after
any sequence of contributions added, retracted and filtered out (a small domain, many
random sequences), and both equal a plain reference (numpy's histogram, a full sort)."""

import threading

import numpy as np
import pytest

from priorstore.reads.history import CountsTable
from priorstore.store.delta import Delta
from priorstore.ui import summaries, tables
from priorstore.ui.split_tables import SplitTable

N_ACTIONS = 4
PSEUDOCOUNT = np.full(N_ACTIONS, 0.25)


def _delta(rng: np.random.Generator) -> Delta:
    """A contribution over a few of 30 keys, with counts that often tie (equal entropies)."""
    keys = np.array(sorted({f"k{int(i):02d}" for i in rng.integers(0, 30, rng.integers(1, 6))}))
    key_index = np.repeat(np.arange(keys.shape[0], dtype=np.int32), 2)
    action = rng.integers(0, N_ACTIONS, key_index.shape[0]).astype(np.int32)
    order = np.lexsort((action, key_index))
    key_index, action = key_index[order], action[order]
    distinct = np.ones(key_index.shape[0], dtype=bool)
    distinct[1:] = (key_index[1:] != key_index[:-1]) | (action[1:] != action[:-1])
    count = rng.choice([0.5, 1.0, 2.0, 1 / 3], distinct.sum())
    return Delta(keys, key_index[distinct], action[distinct], count)


def _reference(table: CountsTable) -> summaries.Informativeness:
    """The figures as the first dashboard drew them: everything from the table, fully sorted."""
    entropy = summaries.normalised_entropy(table.counts + PSEUDOCOUNT)
    totals = table.counts.sum(axis=1)
    entropy_counts, edges = np.histogram(entropy, bins=summaries.ENTROPY_BINS, range=(0.0, 1.0))
    top = max(1.0, float(totals.max())) if totals.size else 1.0
    count_edges = np.concatenate([[0.0], 2.0 ** np.arange(0, int(np.ceil(np.log2(top))) + 2)])
    count_counts, _ = np.histogram(totals, bins=count_edges)

    def rows(order: np.ndarray) -> list[summaries.Certainty]:
        return [summaries.Certainty(str(table.keys[i]), float(entropy[i]), float(totals[i])) for i in order]

    return summaries.Informativeness(
        int(table.keys.shape[0]),
        edges.tolist(),
        entropy_counts.tolist(),
        count_edges.tolist(),
        count_counts.tolist(),
        rows(np.lexsort((-totals, entropy))[: summaries.TOP]),
        rows(np.lexsort((totals, -entropy))[: summaries.TOP]),
    )


def _same(found: summaries.Informativeness, expected: summaries.Informativeness) -> None:
    assert found.n_observations == expected.n_observations
    assert found.entropy_counts == expected.entropy_counts
    assert found.entropy_edges == pytest.approx(expected.entropy_edges, abs=1e-15)
    assert (found.count_edges, found.count_counts) == (expected.count_edges, expected.count_counts)
    for a, b in [(found.most_certain, expected.most_certain), (found.least_certain, expected.least_certain)]:
        # Ties may list other keys; their places in the order may not differ.
        assert [(c.entropy, c.total) for c in a] == [(c.entropy, c.total) for c in b]


@pytest.mark.parametrize("seed", range(20))
def test_moved_summaries_equal_summaries_from_scratch(seed: int) -> None:
    """The live table is a split one (new keys aside, emptied rows dead, merged now and then):
    it holds what the one sorted table holds, and its moved summary what one from scratch does."""
    rng = np.random.default_rng(seed)
    live: list[Delta] = []
    table = SplitTable.of(CountsTable.empty(N_ACTIONS))
    reference = CountsTable.empty(N_ACTIONS)
    summary = summaries.LiveSummary.of(table, PSEUDOCOUNT)
    for step in range(40):
        if live and rng.random() < 0.35:  # a retraction
            added, removed = [], [live.pop(int(rng.integers(len(live))))]
        else:
            added, removed = [_delta(rng)], []
            live.extend(added)
        after = table.changed(added, removed)
        reference = reference.changed(added, removed)
        keys = np.unique(np.concatenate([d.keys for d in [*added, *removed]]))
        summary = summary.moved(table, after, keys, PSEUDOCOUNT)
        table = after
        if step % 13 == 12:  # merged into one table, as the live one is past SIDE_ROWS
            summary, table = summary.compacted(table), table.compacted()
        merged = table.merged()
        assert merged.keys.tolist() == reference.keys.tolist()
        assert np.array_equal(merged.counts, reference.counts)
        assert table.n_observations == reference.keys.shape[0]
        scratch = summaries.LiveSummary.of(SplitTable.of(merged), PSEUDOCOUNT)
        assert np.array_equal(table.merged_rows(summary.entropy, summary.side_entropy), scratch.entropy)
        assert np.array_equal(table.merged_rows(summary.totals, summary.side_totals), scratch.totals)
        _same(summary.informativeness(table), _reference(merged))
        # A filter: the live table without some of its contributions, moved by their keys.
        if len(live) > 2:
            left_out = [live[i] for i in rng.choice(len(live), 2, replace=False)]
            filtered = table.changed([], left_out)
            keys = np.unique(np.concatenate([d.keys for d in left_out]))
            _same(
                summary.moved(table, filtered, keys, PSEUDOCOUNT).informativeness(filtered),
                _reference(reference.changed([], left_out)),
            )


@pytest.mark.parametrize("seed", range(20))
def test_figures_moved_from_a_ranking_equal_those_of_every_row(seed: int, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A filtered read's top lists come from the live table's ranked rows and the rows of the
    keys the filter changes, not from ranking every row: the same lists, ties in the same
    order; when those keys held too many ranked rows the answer is None (rank them all)."""
    monkeypatch.setattr(summaries, "TOP", 2)
    rng = np.random.default_rng(seed)
    deltas = [_delta(rng) for _ in range(25)]
    table = SplitTable.of(CountsTable.empty(N_ACTIONS).changed(deltas[:15], []))
    table = table.changed(deltas[15:], deltas[:3])  # new keys aside, some rows emptied
    summary = summaries.LiveSummary.of(table, PSEUDOCOUNT)
    ranking = summary.ranking(table, 5, 5)  # fewer than the table's rows
    assert not ranking.complete
    answered = 0
    for _ in range(10):
        left_out = [deltas[3 + i] for i in rng.choice(22, int(rng.integers(1, 3)), replace=False)]
        filtered = table.changed([], left_out)
        keys = np.unique(np.concatenate([d.keys for d in left_out]))
        found = summary.moved_figures(ranking, table, filtered, keys, PSEUDOCOUNT)
        if found is None:
            continue
        answered += 1
        assert found == summary.moved(table, filtered, keys, PSEUDOCOUNT).informativeness(filtered)
        _same(found, _reference(filtered.merged()))
    assert answered


def test_a_split_table_looks_keys_up_as_the_sorted_one_does() -> None:
    rng = np.random.default_rng(3)
    deltas = [_delta(rng) for _ in range(30)]
    table = SplitTable.of(CountsTable.empty(N_ACTIONS).changed(deltas[:10], []))
    table = table.changed(deltas[10:], deltas[:6])  # new keys aside, some rows emptied
    reference = CountsTable.empty(N_ACTIONS).changed(deltas[6:], [])
    wanted = [f"k{i:02d}" for i in range(32)]
    found, expected = table.lookup(wanted), reference.lookup(wanted)
    assert np.array_equal(found[1], expected[1])
    assert np.allclose(found[0], expected[0], rtol=0, atol=1e-12)


def test_a_diff_over_the_changed_keys_is_the_diff_over_every_key() -> None:
    rng = np.random.default_rng(7)
    deltas = [_delta(rng) for _ in range(12)]
    before = CountsTable.empty(N_ACTIONS).changed(deltas, [])
    after = before.changed([], deltas[3:5])
    keys = np.unique(np.concatenate([d.keys for d in deltas[3:5]]))
    whole = summaries.diff(before, PSEUDOCOUNT, after, PSEUDOCOUNT, 5)
    few = summaries.diff_of_keys(
        SplitTable.of(before), PSEUDOCOUNT, SplitTable.of(after), PSEUDOCOUNT, keys, 5
    )
    assert whole[0] == few[0]
    assert [(m.key, m.distance, m.before, m.after) for m in whole[1]] == [
        (m.key, m.distance, m.before, m.after) for m in few[1]
    ]


@pytest.mark.parametrize("seed", range(20))
def test_the_largest_come_first_as_a_stable_sort_orders_them(seed: int) -> None:
    rng = np.random.default_rng(seed)
    values = rng.integers(0, 6, rng.integers(0, 50)) / 5  # many ties
    for count in (0, 1, 3, 12, values.shape[0], values.shape[0] + 2):
        expected = np.argsort(-values, kind="stable")[:count]
        assert summaries.largest_first(values, count).tolist() == expected.tolist()
        ties = rng.permutation(values.shape[0])  # ties by another order: a diff's keys
        expected = np.lexsort((ties, -values))[:count]
        assert summaries.largest_first(values, count, ties).tolist() == expected.tolist()


def test_a_result_asked_for_while_it_is_computed_is_computed_once() -> None:
    """A page asking for the diff the keeper is computing ahead waits for it, not a second run."""
    cache, started, release, calls = tables.TableCache(), threading.Event(), threading.Event(), []

    def compute() -> int:
        calls.append(1)
        started.set()
        release.wait(10)
        return 7

    ahead = threading.Thread(target=lambda: cache.result(("diff", "a", "b"), compute))
    ahead.start()
    started.wait(10)
    threading.Timer(0.2, release.set).start()
    assert cache.result(("diff", "a", "b"), compute) == 7
    ahead.join()
    assert calls == [1]

    def failing() -> int:
        raise ValueError("no")

    with pytest.raises(ValueError):
        cache.result(("diff", "c", "d"), failing)
    assert cache.result(("diff", "c", "d"), lambda: 8) == 8  # a failure is not kept
