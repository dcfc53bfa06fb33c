"""The counting rules of DESIGN.md, checked in numpy against counts worked out by hand."""

from typing import ClassVar

import numpy as np
import pytest

from priorstore.counting.deltas import q_function_delta, sum_deltas, tied_actions, trajectory_delta
from priorstore.counting.dirichlet import dirichlet_rows, transform
from priorstore.store.delta import Delta


def cells(delta: Delta) -> dict[tuple[str, int], float]:
    """A delta as {(observation, action): count}, the form the expectations are written in."""
    return {
        (str(key), int(action)): float(count)
        for key, action, count in zip(delta.row_keys(), delta.action, delta.count, strict=True)
    }


def q_delta(observations: list[str], q: list[list[float]], weight: float = 1.0, tie_policy: str = "split"):
    """The delta of a Q-function given one observation key per row, as the service builds it."""
    keys, obs_index = np.unique(np.asarray(observations, dtype=str), return_inverse=True)
    return q_function_delta(keys, obs_index, np.asarray(q, dtype=np.float64), weight, tie_policy)


def steps_delta(
    trajectories: list[list[tuple[str, int]]], mode: str, weight: float = 1.0, n_actions: int = 3
):
    """The delta of trajectories of (obs, action index) steps; -1 is a step without an action."""
    obs = [o for trajectory in trajectories for o, _ in trajectory]
    keys, obs_index = np.unique(np.asarray(obs, dtype=str), return_inverse=True)
    trajectory_id = np.asarray([t for t, trajectory in enumerate(trajectories) for _ in trajectory])
    action = np.asarray([a for trajectory in trajectories for _, a in trajectory])
    return trajectory_delta(keys, trajectory_id, obs_index, action, weight, mode, n_actions)


class TestQFunctionArgmax:
    def test_unique_argmax_gets_the_weight(self):
        delta = q_delta(["a", "b"], [[0.0, 5.0, 1.0], [-1.0, -3.0, -2.0]])
        assert cells(delta) == {("a", 1): 1.0, ("b", 0): 1.0}

    def test_weight_scales_every_row(self):
        delta = q_delta(["a", "b"], [[0.0, 5.0, 1.0], [2.0, 3.0, 3.0]], weight=0.25)
        assert cells(delta) == {("a", 1): 0.25, ("b", 1): 0.125, ("b", 2): 0.125}

    def test_rows_sharing_an_observation_each_count(self):
        delta = q_delta(
            ["s", "s", "s", "t", "s"],
            [[1, 0, 0], [1, 0, 0], [0, 0, 1], [0, 1, 0], [1, 0, 0]],
            weight=2.0,
        )
        assert cells(delta) == {("s", 0): 6.0, ("s", 2): 2.0, ("t", 1): 2.0}

    def test_delta_is_sparse_and_sorted_by_key_then_action(self):
        delta = q_delta(["z", "a", "m", "a"], [[0, 0, 1], [0, 1, 0], [1, 0, 0], [1, 0, 0]])
        assert delta.keys.tolist() == ["a", "m", "z"]
        assert list(zip(delta.row_keys().tolist(), delta.action.tolist(), strict=True)) == [
            ("a", 0),
            ("a", 1),
            ("m", 0),
            ("z", 2),
        ]
        assert delta.n_cells == 4
        assert np.all(delta.count > 0)


class TestTiePolicies:
    Q: ClassVar = [[3.0, 3.0, 1.0], [7.0, 7.0, 7.0], [0.0, 2.0, 2.0]]
    OBS: ClassVar = ["a", "b", "c"]

    def test_split_shares_the_weight_among_the_tied(self):
        delta = q_delta(self.OBS, self.Q, weight=3.0, tie_policy="split")
        assert cells(delta) == pytest.approx(
            {
                ("a", 0): 1.5,
                ("a", 1): 1.5,
                ("b", 0): 1.0,
                ("b", 1): 1.0,
                ("b", 2): 1.0,
                ("c", 1): 1.5,
                ("c", 2): 1.5,
            }
        )
        # each row hands out exactly its weight
        assert delta.count.sum() == pytest.approx(3 * 3.0)

    def test_all_gives_the_full_weight_to_each_tied(self):
        delta = q_delta(self.OBS, self.Q, weight=3.0, tie_policy="all")
        assert cells(delta) == {
            ("a", 0): 3.0,
            ("a", 1): 3.0,
            ("b", 0): 3.0,
            ("b", 1): 3.0,
            ("b", 2): 3.0,
            ("c", 1): 3.0,
            ("c", 2): 3.0,
        }

    def test_first_gives_it_to_the_lowest_index(self):
        delta = q_delta(self.OBS, self.Q, weight=3.0, tie_policy="first")
        assert cells(delta) == {("a", 0): 3.0, ("b", 0): 3.0, ("c", 1): 3.0}

    @pytest.mark.parametrize(
        ("row", "tied"),
        [
            # |max| <= 1: the tolerance is 1e-9 absolute
            ([1.0, 1.0 - 0.5e-9, 0.0], [True, True, False]),
            ([1.0, 1.0 - 2e-9, 0.0], [True, False, False]),
            ([1e-12, 0.0, -1.0], [True, True, False]),
            # |max| > 1: the tolerance is relative, 1e-9 * |max|
            ([1e6, 1e6 - 5e-4, 0.0], [True, True, False]),
            ([1e6, 1e6 - 2e-3, 0.0], [True, False, False]),
            ([-1e6 - 5e-4, -1e6, -2e6], [True, True, False]),
            ([-1e6 - 2e-3, -1e6, -2e6], [False, True, False]),
        ],
    )
    def test_ties_are_within_1e_9_of_max_1_abs_max(self, row, tied):
        assert tied_actions(np.asarray([row])).tolist() == [tied]

    def test_near_ties_split_like_exact_ties(self):
        delta = q_delta(["a"], [[10.0, 10.0 - 5e-9, 9.0]], tie_policy="split")
        assert cells(delta) == {("a", 0): 0.5, ("a", 1): 0.5}


class TestTrajectories:
    TRAJECTORIES: ClassVar = [
        [("a", 0), ("b", 1), ("a", 0), ("a", 2), ("c", -1)],
        [("a", 0), ("b", 1), ("b", 1)],
    ]

    def test_presence_counts_each_distinct_pair_once_per_trajectory(self):
        delta = steps_delta(self.TRAJECTORIES, "presence")
        assert cells(delta) == {("a", 0): 2.0, ("a", 2): 1.0, ("b", 1): 2.0}

    def test_visits_counts_every_step(self):
        delta = steps_delta(self.TRAJECTORIES, "visits", weight=0.5)
        assert cells(delta) == {("a", 0): 1.5, ("a", 2): 0.5, ("b", 1): 1.5}

    def test_a_final_step_without_action_counts_nothing(self):
        delta = steps_delta([[("a", 1), ("end", -1)]], "presence")
        assert cells(delta) == {("a", 1): 1.0}
        assert delta.keys.tolist() == ["a"]  # the final observation brings no empty row

    def test_a_trajectory_of_one_final_step_counts_nothing(self):
        delta = steps_delta([[("end", -1)]], "visits")
        assert delta.n_cells == 0


class TestDeltaAlgebra:
    def test_summing_and_negating_deltas(self):
        first = q_delta(["a", "b"], [[1, 0, 0], [0, 1, 1]])
        second = q_delta(["b", "c"], [[0, 1, 0], [0, 0, 1]], weight=2.0)
        total = sum_deltas([first, second], 3)
        assert cells(total) == {("a", 0): 1.0, ("b", 1): 2.5, ("b", 2): 0.5, ("c", 2): 2.0}
        cancelled = sum_deltas([first, second, second.negated()], 3)
        assert {cell: count for cell, count in cells(cancelled).items() if count != 0} == cells(first)

    def test_sum_of_no_deltas_is_empty(self):
        assert sum_deltas([], 4).n_cells == 0

    def test_bytes_round_trip_is_exact(self):
        delta = q_delta(["x", "y", "y"], [[1, 1, 1], [0, 2, 1], [5, 5, 0]], weight=0.1)
        again = Delta.from_bytes(delta.to_bytes())
        assert again.keys.tolist() == delta.keys.tolist()
        np.testing.assert_array_equal(again.key_index, delta.key_index)
        np.testing.assert_array_equal(again.action, delta.action)
        np.testing.assert_array_equal(again.count, delta.count)


class TestPriorTransforms:
    ALPHA = np.array([[1.0, 2.0, 7.0], [0.5, 0.5, 1.0]])

    def test_mean_is_alpha_over_its_sum(self):
        np.testing.assert_allclose(transform(self.ALPHA, "mean", None), [[0.1, 0.2, 0.7], [0.25, 0.25, 0.5]])

    def test_alpha_is_returned_raw(self):
        np.testing.assert_array_equal(transform(self.ALPHA, "alpha", None), self.ALPHA)

    def test_samples_are_distributions_with_the_dirichlet_mean(self):
        alpha = np.repeat(self.ALPHA[:1], 20_000, axis=0)
        theta = dirichlet_rows(alpha, np.random.default_rng(7))
        np.testing.assert_allclose(theta.sum(axis=1), 1.0)
        assert np.all(theta >= 0)
        np.testing.assert_allclose(theta.mean(axis=0), [0.1, 0.2, 0.7], atol=0.01)

    def test_samples_are_reproducible_by_seed(self):
        first = transform(self.ALPHA, "sample", 42)
        np.testing.assert_array_equal(first, transform(self.ALPHA, "sample", 42))
        assert not np.array_equal(first, transform(self.ALPHA, "sample", 43))
