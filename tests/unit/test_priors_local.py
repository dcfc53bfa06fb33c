"""Local priors: the Dirichlet means and exploration draws a learner gets."""

import numpy as np
import pytest
from scipy import stats

from actionpriors.priors import TablePrior, UniformPrior


def test_from_counts_adds_alpha0_and_sums_repeated_keys() -> None:
    counts = np.array([[1.0, 0, 0, 0], [0, 2, 0, 0], [1, 0, 0, 0]])
    prior = TablePrior.from_counts(["a", "b", "a"], counts, 0.5)
    assert prior.alpha("a").tolist() == [2.5, 0.5, 0.5, 0.5]
    np.testing.assert_allclose(prior.probs("b"), [0.5 / 4, 2.5 / 4, 0.5 / 4, 0.5 / 4])
    assert len(prior) == 2 and "a" in prior and "zz" not in prior


def test_unseen_keys_fall_back_to_alpha0() -> None:
    prior = TablePrior.from_counts(["a"], np.array([[5.0, 0, 0]]), [1.0, 2.0, 1.0])
    assert prior.alpha("never-seen").tolist() == [1.0, 2.0, 1.0]
    np.testing.assert_allclose(prior.probs("never-seen"), [0.25, 0.5, 0.25])


def test_samples_follow_the_dirichlet_mean() -> None:
    prior = TablePrior({"o": np.array([6.0, 1.0, 2.0, 1.0])}, 1.0)
    rng = np.random.default_rng(1)
    draws = [prior.sample("o", rng) for _ in range(20_000)]
    observed = np.bincount(draws, minlength=4)
    expected = prior.probs("o") * len(draws)
    assert stats.chisquare(observed, expected).pvalue > 1e-3


def test_snapshot_alpha_already_includes_alpha0() -> None:
    snapshot = {
        "version": 7,
        "actions": ["N", "S", "E", "W"],
        "alpha0": [1.0, 1.0, 1.0, 1.0],
        "observations": ["occ8.v1:00000000", "occ8.v1:11100000"],
        "alpha": [[1.0, 1.0, 1.0, 1.0], [1.0, 9.0, 1.0, 1.0]],
    }
    prior = TablePrior.from_snapshot(snapshot)
    assert prior.version == 7 and prior.actions == ["N", "S", "E", "W"]
    assert prior.alpha("occ8.v1:11100000").tolist() == [1.0, 9.0, 1.0, 1.0]
    np.testing.assert_allclose(prior.probs("occ8.v1:11100000"), [1 / 12, 9 / 12, 1 / 12, 1 / 12])


def test_update_replaces_the_table_in_place() -> None:
    prior = TablePrior({"old": np.array([1.0, 3.0])}, 1.0)
    prior.update(["new"], [[4.0, 1.0]], [2.0, 2.0])
    assert "old" not in prior
    np.testing.assert_allclose(prior.probs("new"), [0.8, 0.2])
    np.testing.assert_allclose(prior.probs("old"), [0.5, 0.5])
    assert prior.sample("new", np.random.default_rng(0)) in (0, 1)


def test_invalid_tables_are_rejected() -> None:
    with pytest.raises(ValueError):
        TablePrior({"o": np.array([0.0, 1.0])}, 1.0)
    with pytest.raises(ValueError):
        TablePrior({}, 1.0)  # cannot know the number of actions
    with pytest.raises(ValueError):
        TablePrior.from_counts(["a", "b"], np.ones((3, 2)), 1.0)


def test_uniform_prior_is_plain_q_learning_exploration() -> None:
    prior = UniformPrior(5)
    np.testing.assert_allclose(prior.probs("anything"), np.full(5, 0.2))
    rng = np.random.default_rng(0)
    observed = np.bincount([prior.sample("x", rng) for _ in range(10_000)], minlength=5)
    assert stats.chisquare(observed).pvalue > 1e-3


def test_a_total_pseudocount_is_spread_over_the_actions() -> None:
    prior = TablePrior.from_counts(["k"], np.array([[3.0, 0.0, 0.0, 1.0]]), pseudocount_total=2.0)
    np.testing.assert_allclose(prior.alpha("k"), [3.5, 0.5, 0.5, 1.5])
    np.testing.assert_allclose(prior.alpha("unseen"), [0.5] * 4)
    with pytest.raises(ValueError):
        TablePrior.from_counts(["k"], np.ones((1, 4)), 1.0, pseudocount_total=2.0)
    # The same total keeps a never-optimal action's share small however many actions there are.
    for n in (4, 32):
        counts = np.zeros((1, n))
        counts[0, 0] = 10.0
        total, per_action = (
            TablePrior.from_counts(["k"], counts, **kw)
            for kw in ({"pseudocount_total": 1.0}, {"alpha0": 1.0})
        )
        assert total.probs("k")[1:].sum() < 0.1 and (n == 4 or per_action.probs("k")[1:].sum() > 0.7)
