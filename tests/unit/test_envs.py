"""The grid worlds: the layouts, rewards and observations the experiments rely on."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy import ndimage

from actionpriors.envs import ENV_IDS
from actionpriors.envs.grid import GridWorld
from actionpriors.envs.mazes import LatticeNoiseMaze, NoiseMaze, RandomMaze, lattice_layout

N, S, E, W = range(4)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
@pytest.mark.parametrize("kwargs", [{}, {"extra_actions": 3, "render_mode": "ansi"}])
def test_every_registered_env_passes_check_env(env_id: str, kwargs: dict) -> None:
    env = gym.make(env_id, **kwargs)
    check_env(env.unwrapped)
    assert env.action_space.n == 4 + kwargs.get("extra_actions", 0)


def test_lattice_has_pillars_exactly_at_odd_row_and_odd_column() -> None:
    env = gym.make("actionpriors/LatticeMaze-v0").unwrapped
    assert (env.height, env.width) == (23, 23)
    rows, cols = np.nonzero(env.blocked)
    assert np.all(rows % 2 == 1) and np.all(cols % 2 == 1)
    assert env.blocked.sum() == 11 * 11
    assert len(env.free_cells) == 23 * 23 - 121


def _connected(blocked: np.ndarray) -> bool:
    _, n_components = ndimage.label(~blocked)
    return n_components == 1


@pytest.mark.parametrize("maze_seed", range(4))
def test_lattice_noise_maze_is_connected_with_obstacle_fraction_in_range(maze_seed: int) -> None:
    env = LatticeNoiseMaze(maze_seed=maze_seed)
    lattice = lattice_layout(23, 23)
    assert 0.5 <= env.obstacle_fraction <= 0.8
    assert _connected(env.blocked)
    assert np.all(env.blocked[lattice]), "the lattice's pillars stay"
    added = (env.blocked & ~lattice).sum() / (~lattice).sum()
    assert added == pytest.approx(env.obstacle_fraction, abs=1 / (~lattice).sum())


@pytest.mark.parametrize("maze", [NoiseMaze, LatticeNoiseMaze])
def test_noise_maze_reaches_a_dense_fraction_and_is_reproducible(maze) -> None:
    dense = maze(height=15, width=15, obstacle_fraction=0.8, maze_seed=7)
    assert _connected(dense.blocked)
    again = maze(height=15, width=15, obstacle_fraction=0.8, maze_seed=7)
    assert np.array_equal(dense.blocked, again.blocked)
    other = maze(height=15, width=15, obstacle_fraction=0.8, maze_seed=8)
    assert not np.array_equal(dense.blocked, other.blocked)


@pytest.mark.parametrize("maze_seed", range(6))
def test_the_papers_open_noise_world_meets_its_obstacle_fraction_and_stays_connected(maze_seed: int) -> None:
    env = NoiseMaze(maze_seed=maze_seed)
    assert 0.5 <= env.obstacle_fraction <= 0.8
    assert _connected(env.blocked)
    # Obstacles anywhere, not on a lattice: some odd-odd cell is free, some even-even blocked.
    lattice = lattice_layout(23, 23)
    assert (~env.blocked & lattice).any() and (env.blocked & ~lattice).any()
    n = env.blocked.size
    assert env.blocked.sum() / n == pytest.approx(env.obstacle_fraction, abs=1 / n)


@pytest.mark.parametrize("maze_seed", range(4))
def test_random_maze_is_a_perfect_maze(maze_seed: int) -> None:
    env = RandomMaze(size=7, maze_seed=maze_seed)
    assert _connected(env.blocked)
    # A spanning tree over the 4x4 junctions: 16 junctions plus 15 carved walls.
    assert len(env.free_cells) == 16 + 15


def test_rewards_bumps_goal_and_truncation() -> None:
    env = GridWorld(np.zeros((1, 4), dtype=bool), goal=3, max_episode_steps=5)
    env.reset(seed=0, options={"start": 0})
    obs, r, term, trunc, _ = env.step(W)
    assert (obs["cell"], r, term, trunc) == (0, -10.0, False, False)
    obs, r, term, trunc, _ = env.step(N)
    assert (obs["cell"], r, term, trunc) == (0, -10.0, False, False)
    obs, r, term, trunc, _ = env.step(E)
    assert (obs["cell"], r, term, trunc) == (1, -1.0, False, False)
    obs, r, term, trunc, _ = env.step(W)
    assert (obs["cell"], r, term, trunc) == (0, -1.0, False, False)
    obs, r, term, trunc, _ = env.step(W)
    assert (r, term, trunc) == (-10.0, False, True), "the 5th step truncates"
    env.reset(options={"start": 2})
    obs, r, term, trunc, _ = env.step(E)
    assert (obs["cell"], r, term, trunc) == (3, 100.0, True, False)


def test_tasks_and_starts_follow_their_seeds() -> None:
    goals = {gym.make("actionpriors/LatticeMaze-v0", task_seed=s).unwrapped.goal for s in range(8)}
    assert len(goals) > 4, "different task seeds give different goals"
    env = gym.make("actionpriors/LatticeMaze-v0", task_seed=3)
    goal = env.unwrapped.goal
    assert goal == gym.make("actionpriors/LatticeMaze-v0", task_seed=3).unwrapped.goal
    starts = [env.reset(seed=s)[0]["cell"] for s in range(50)]
    assert goal not in starts
    assert set(starts) <= set(env.unwrapped.free_cells)
    assert starts == [env.reset(seed=s)[0]["cell"] for s in range(50)]


def test_transition_table_agrees_with_step() -> None:
    env = gym.make("actionpriors/LatticeNoiseMaze-v0", height=11, width=11, extra_actions=2, task_seed=1)
    model = env.unwrapped.transition_table()
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    for _ in range(2000):
        a = int(rng.integers(env.action_space.n))
        s = obs["cell"]
        obs, r, term, trunc, _ = env.step(a)
        assert obs["cell"] == model.next_state[s, a]
        assert r == model.reward[s, a]
        assert term == model.terminal[obs["cell"]]
        if term or trunc:
            obs, _ = env.reset()


def test_extra_actions_leave_the_agent_in_place_at_step_cost() -> None:
    env = gym.make("actionpriors/LatticeMaze-v0", extra_actions=2).unwrapped
    model = env.transition_table()
    cells = np.array(env.start_cells)
    assert np.array_equal(model.next_state[cells, 4:], np.repeat(cells[:, None], 2, axis=1))
    assert np.all(model.reward[cells, 4:] == -1.0)


def test_surroundings_are_the_eight_neighbours_clockwise_from_north() -> None:
    blocked = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=bool)
    env = GridWorld(blocked, goal=8)
    obs = env.all_observations()
    #                                         N  NE E  SE S  SW W  NW
    assert obs["surroundings"][4].tolist() == [1, 0, 1, 0, 0, 1, 0, 0]
    assert obs["surroundings"][0].tolist() == [1, 1, 1, 0, 0, 1, 1, 1]
    assert env.observation_space.contains(env.reset(seed=0)[0])


def test_ansi_render_shows_walls_goal_and_agent() -> None:
    env = GridWorld(np.array([[0, 1, 0]], dtype=bool), goal=2, render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == "A#G\n"
