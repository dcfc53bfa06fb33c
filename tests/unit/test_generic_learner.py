"""The learner on any Gymnasium env: state functions, tasks, resets, encoder and action guards."""

import gymnasium as gym
import numpy as np
import pytest

from actionpriors.adapters.frozen_lake import frozen_lake, lake_encoder
from actionpriors.encoders import FunctionEncoder, Occupancy8Encoder, StateEncoder
from actionpriors.envs.grid import GridWorld
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.prior_use import PRIOR_USES
from actionpriors.priors import TablePrior, UniformPrior
from actionpriors.recording import RecordKeys, evaluate_greedy
from actionpriors.tasks import optimal_q

MAP = ["SFFF", "FHFH", "FFFH", "HFFG"]


def _lake_prior(task) -> TablePrior:
    """Argmax counts of the task's optimal Q (one action per state mostly, so some actions
    fall below 0.2 / 4 and every prior use has something to do)."""
    keys = task.observation_keys(lake_encoder(task))
    q = optimal_q(task, 0.95)
    return TablePrior.from_counts(keys, np.eye(4)[np.argmax(q, axis=1)] * 3, 0.1)


@pytest.mark.parametrize("prior_use", PRIOR_USES)
@pytest.mark.parametrize("seed", [3, 4])
def test_on_a_discrete_env_the_generic_and_fast_paths_give_the_same_q_tables(prior_use, seed) -> None:
    tables, curves = [], []
    config = QLearnerConfig(prior_use=prior_use)
    for tabular in (False, True):
        task = frozen_lake(MAP)
        learner = QLearner(4, _lake_prior(task), lake_encoder(task), config, np.random.default_rng(seed))
        # The fast path takes the task (its model); the generic one steps the env.
        curves.append(
            learner.learn_tabular(task, 150, seed=5) if tabular else learner.learn(task.env, 150, seed=5)
        )
        tables.append(learner.to_q_table(16, task.observation_keys(lake_encoder(task))))
    np.testing.assert_array_equal(tables[0], tables[1])
    for field in ("returns", "steps", "terminated", "success"):
        np.testing.assert_array_equal(getattr(curves[0], field), getattr(curves[1], field))
    assert curves[0].terminated.all() and curves[0].success.any()  # a hole or the goal ends each


def test_a_dict_env_needs_a_state_fn_unless_it_has_a_cell() -> None:
    env = gym.make("MountainCar-v0")  # a Box observation: no default Q-table key
    learner = QLearner(
        3, UniformPrior(3), FunctionEncoder("x.v1", str), QLearnerConfig(), np.random.default_rng(0)
    )
    with pytest.raises(TypeError, match="state_fn"):
        learner.learn(env, 1)


def test_a_state_fn_keys_the_q_table() -> None:
    env = GridWorld(np.zeros((1, 4), dtype=bool), goal=3)
    learner = QLearner(
        4,
        UniformPrior(4),
        StateEncoder(),
        QLearnerConfig(),
        np.random.default_rng(0),
        state_fn=lambda obs, info: ("cell", int(obs["cell"])),
    )
    learner.learn(env, 5, seed=0)
    assert set(learner.q_table) <= {("cell", c) for c in range(4)}
    with pytest.raises(TypeError, match="integer states"):
        learner.to_q_table()


def test_reset_seed_holds_the_task_fixed_and_reset_options_pick_the_start() -> None:
    env = RecordKeys(GridWorld(np.zeros((3, 3), dtype=bool), goal=8), StateEncoder())
    learner = QLearner(4, UniformPrior(4), StateEncoder(), QLearnerConfig(), np.random.default_rng(0))
    learner.learn(env, 6, reset_seed=4)
    assert len({t[0][0] for t in env.trajectories()}) == 1, "one seed, one start"
    env.clear()
    learner.learn(env, 6, reset_seed=list(range(6)))
    assert len({t[0][0] for t in env.trajectories()}) > 1
    env.clear()
    learner.learn(env, 3, reset_options={"start": 2})
    assert [t[0][0] for t in env.trajectories()] == ["state.v1:2"] * 3
    with pytest.raises(ValueError):
        learner.learn(env, 3, seed=1, reset_seed=1)


def test_a_prior_built_with_another_encoder_is_refused() -> None:
    prior = TablePrior({"occ8.v1:00000000": [1.0, 2.0, 3.0, 4.0]}, 1.0, encoder="occ8.v1")
    QLearner(4, prior, Occupancy8Encoder(), QLearnerConfig(), np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"encoder 'occ8\.v1'"):
        QLearner(4, prior, StateEncoder(), QLearnerConfig(), np.random.default_rng(0))


def test_action_names_are_checked_against_the_env() -> None:
    env = GridWorld(np.zeros((1, 4), dtype=bool), goal=3)
    prior = TablePrior({"state.v1:0": [1.0] * 4}, 1.0)
    prior.actions = ["N", "S", "W", "E"]  # E and W swapped
    learner = QLearner(4, prior, StateEncoder(), QLearnerConfig(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="actions"):
        learner.learn(env, 1)
    with pytest.raises(ValueError, match="actions"):
        QLearner(5, UniformPrior(5), StateEncoder(), QLearnerConfig(), np.random.default_rng(0)).learn(env, 1)
    # A toy-text env names no actions itself; its task does, in env order.
    lake = frozen_lake(MAP)
    prior.actions = ["N", "S", "E", "W"]
    with pytest.raises(ValueError, match="actions"):
        QLearner(4, prior, StateEncoder(), QLearnerConfig(), np.random.default_rng(0)).learn_tabular(lake, 1)


def test_greedy_evaluation_reports_success_and_return_from_given_starts() -> None:
    env = GridWorld(np.zeros((1, 4), dtype=bool), goal=3, max_episode_steps=10)
    learner = QLearner(4, UniformPrior(4), StateEncoder(), QLearnerConfig(), np.random.default_rng(0))
    learner.learn_tabular(env, 200, seed=0)
    result = evaluate_greedy(learner, env, options=[{"start": s} for s in (0, 1, 2)])
    assert result.success_rate == 1.0
    np.testing.assert_array_equal(result.returns, [98.0, 99.0, 100.0])
    untrained = QLearner(4, UniformPrior(4), StateEncoder(), QLearnerConfig(), np.random.default_rng(0))
    # Lowest-index greedy on an all-zero table walks North into the wall until truncation.
    assert evaluate_greedy(untrained, env, options=[{"start": 0}]).success_rate == 0.0
