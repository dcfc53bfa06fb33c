"""Back-off on a hand-built table: a key is read against the keys that agree with it on the
most important features, one level per feature dropped, each level's counts blended with the
other keys of the next coarser level by a strength fitted per level; a key with too few
counts of its own is answered from the levels."""

import math

import numpy as np
import pytest

from actionpriors.features import STRENGTHS, FeatureLayout, backoff_order, log_gamma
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


def table(min_counts: float = 1.0, backoff: bool = True, strength: float | None = STRENGTH) -> TablePrior:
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


def against(counts: list[float], parent: np.ndarray, strength: float = STRENGTH) -> np.ndarray:
    """By hand: a group's counts plus alpha0 plus ``strength`` times the mean of its parent's
    Dirichlet parameters without the group's own counts (the other keys of the parent)."""
    others = parent - counts
    return np.array(counts) + ALPHA0 + strength * others / others.sum()


# Levels of the table: 1 drops c, 2 drops b and c, 3 pools every key. Level 3 is (5, 4);
# level 2 by a: a=1 is 110 + 100 = (5, 0), a=0 is 000's (0, 4), each read against the other
# a's counts; level 1 by a and b: 11 and 10 read against each other, 00 alone in a=0 (it
# answers as a=0 does); level 0 pools one key each, as level 1 does.
POOL = np.array([5.0, 4.0]) + ALPHA0
A1 = against([5, 0], POOL)
A0 = against([0, 4], POOL)
AB11 = against([3, 0], A1)
AB10 = against([2, 0], A1)


@pytest.mark.parametrize(
    ("min_counts", "key", "level", "alpha"),
    [
        (1, "t.v1:110", 0, AB11),  # its own, read against 100
        (1, "t.v1:111", 1, AB11),  # unseen: c dropped finds 110
        (1, "t.v1:101", 1, AB10),  # c dropped finds 100
        (1, "t.v1:000", 0, A0),  # a=0 holds 000 alone: it is read against a=1
        (1, "t.v1:010", 2, A0),  # no key has a=0, b=1: a alone, 000
        (5, "t.v1:110", 2, A1),  # 3 < 5 of its own and with c dropped; a=1 has 5
        (5, "t.v1:000", 3, POOL),  # a=0 has 4 only: every key pooled, plus alpha0
        (10, "t.v1:000", None, np.array(ALPHA0)),  # not even the pool has 10: alpha0
        (1, "t.v1:1z0", None, np.array(ALPHA0)),  # not of the layout
    ],
)
def test_each_key_is_read_against_the_other_keys_of_its_coarser_levels(
    min_counts: float, key: str, level: int | None, alpha: np.ndarray
) -> None:
    prior = table(min_counts)
    assert prior.level(key) == level
    np.testing.assert_allclose(prior.alpha(key), alpha)
    np.testing.assert_allclose(prior.probs(key), alpha / alpha.sum())


def test_the_blend_by_the_numbers() -> None:
    """110 with strength 2: the pool (5, 4) + alpha0 = (5.5, 4.5); a=1's (5, 0) + alpha0 +
    2 * the mean of the rest, (0.5, 4.5) / 5, is (5.7, 2.3); 110's (3, 0) + alpha0 + 2 * the
    mean of a=1 without it, (2.7, 2.3) / 5."""
    np.testing.assert_allclose(table(strength=2).alpha("t.v1:110"), [3.5 + 5.4 / 5, 0.5 + 4.6 / 5])
    np.testing.assert_allclose(table(strength=2).alpha("t.v1:110").sum(), 6.0)  # own + alpha0 + strength


def test_an_irrelevant_feature_gets_a_large_strength_a_decisive_one_a_small_one() -> None:
    """a decides the action (a=0: mostly 0, a=1: mostly 1); b splits each a into two keys
    with the same counts. The fit collapses b's level onto a's (the largest strength) and
    keeps a's groups apart from the pool (the smallest)."""
    layout = FeatureLayout.of([("a", "01"), ("b", "01")], "")
    keys = ["t.v1:00", "t.v1:01", "t.v1:10", "t.v1:11"]
    counts = np.array([[5.0, 1.0], [5.0, 1.0], [1.0, 5.0], [1.0, 5.0]])
    prior = TablePrior.from_counts(keys, counts, ALPHA0, backoff=True, features=layout, ranking=["a", "b"])
    assert prior.strengths == [STRENGTHS[-1], STRENGTHS[0], None]  # levels 0, 1, 2
    a0_group = np.array([10.5, 2.5]) + STRENGTHS[0] * np.array([2.5, 10.5]) / 13  # a=0 against a=1
    other_key = a0_group - [5, 1]  # 01, the key that differs from 00 in b alone
    np.testing.assert_allclose(prior.probs("t.v1:00"), other_key / other_key.sum(), atol=1e-3)


def test_a_sparse_key_follows_the_keys_that_agree_an_often_seen_one_its_own() -> None:
    """Why blend: a key seen once in training (action 1 there) among keys that agree on the
    important feature and chose action 0 three times in four is, on a new task, more likely
    an action-0 key; seen a hundred times, its own counts win: the fit gives b's level a
    large strength in the first table and a small one in the second."""
    layout = FeatureLayout.of([("a", "01"), ("b", "01234")], "")
    keys = [f"u.v1:1{b}" for b in "01234"]

    def probs(own: float) -> np.ndarray:
        counts = np.array([[15.0, 5.0]] * 4 + [[0.0, own]])
        prior = TablePrior.from_counts(
            keys, counts, ALPHA0, backoff=True, features=layout, ranking=["a", "b"]
        )
        assert prior.level("u.v1:14") == 0
        return prior.probs("u.v1:14")

    assert probs(1)[0] > 0.7
    assert probs(100)[1] > 0.95


def test_log_gamma_matches_the_standard_library() -> None:
    x = np.array([1e-3, 0.1, 0.5, 1.0, 2.5, 10.0, 1e4])
    np.testing.assert_allclose(log_gamma(x), [math.lgamma(v) for v in x], atol=1e-9)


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
    low = A0[0] / A0.sum()  # "010" backs off to a=0, 000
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
