"""QLearner: what eps-greedy Q-learning with action priors must do for its users."""

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

from actionpriors.encoders import Encoder, Occupancy8Encoder, StateEncoder, observation_rows
from actionpriors.envs.grid import GridWorld
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.prior_use import PRIOR_USES, PriorUse
from actionpriors.priors import ActionPrior, TablePrior, UniformPrior
from actionpriors.schedules import epsilon, learning_rate
from actionpriors.solver import value_iteration

N, S, E, W = range(4)


def _learner(prior: ActionPrior, config: QLearnerConfig, seed: int = 0) -> QLearner:
    return QLearner(prior.n_actions, prior, StateEncoder(), config, np.random.default_rng(seed))


def test_schedules_anneal_from_start_to_end_per_episode() -> None:
    cfg = QLearnerConfig(eps_start=0.5, eps_end=0.1, eps_decay=0.5, lr_start=0.4, lr_end=0.2)
    assert epsilon(cfg, 0) == 0.5
    assert epsilon(cfg, 1) == pytest.approx(0.3)
    assert epsilon(cfg, 200) == pytest.approx(0.1)
    assert learning_rate(cfg, 0) == 0.4
    assert learning_rate(QLearnerConfig(lr_decay=0.9, lr_end=0.1), 1000) == pytest.approx(0.1)


def _greedy_return(learner: QLearner, env: GridWorld, start: int) -> float:
    model = env.transition_table()
    s, total = start, 0.0
    for _ in range(env.max_episode_steps):
        a = learner.greedy(s)
        total += model.reward[s, a]
        s = model.next_state[s, a]
        if s == env.goal:
            break
    return total


def test_learner_reaches_the_optimal_greedy_return_on_a_small_maze() -> None:
    env = gym.make("actionpriors/RandomMaze-v0", maze_seed=3, task_seed=4)
    grid = env.unwrapped
    optimal = value_iteration(*grid.transition_table())
    model = grid.transition_table()
    learner = _learner(UniformPrior(4), QLearnerConfig())
    learner.learn_tabular(env, 300, seed=0)
    for start in grid.start_cells:
        s, best = start, 0.0  # the optimal return, by following argmax of the exact Q
        while s != grid.goal:
            a = int(np.argmax(optimal[s]))
            best += model.reward[s, a]
            s = model.next_state[s, a]
        assert _greedy_return(learner, grid, start) == best


@pytest.mark.parametrize("prior_use", PRIOR_USES)
@pytest.mark.parametrize("seed", [7, 8])
def test_gymnasium_and_tabular_paths_are_identical(prior_use: str, seed: int) -> None:
    curves, tables = [], []
    for tabular in (False, True):
        env = gym.make("actionpriors/LatticeMaze-v0", height=9, width=9, task_seed=2)
        keys = Occupancy8Encoder().keys(env.unwrapped.all_observations())
        # alpha0 0.1 and one count: every key has one supported action (and three pruned).
        prior = TablePrior.from_counts(keys, np.eye(4)[np.arange(len(keys)) % 4], 0.1)
        config = QLearnerConfig(prior_use=prior_use)  # type: ignore[arg-type]
        learner = QLearner(4, prior, Occupancy8Encoder(), config, np.random.default_rng(seed))
        run = learner.learn_tabular if tabular else learner.learn
        curves.append(run(env, 20, seed=11))
        tables.append(learner.to_q_table(81, keys))
    np.testing.assert_array_equal(curves[0].returns, curves[1].returns)
    np.testing.assert_array_equal(curves[0].steps, curves[1].steps)
    np.testing.assert_array_equal(tables[0], tables[1])


@pytest.mark.parametrize("tabular", [False, True])
def test_bootstraps_through_truncation_but_not_termination(tabular: bool) -> None:
    # 0 1 [2 = goal], one step per episode, greedy with q_init 5 and learning rate 1.
    cfg = QLearnerConfig(eps_start=0.0, eps_end=0.0, lr_start=1.0, lr_end=1.0, q_init=5.0)
    seen = set()
    for seed in range(40):
        env = GridWorld(np.zeros((1, 3), dtype=bool), goal=2, max_episode_steps=1)
        learner = _learner(UniformPrior(4), cfg, seed)
        run = learner.learn_tabular if tabular else learner.learn
        run(env, 1, seed=seed)
        changed = np.argwhere(learner.to_q_table() != 5.0)
        assert len(changed) == 1
        s, a = changed[0]
        value = learner.to_q_table()[s, a]
        if (s, a) == (1, E):
            assert value == 100.0, "entering the goal terminates: no bootstrap"
        else:
            reward = env.transition_table().reward[s, a]
            assert value == reward + 0.95 * 5.0, "truncated: bootstrap from the next state"
        seen.add((s, a) == (1, E))
    assert seen == {True, False}


def test_greedy_ties_are_broken_at_random() -> None:
    cfg = QLearnerConfig(eps_start=0.0, eps_end=0.0, lr_start=1.0, lr_end=1.0)
    first_actions = set()
    for seed in range(40):
        env = GridWorld(np.zeros((3, 3), dtype=bool), goal=8, max_episode_steps=1)
        learner = _learner(UniformPrior(4), cfg, seed)
        learner.learn_tabular(env, 1, seed=0)  # same start every time
        first_actions.add(int(np.argwhere(learner.to_q_table() != 0.0)[0][1]))
    assert first_actions == {N, S, E, W}


def test_exploration_draws_from_the_prior() -> None:
    # A prior that (almost) always says East walks straight down the corridor to the goal.
    env = GridWorld(np.zeros((1, 8), dtype=bool), goal=7)
    keys = StateEncoder().keys(env.all_observations())
    east = TablePrior.from_counts(keys, np.tile([0.0, 0.0, 1e6, 0.0], (8, 1)), 1e-6)
    cfg = QLearnerConfig(eps_start=1.0, eps_end=1.0)
    for seed in range(5):
        learner = _learner(east, cfg, seed)
        start = env.reset(seed=seed)[0]["cell"]  # the learner's reset draws the same start
        curve = learner.learn_tabular(env, 1, seed=seed)
        assert curve.steps[0] == 7 - start


def test_learner_and_prior_must_agree_on_actions() -> None:
    with pytest.raises(ValueError):
        QLearner(5, UniformPrior(4), StateEncoder(), QLearnerConfig(), np.random.default_rng(0))


def _prior_from_training_tasks(encoder: Encoder, make_env, seeds: range) -> TablePrior:
    """The store's rule, locally: argmax counts of optimal Q, split among ties."""
    keys: list[str] = []
    counts = []
    for seed in seeds:
        env = make_env(seed).unwrapped
        q = value_iteration(*env.transition_table(), gamma=0.95)
        k, rows = observation_rows(encoder, env.all_observations(), q, env.start_cells)
        best = rows >= rows.max(axis=1, keepdims=True) - 1e-9
        keys += k
        counts.append(best / best.sum(axis=1, keepdims=True))
    return TablePrior.from_counts(keys, np.vstack(counts), 1.0)


@pytest.mark.parametrize(
    ("name", "encoder", "make_env", "prior_use"),
    [
        # eps-QSAP: state priors from other goals in the same maze. They point towards those
        # goals, so the default's lower start for the other moves costs more than it saves
        # here (README, "How a learner uses the prior"); breaking ties by them pays.
        (
            "qsap",
            StateEncoder(),
            lambda s: gym.make("actionpriors/LatticeNoiseMaze-v0", height=15, width=15, task_seed=s),
            "tie_break",
        ),
        # eps-QPAP: perception priors transfer to mazes never seen in training, by default.
        (
            "qpap",
            Occupancy8Encoder(),
            lambda s: gym.make("actionpriors/RandomMaze-v0", size=9, maze_seed=s, task_seed=s),
            QLearnerConfig().prior_use,
        ),
    ],
)
def test_priors_from_training_tasks_speed_up_learning_of_new_tasks(
    name: str, encoder: Encoder, make_env, prior_use: PriorUse
) -> None:
    prior = _prior_from_training_tasks(encoder, make_env, range(100, 120))
    cfg = QLearnerConfig(prior_use=prior_use)
    with_prior, plain = [], []
    for task in range(10):
        for results, p in ((with_prior, prior), (plain, UniformPrior(4))):
            learner = QLearner(4, p, encoder, cfg, np.random.default_rng(task))
            curve = learner.learn_tabular(make_env(task), 10, seed=task)
            results.append(curve.returns.sum())
    test = stats.ttest_rel(with_prior, plain, alternative="greater")
    assert test.pvalue < 0.05, (name, with_prior, plain)
