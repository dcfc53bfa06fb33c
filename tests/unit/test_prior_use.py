"""How a learner uses its prior (QLearnerConfig.prior_use), on tiny hand-built tasks."""

import gymnasium as gym
import numpy as np
import pytest

from actionpriors.adapters.toy_text import cliff_walking
from actionpriors.encoders import StateEncoder
from actionpriors.envs.grid import GridWorld
from actionpriors.envs.mazes import NoiseMaze
from actionpriors.learner import QLearner, QLearnerConfig, step_cost_of
from actionpriors.prior_use import PRIOR_USES
from actionpriors.priors import TablePrior, UniformPrior
from actionpriors.solver import value_iteration
from actionpriors.tasks import ToyTextTask

N, S, E, W = range(4)
GREEDY = {"eps_start": 0.0, "eps_end": 0.0}
EXPLORE = {"eps_start": 1.0, "eps_end": 1.0}


def corridor(n: int = 4, steps: int = 1000) -> GridWorld:
    """0 1 .. [n-1 = goal]: every optimal move is E."""
    return GridWorld(np.zeros((1, n), dtype=bool), goal=n - 1, max_episode_steps=steps)


def prior_for(env: GridWorld, mean_by_cell: dict[int, list[float]]) -> TablePrior:
    """A state prior with exactly these means (alpha scaled up), other cells unseen."""
    keys = StateEncoder().keys(env.all_observations())
    return TablePrior({keys[c]: np.asarray(m) * 1000 for c, m in mean_by_cell.items()}, 1.0)


def learner(prior, seed: int = 0, **config) -> QLearner:
    return QLearner(4, prior, StateEncoder(), QLearnerConfig(**config), np.random.default_rng(seed))


def first_actions(env: GridWorld, prior, start: int, runs: int = 400, **config) -> np.ndarray:
    """How often each action is the first one taken from ``start`` (one step per run)."""
    env = GridWorld(env.blocked, goal=env.goal, max_episode_steps=1)
    counts = np.zeros(4)
    for seed in range(runs):
        agent = learner(prior, seed, lr_start=1.0, lr_end=1.0, **config)
        agent.learn_tabular(env, 1, reset_options={"start": start})
        counts[
            [a for a in range(4) if agent.q_table[start][a] != agent.initial_values(f"state.v1:{start}")[a]]
        ] += 1
    return counts / runs


SKEWED = [0.04, 0.04, 0.88, 0.04]  # E supported; N, S, W below 0.2 / 4 = 0.05


def test_explore_uses_the_prior_only_on_epsilon_draws() -> None:
    env = corridor()
    prior = prior_for(env, {1: SKEWED})
    greedy = first_actions(env, prior, 1, prior_use="explore", **GREEDY)
    np.testing.assert_allclose(greedy, 0.25, atol=0.07)  # greedy ties: uniform, whatever the prior says
    explored = first_actions(env, prior, 1, prior_use="explore", **EXPLORE)
    np.testing.assert_allclose(explored, SKEWED, atol=0.05)


def test_tie_break_breaks_greedy_ties_by_the_prior() -> None:
    env = corridor()
    prior = prior_for(env, {1: SKEWED})
    np.testing.assert_allclose(
        first_actions(env, prior, 1, prior_use="tie_break", **GREEDY), SKEWED, atol=0.05
    )
    # An unseen cell breaks ties uniformly, as under a uniform prior.
    np.testing.assert_allclose(first_actions(env, prior, 0, prior_use="tie_break", **GREEDY), 0.25, atol=0.07)


def test_optimism_starts_unsupported_actions_pessimistic_but_still_explores_them() -> None:
    env = corridor()
    prior = prior_for(env, {1: SKEWED})
    agent = learner(prior, prior_use="optimism", step_cost=1.0)
    np.testing.assert_allclose(agent.initial_values("state.v1:1"), [-19.0, -19.0, 0.0, -19.0])  # -0.95/0.05
    assert agent.initial_values("state.v1:0") == [0.0] * 4  # unseen: all supported
    assert learner(prior, prior_use="optimism", q_unsupported=-3.0).initial_values("state.v1:1")[0] == -3.0
    np.testing.assert_allclose(first_actions(env, prior, 1, prior_use="optimism", **GREEDY), [0, 0, 1, 0])
    np.testing.assert_allclose(
        first_actions(env, prior, 1, prior_use="optimism", **EXPLORE), SKEWED, atol=0.05
    )


ONLY_W = [0.04, 0.04, 0.04, 0.88]  # W supported; N, S, E not


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.95, 0.99])
def test_optimism_starts_unsupported_actions_one_step_above_the_value_of_a_loop(gamma: float) -> None:
    # A move that only loops at unit cost converges to -1/(1-gamma) from above.
    config = QLearnerConfig(gamma=gamma, prior_use="optimism")
    assert config.unsupported_start(1.0) == pytest.approx(-1.0 / (1.0 - gamma) + 1.0)
    assert config.unsupported_start(3.0) == pytest.approx(3 * (-1.0 / (1.0 - gamma) + 1.0))
    assert config.unsupported_start(0.0) == config.q_init  # no step cost: nothing starts lower


def test_optimism_abandons_a_wrong_supported_move_that_only_loops() -> None:
    # Cell 1's prior supports only W (back to cell 0, whose prior supports only E): a loop
    # at unit cost, its Q falling towards -1/(1-0.95) = -20 and never below. Greedy leaves
    # it once its Q sinks under the unsupported moves' start (-19), reaches the goal, and
    # then takes the optimal path; started at -20 it loops for the whole episode.
    env = corridor(4, steps=1000)
    prior = prior_for(env, {0: SKEWED, 1: ONLY_W, 2: SKEWED})
    for seed in range(3):
        fresh = [learner(prior, seed, prior_use="optimism", **GREEDY) for _ in range(3)]
        from_cell_0 = {"start": 0}
        curves = [
            fresh[0].learn_tabular(env, 3, reset_options=from_cell_0),  # compiled when numba is here
            fresh[1].learn_tabular(env, 3, reset_options=from_cell_0, compiled=False),
            fresh[2].learn(env, 3, reset_options=from_cell_0),
        ]
        for curve in curves:
            np.testing.assert_array_equal(curve.steps, curves[0].steps)
            assert curve.success.all()
            assert curve.steps[0] <= 1 + 2 * 100  # W abandoned within 100 visits of cell 1
            assert curve.steps[1:].tolist() == [3, 3]
        trapped = learner(prior, seed, prior_use="optimism", q_unsupported=-20.0, **GREEDY)
        stuck = trapped.learn_tabular(env, 3, reset_options={"start": 0})
        assert not stuck.success.any()
        assert stuck.steps.tolist() == [1000, 1000, 1000]


def test_prune_removes_unsupported_actions_from_greedy_steps_and_exploration() -> None:
    env = corridor()
    prior = prior_for(env, {1: SKEWED})
    for config in (GREEDY, EXPLORE):
        np.testing.assert_allclose(first_actions(env, prior, 1, prior_use="prune", **config), [0, 0, 1, 0])
    # A support of 0.5 / 4 = 0.125 prunes only N here, and exploration draws the three
    # others in proportion to their prior mean.
    two = [0.1, 0.4, 0.35, 0.15]
    prior = prior_for(env, {1: two})
    drawn = first_actions(env, prior, 1, prior_use="prune", support=0.5, **EXPLORE)
    np.testing.assert_allclose(drawn, [0, 0.4 / 0.9, 0.35 / 0.9, 0.15 / 0.9], atol=0.06)


def test_prune_leaves_pruned_actions_out_of_the_bootstrap() -> None:
    # With q_init 0 (optimistic) a pruned action kept at 0 in max(Q[s']) would hold every
    # value at -1 + 0.95 * 0. Excluded, learning reaches the exact optimal Q of the moves E.
    env = corridor(4)
    prior = prior_for(env, {c: SKEWED for c in range(3)})
    agent = learner(prior, prior_use="prune", lr_start=1.0, lr_end=1.0)
    agent.learn_tabular(env, 60, seed=0)
    optimal = value_iteration(*env.transition_table())
    q = agent.to_q_table(4)
    np.testing.assert_allclose(q[:3, E], optimal[:3, E])
    assert np.all(np.isneginf(q[:3, [N, S, W]]))


def test_prune_never_removes_every_action() -> None:
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(2, 9))
        mean = rng.dirichlet(np.full(n, 0.3))
        prior = TablePrior({"k": mean * 10}, 1e-9)
        config = QLearnerConfig(prior_use="prune", support=float(rng.uniform(0, 1)))
        row = QLearner(n, prior, StateEncoder(), config, rng).initial_values("k")
        assert any(np.isfinite(row)), (mean, config.support)


@pytest.mark.parametrize("prior_use", PRIOR_USES)
def test_unseen_observations_behave_exactly_as_under_a_uniform_prior(prior_use: str) -> None:
    env = GridWorld(np.zeros((3, 3), dtype=bool), goal=8)
    elsewhere = TablePrior({"state.v1:999": [0.1, 0.1, 5.0, 0.1]}, 1.0)  # knows no cell of env
    curves = []
    for prior in (elsewhere, UniformPrior(4)):
        agent = learner(prior, 3, prior_use=prior_use)
        curves.append(agent.learn_tabular(env, 30, seed=1))
        curves.append(agent.learn(env, 5, seed=2))
    for a, b in zip(curves[:2], curves[2:], strict=True):
        np.testing.assert_array_equal(a.returns, b.returns)
        np.testing.assert_array_equal(a.steps, b.steps)


def test_an_unknown_prior_use_or_support_is_refused() -> None:
    with pytest.raises(ValueError):
        QLearnerConfig(prior_use="greedy")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        QLearnerConfig(support=1.5)


def lake_row(desc: str = "SFFFG") -> ToyTextTask:
    """A one-row FrozenLake: sparse rewards (0 a step, 1 at the goal); every optimal move is E."""
    return ToyTextTask(gym.make("FrozenLake-v1", desc=[desc], is_slippery=False))


LAKE_E = [0.04, 0.04, 0.88, 0.04]  # FrozenLake's order is W, S, E, N: E supported


def lake_prior(task: ToyTextTask, cells: range, mean: list[float]) -> TablePrior:
    keys = StateEncoder().keys(range(len(task.tabular_model().terminal)))
    return TablePrior({keys[c]: np.asarray(mean) * 1000 for c in cells}, 1.0, encoder="state.v1")


def test_the_step_cost_comes_from_the_task_or_from_the_rewards_seen() -> None:
    assert step_cost_of(corridor().tabular_model()) == 1.0
    maze = NoiseMaze(maze_seed=1, task_seed=2, extra_actions=4)  # its walls' rows are inert (0)
    assert step_cost_of(maze.tabular_model(), maze.live_states) == 1.0
    assert step_cost_of(lake_row().tabular_model()) == 0.0
    assert step_cost_of(cliff_walking().tabular_model()) == 1.0
    for task_or_env, expected in ((corridor(), 1.0), (lake_row(), 0.0), (lake_row().env, 0.0)):
        agent = learner(UniformPrior(4))
        agent.learn(task_or_env, 2, seed=0)
        assert agent.step_cost == expected
    raw = gym.make("FrozenLake-v1", desc=["SFFFG"], is_slippery=False)  # no task: rewards seen
    agent = learner(UniformPrior(4))
    agent.learn(raw, 2, seed=0)
    assert agent.step_cost == 0.0


def test_guided_with_sparse_rewards_tries_the_prior_first_and_starts_nothing_lower() -> None:
    task = lake_row()
    prior = lake_prior(task, range(4), LAKE_E)
    agent = learner(prior, prior_use="guided", **GREEDY)
    agent.learn_tabular(task, 1, seed=0)
    # No step cost: every action starts at q_init, so none is made unreachable...
    assert agent.step_cost == 0.0
    assert agent.initial_values("state.v1:1") == [0.0] * 4

    # ...and the prior orders the tied greedy steps: E with probability 0.88 at each, so
    # most first episodes go straight to the goal, where uniform ties wander.
    def first_episode_steps(use: str) -> np.ndarray:
        runs = [learner(prior, seed, prior_use=use, **GREEDY).learn_tabular(task, 1) for seed in range(200)]
        return np.array([curve.steps[0] for curve in runs])

    guided, uniform = first_episode_steps("guided"), first_episode_steps("explore")
    assert guided.max() < 100  # never truncated at FrozenLake's limit
    assert np.mean(guided == 4) == pytest.approx(0.88**4, abs=0.1)
    assert np.mean(guided) < 6 < 3 * 6 < np.mean(uniform)


def test_guided_with_a_step_cost_starts_unsupported_moves_one_step_above_a_loop() -> None:
    env = corridor()
    prior = prior_for(env, {1: SKEWED})
    agent = learner(prior, prior_use="guided", **GREEDY)
    agent.learn_tabular(env, 1, reset_options={"start": 1})
    np.testing.assert_allclose(agent.initial_values("state.v1:1"), [-19.0, -19.0, 0.0, -19.0])
    np.testing.assert_allclose(first_actions(env, prior, 1, prior_use="guided", **GREEDY), [0, 0, 1, 0])


def test_guided_abandons_a_wrong_supported_move_that_only_loops() -> None:
    env = corridor(4, steps=1000)
    prior = prior_for(env, {0: SKEWED, 1: ONLY_W, 2: SKEWED})
    for seed in range(3):
        for compiled in (None, False):
            agent = learner(prior, seed, prior_use="guided", **GREEDY)
            curve = agent.learn_tabular(env, 3, reset_options={"start": 0}, compiled=compiled)
            assert curve.success.all()
            assert curve.steps[1:].tolist() == [3, 3]
