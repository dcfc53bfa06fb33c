"""Back-off on a hand-built table: a key with too few counts of its own is answered by the
keys that agree with it on the most important features, one level per feature dropped."""

import numpy as np
import pytest

from actionpriors.features import FeatureLayout, importance
from actionpriors.priors import TablePrior

LAYOUT = FeatureLayout.of([("a", "01"), ("b", "01"), ("c", "01")], "")
KEYS = ["t.v1:110", "t.v1:100", "t.v1:000"]
COUNTS = np.array([[3.0, 0.0], [2.0, 0.0], [0.0, 4.0]])
ALPHA0 = [0.5, 0.5]


class Fixed:
    """An rng whose uniform draw is given: `sample` then picks a known action."""

    def __init__(self, u: float) -> None:
        self.u = u

    def random(self) -> float:
        return self.u


def table(min_counts: float = 1.0, backoff: bool = True) -> TablePrior:
    return TablePrior.from_counts(
        KEYS, COUNTS, ALPHA0, backoff=backoff, features=LAYOUT, ranking=["a", "b", "c"], min_counts=min_counts
    )


def mean(counts: list[float]) -> np.ndarray:
    alpha = np.array(counts) + ALPHA0
    return alpha / alpha.sum()


@pytest.mark.parametrize(
    ("min_counts", "key", "level", "counts"),
    [
        (1, "t.v1:110", 0, [3, 0]),  # its own
        (1, "t.v1:111", 1, [3, 0]),  # c dropped: 110
        (1, "t.v1:101", 1, [2, 0]),  # c dropped: 100
        (1, "t.v1:010", 2, [0, 4]),  # no key has a=0, b=1: a alone, 000
        (5, "t.v1:110", 2, [5, 0]),  # 3 < 5 of its own and with c dropped; a=1 has 5
        (5, "t.v1:000", 3, [5, 4]),  # a=0 has 4 only: every key pooled
        (10, "t.v1:000", None, [0, 0]),  # not even the pool has 10: alpha0
        (1, "t.v1:1z0", None, [0, 0]),  # not of the layout
    ],
)
def test_each_level_answers_from_the_counts_it_keeps(
    min_counts: float, key: str, level: int | None, counts: list[float]
) -> None:
    prior = table(min_counts)
    assert prior.level(key) == level
    np.testing.assert_allclose(prior.probs(key), mean(counts))
    np.testing.assert_allclose(prior.alpha(key), np.array(counts) + ALPHA0)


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
    low = mean([0, 4])[0]  # "010" backs off to 000: (0.1, 0.9)
    assert prior.sample("t.v1:010", Fixed(low - 0.01)) == 0
    assert prior.sample("t.v1:010", Fixed(low + 0.01)) == 1
    assert (
        TablePrior.from_counts(KEYS, COUNTS, ALPHA0).sample("t.v1:010", Fixed(0.4)) == 0
    )  # alpha0: (0.5, 0.5)


def test_without_backoff_an_unseen_key_is_a_miss() -> None:
    prior = table(backoff=False)
    np.testing.assert_allclose(prior.probs("t.v1:111"), [0.5, 0.5])
    assert prior.coverage() == (0, 1, 0) and prior.level("t.v1:111") is None


def test_the_default_ranking_is_the_tables_own() -> None:
    prior = TablePrior.from_counts(KEYS, COUNTS, ALPHA0, backoff=True, features=LAYOUT)
    assert prior.ranking == importance(LAYOUT, KEYS, COUNTS, ALPHA0).ranking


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


def test_back_off_needs_a_layout() -> None:
    with pytest.raises(ValueError, match="feature layout"):
        TablePrior.from_counts(KEYS, COUNTS, ALPHA0, backoff=True)
