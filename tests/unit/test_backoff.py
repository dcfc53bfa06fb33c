"""Back-off on a hand-built table: a key is read against the keys that agree with it on the
most important features, one level per feature dropped, each level's counts blended with the
next coarser one's mean; a key with too few counts of its own is answered from the levels."""

import numpy as np
import pytest

from actionpriors.features import FeatureLayout, backoff_order
from actionpriors.priors import TablePrior

LAYOUT = FeatureLayout.of([("a", "01"), ("b", "01"), ("c", "01")], "")
KEYS = ["t.v1:110", "t.v1:100", "t.v1:000"]
COUNTS = np.array([[3.0, 0.0], [2.0, 0.0], [0.0, 4.0]])
ALPHA0 = [0.5, 0.5]
STRENGTH = 8.0


class Fixed:
    """An rng whose uniform draw is given: `sample` then picks a known action."""

    def __init__(self, u: float) -> None:
        self.u = u

    def random(self) -> float:
        return self.u


def table(min_counts: float = 1.0, backoff: bool = True, strength: float = STRENGTH) -> TablePrior:
    return TablePrior.from_counts(
        KEYS,
        COUNTS,
        ALPHA0,
        backoff=backoff,
        features=LAYOUT,
        ranking=["a", "b", "c"],
        min_counts=min_counts,
        strength=strength,
    )


def blended(chain: list[list[float]], strength: float = STRENGTH) -> np.ndarray:
    """By hand: the coarsest counts plus alpha0, then each finer level's counts plus alpha0
    plus ``strength`` times the coarser one's mean; alpha0 alone for an empty chain."""
    alpha = np.array(ALPHA0, dtype=float)
    for i, counts in enumerate(reversed(chain)):
        coarser = 0.0 if i == 0 else strength * alpha / alpha.sum()
        alpha = np.array(counts, dtype=float) + ALPHA0 + coarser
    return alpha


# Levels of the table: 1 drops c, 2 drops b and c, 3 pools every key. By a's and b's values
# level 1 pools one key each (110, 100, 000); level 2 has a=1: 110 + 100 = (5, 0) and
# a=0: (0, 4); level 3 (5, 4).
@pytest.mark.parametrize(
    ("min_counts", "key", "level", "chain"),
    [
        (1, "t.v1:110", 0, [[3, 0], [5, 0], [5, 4]]),  # its own; level 1 pools no other key
        (1, "t.v1:111", 1, [[3, 0], [5, 0], [5, 4]]),  # unseen: c dropped finds 110
        (1, "t.v1:101", 1, [[2, 0], [5, 0], [5, 4]]),  # c dropped finds 100
        (1, "t.v1:000", 0, [[0, 4], [5, 4]]),  # a=0 pools 000 alone until every key is
        (1, "t.v1:010", 2, [[0, 4], [5, 4]]),  # no key has a=0, b=1: a alone, 000
        (5, "t.v1:110", 2, [[5, 0], [5, 4]]),  # 3 < 5 of its own and with c dropped; a=1 has 5
        (5, "t.v1:000", 3, [[5, 4]]),  # a=0 has 4 only: every key pooled, plus alpha0
        (10, "t.v1:000", None, []),  # not even the pool has 10: alpha0
        (1, "t.v1:1z0", None, []),  # not of the layout
    ],
)
def test_each_key_blends_the_levels_that_pool_more_keys(
    min_counts: float, key: str, level: int | None, chain: list[list[float]]
) -> None:
    prior = table(min_counts)
    assert prior.level(key) == level
    np.testing.assert_allclose(prior.alpha(key), blended(chain))
    np.testing.assert_allclose(prior.probs(key), blended(chain) / blended(chain).sum())


def test_the_blend_by_the_numbers() -> None:
    """110 with strength 2: (5, 4) + alpha0 = (5.5, 4.5), mean (0.55, 0.45); a=1's
    (5, 0) + alpha0 + 2 * that = (6.6, 1.4), mean (6.6, 1.4) / 8; its own (3, 0) + alpha0 +
    2 * that."""
    np.testing.assert_allclose(table(strength=2).alpha("t.v1:110"), [3.5 + 13.2 / 8, 0.5 + 2.8 / 8])
    np.testing.assert_allclose(table(strength=2).alpha("t.v1:110").sum(), 6.0)  # own + alpha0 + strength


def test_a_sparse_key_follows_its_coarser_level_an_often_seen_one_its_own() -> None:
    """Why blend: a key seen once in training (action 1 there) among keys that agree on the
    important feature and chose action 0 twenty times over is, on a new task, more likely
    an action-0 key; seen a hundred times, its own counts win."""
    layout = FeatureLayout.of([("a", "01"), ("b", "01")], "")

    def probs(own: float) -> np.ndarray:
        prior = TablePrior.from_counts(
            ["u.v1:11", "u.v1:10"],
            np.array([[0.0, own], [20.0, 0.0]]),
            ALPHA0,
            backoff=True,
            features=layout,
            ranking=["a", "b"],
        )
        assert prior.level("u.v1:11") == 0
        return prior.probs("u.v1:11")

    assert probs(1)[0] > 0.75
    assert probs(100)[1] > 0.95


def test_coverage_counts_back_off_apart_from_hits_and_misses() -> None:
    prior = table()
    for key in ["t.v1:110", "t.v1:110", "t.v1:111", "t.v1:010", "t.v1:xyz"]:
        prior.probs(key)
    prior.sample("t.v1:111", Fixed(0.5))
    coverage = prior.coverage()
    assert (coverage.hits, coverage.backoff, coverage.misses) == (2, 3, 1)
    assert coverage.share == pytest.approx(2 / 6) and coverage.answered == pytest.approx(5 / 6)
    assert prior.backoff_levels == {1: 2, 2: 1}


def test_sample_draws_from_the_level_that_answers() -> None:
    prior = table()
    answer = blended([[0, 4], [5, 4]])  # "010" backs off to 000, blended with the pool
    low = answer[0] / answer.sum()
    assert prior.sample("t.v1:010", Fixed(low - 0.01)) == 0
    assert prior.sample("t.v1:010", Fixed(low + 0.01)) == 1
    assert (
        TablePrior.from_counts(KEYS, COUNTS, ALPHA0).sample("t.v1:010", Fixed(0.4)) == 0
    )  # alpha0: (0.5, 0.5)


def test_without_backoff_an_unseen_key_is_a_miss() -> None:
    prior = table(backoff=False)
    np.testing.assert_allclose(prior.probs("t.v1:111"), [0.5, 0.5])
    assert prior.coverage() == (0, 1, 0) and prior.level("t.v1:111") is None


def test_the_default_order_is_chosen_forwards_from_the_table() -> None:
    prior = TablePrior.from_counts(KEYS, COUNTS, ALPHA0, backoff=True, features=LAYOUT)
    assert prior.ranking == backoff_order(LAYOUT, KEYS, COUNTS, ALPHA0)


def test_forwards_the_decisive_feature_comes_first_then_the_one_that_splits_what_is_left() -> None:
    """a decides action 0 against 1; among a=1, b decides 1 against 2; c is noise. Alone, a
    leaves the lowest entropy; with a, b does; c comes last."""
    keys = [f"t.v1:{a}{b}{c}" for a in "01" for b in "01" for c in "01"]
    counts = np.array([[4.0, 0, 0]] * 4 + [[0, 3.0, 0], [0, 3.0, 0], [0, 0, 3.0], [0, 0, 3.0]])
    assert backoff_order(LAYOUT, keys, counts, [0.5, 0.5, 0.5]) == ["a", "b", "c"]


def test_bulk_lookups_count_as_single_ones() -> None:
    keys = ["t.v1:110", "t.v1:111", "t.v1:010", "t.v1:abc"]
    calls = np.array([3, 2, 1, 4])
    bulk, single = table(), table()
    bulk.add_lookups(keys, calls)
    for key, n in zip(keys, calls, strict=True):
        for _ in range(n):
            single.probs(key)
    assert bulk.coverage() == single.coverage() == (3, 4, 3)
    assert bulk.backoff_levels == single.backoff_levels


def test_back_off_needs_a_layout_and_a_positive_strength() -> None:
    with pytest.raises(ValueError, match="feature layout"):
        TablePrior.from_counts(KEYS, COUNTS, ALPHA0, backoff=True)
    with pytest.raises(ValueError, match="strength"):
        table(strength=0)
