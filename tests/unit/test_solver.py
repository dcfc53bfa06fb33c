"""value_iteration: the exact optimal Q-functions that training tasks contribute."""

from collections import deque

import gymnasium as gym
import numpy as np
import pytest

from actionpriors.envs.grid import GridWorld
from actionpriors.solver import value_iteration

N, S, E, W = range(4)


def test_corridor_values_match_the_hand_computation() -> None:
    # 0 1 2 [3=goal], gamma 0.95: entering the goal pays 100, a step -1, a bump -10.
    env = GridWorld(np.zeros((1, 4), dtype=bool), goal=3)
    q = value_iteration(*env.transition_table(), gamma=0.95)
    v2 = 100.0
    v1 = -1 + 0.95 * v2  # 94
    v0 = -1 + 0.95 * v1  # 88.3
    expected = np.array(
        [
            [-10 + 0.95 * v0, -10 + 0.95 * v0, v0, -10 + 0.95 * v0],
            [-10 + 0.95 * v1, -10 + 0.95 * v1, v1, -1 + 0.95 * v0],
            [-10 + 0.95 * v2, -10 + 0.95 * v2, v2, -1 + 0.95 * v1],
            [0.0, 0.0, 0.0, 0.0],  # the goal is terminal
        ]
    )
    np.testing.assert_allclose(q, expected, atol=1e-8)


def _distances(env: GridWorld) -> dict[int, int]:
    model = env.transition_table()
    dist = {env.goal: 0}
    queue = deque([env.goal])
    while queue:  # BFS backwards from the goal over the deterministic moves
        cell = queue.popleft()
        for s in env.free_cells:
            if s not in dist and cell in model.next_state[s, :4]:
                dist[s] = dist[cell] + 1
                queue.append(s)
    return dist


def test_greedy_policy_takes_shortest_paths_in_a_noise_maze() -> None:
    env = gym.make("actionpriors/LatticeNoiseMaze-v0", height=11, width=11, task_seed=2).unwrapped
    model = env.transition_table()
    q = value_iteration(*model)
    dist = _distances(env)
    for start in env.start_cells:
        s, steps = start, 0
        while s != env.goal:
            s = model.next_state[s, int(np.argmax(q[s]))]
            steps += 1
        assert steps == dist[start]


def test_noop_actions_are_never_optimal() -> None:
    env = gym.make("actionpriors/LatticeMaze-v0", height=9, width=9, extra_actions=3).unwrapped
    q = value_iteration(*env.transition_table())[env.start_cells]
    assert np.all(q[:, 4:].max(axis=1) < q[:, :4].max(axis=1))


def test_gamma_must_discount() -> None:
    env = GridWorld(np.zeros((1, 2), dtype=bool), goal=1)
    with pytest.raises(ValueError):
        value_iteration(*env.transition_table(), gamma=1.0)


def test_stochastic_value_iteration_matches_a_hand_solved_two_state_mdp() -> None:
    # State 0, action 0 ("risky"): with p 0.8 reach the terminal state 1 (+10), with p 0.2
    # stay (-1). Action 1 ("safe"): reach 1 surely, but pay 2 on the way.
    # V0 = max(0.8 * 10 + 0.2 * (-1 + g V0), 2):  V0 = (8 - 0.2) / (1 - 0.2 g).
    g = 0.9
    next_state = np.array([[[1, 0], [1, 1]], [[1, 1], [1, 1]]])
    reward = np.array([[[10.0, -1.0], [2.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]])
    prob = np.array([[[0.8, 0.2], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]]])
    terminal = np.array([False, True])
    q = value_iteration(next_state, reward, terminal, prob, gamma=g)
    v0 = 7.8 / (1 - 0.2 * g)
    np.testing.assert_allclose(q[0], [0.8 * 10 + 0.2 * (-1 + g * v0), 2.0], atol=1e-8)
    np.testing.assert_allclose(q[1], [0.0, 0.0])


def test_a_deterministic_model_solves_the_same_as_a_one_outcome_stochastic_one() -> None:
    env = gym.make("actionpriors/LatticeNoiseMaze-v0", height=9, width=9, task_seed=1).unwrapped
    ns, rw, term = env.transition_table()[:3]
    stochastic = value_iteration(ns[..., None], rw[..., None], term, np.ones((*ns.shape, 1)))
    np.testing.assert_allclose(stochastic, value_iteration(ns, rw, term), atol=1e-9)


def test_slippery_frozen_lake_model_from_P_and_its_optimal_policy() -> None:
    from actionpriors.tabular import TabularModel

    env = gym.make("FrozenLake-v1", is_slippery=True)
    model = TabularModel.from_gym_P(env)
    assert not model.deterministic and model.next_state.shape == (16, 4, 3)
    np.testing.assert_allclose(model.prob.sum(axis=-1), 1.0)
    assert model.terminal.tolist() == [c in b"GH" for c in env.unwrapped.desc.ravel()]
    q = value_iteration(*model, gamma=0.99)
    # The classic 4x4 answer: from the start, go West (into the wall), not towards the hole.
    assert int(np.argmax(q[0])) == 0
    # Simulating the greedy policy reaches the goal about as often as V(start) predicts.
    env.reset(seed=0)
    wins = 0
    for _ in range(300):
        s, _ = env.reset()
        while True:
            s, r, terminated, truncated, _ = env.step(int(np.argmax(q[s])))
            if terminated or truncated:
                wins += r > 0
                break
    assert 0.6 < wins / 300 < 0.9  # the 4x4 slippery optimum is about 0.74 within 100 steps
