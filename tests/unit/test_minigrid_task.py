"""MiniGrid layouts as tasks: the exact model against the real env, Markov keys, step limits."""

import gymnasium as gym
import numpy as np
import pytest

from actionpriors.adapters.minigrid import ACTIONS, EgoViewEncoder, minigrid_task, minigrid_tasks, state_fn
from actionpriors.client import PriorClient
from actionpriors.client.domains import ensure_domain
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.lifelong_loop import LifelongConfig, run_lifelong
from actionpriors.priors import UniformPrior
from actionpriors.tasks import Task, episode_limit, optimal_q, optimal_return

DOORKEY, CROSSING = "MiniGrid-DoorKey-6x6-v0", "MiniGrid-SimpleCrossingS9N2-v0"


def optimal_path(task, gamma: float = 0.95) -> list[int]:  # type: ignore[no-untyped-def]
    """The greedy actions of the exact optimal Q from the start to the goal."""
    model, q = task.tabular_model(), optimal_q(task, gamma)
    state, actions = task.start_states[0], []
    while not model.terminal[state]:
        actions.append(int(np.argmax(q[state])))
        state = int(model.next_state[state, actions[-1]])
        assert len(actions) < 100, "the greedy policy loops"
    return actions


@pytest.mark.parametrize("env_id", [DOORKEY, CROSSING])
def test_the_model_agrees_with_the_real_env_step_by_step_on_random_walks(env_id: str) -> None:
    """A fresh env of the same id and seed, stepped by a walk that takes the optimal action
    half the time (so goals are reached) and a random one otherwise (pickups, drops and
    toggles anywhere), goes where the model says, ends when it says, and pays MiniGrid's goal
    reward exactly where the model pays 1 (lava and timeouts pay 0)."""
    for seed in range(3):
        task = minigrid_task(env_id, seed=seed)
        model, q, rng = task.tabular_model(), optimal_q(task, 0.95), np.random.default_rng(seed)
        env = gym.make(env_id)
        key_of = state_fn(env)
        goals = 0
        obs, _ = env.reset(seed=seed)
        s = task.start_states[0]
        assert key_of(obs, {}) == task.states[s][:-1]
        for step in range(600):
            a = int(np.argmax(q[s])) if rng.random() < 0.5 else int(rng.integers(len(ACTIONS)))
            obs, reward, terminated, truncated, _ = env.step(a)
            s2 = int(model.next_state[s, a])
            assert key_of(obs, {}) == task.states[s2][:-1], (seed, step, ACTIONS[a])
            assert bool(model.terminal[s2]) == terminated
            assert model.reward[s, a] == (1.0 if reward > 0 else 0.0)
            s = s2
            if terminated or truncated:
                goals += reward > 0
                obs, _ = env.reset(seed=seed)
                s = task.start_states[0]
                assert key_of(obs, {}) == task.states[s][:-1]
        assert goals > 1, "too few walks reached the goal: the terminal transitions went untested"


def test_the_task_env_runs_the_model_and_names_each_state_by_its_index() -> None:
    task = minigrid_task(DOORKEY, seed=1)
    model, env = task.tabular_model(), task.env
    obs, info = env.reset(seed=99)  # any seed: the task is one layout
    assert obs in env.observation_space
    assert task.state_of(obs, info) == task.start_states[0]
    for a in optimal_path(task):
        s = task.state_of(obs, info)
        obs, reward, terminated, truncated, info = env.step(a)
        assert obs in env.observation_space
        assert task.state_of(obs, info) == model.next_state[s, a]
    assert terminated and reward == 1.0 and not truncated


def test_the_state_is_markov_it_changes_with_a_pickup_and_a_door_toggle() -> None:
    """Today's (x, y, direction) stays put when the agent picks up the key or opens the door."""
    task = minigrid_task(DOORKEY, seed=0)
    env = gym.make(DOORKEY)
    key_of = state_fn(env)
    obs, info = env.reset(seed=0)
    changed = {}
    for a in optimal_path(task):
        before = key_of(obs, info)
        obs, _, _, _, info = env.step(a)
        if ACTIONS[a] in ("pickup", "toggle"):
            changed[ACTIONS[a]] = key_of(obs, info) != before
    assert changed == {"pickup": True, "toggle": True}


def test_observation_keys_are_what_the_agent_sees_in_each_state_along_the_optimal_path() -> None:
    """The task's key of every state is the key of the observation there, and a pickup or a
    door toggle changes the key where the agent stands still (a key cached per position and
    direction went stale on 3 of the 12 steps of this path)."""
    task = minigrid_task(DOORKEY, seed=0)
    encoder = EgoViewEncoder(3)
    keys = task.observation_keys(encoder)
    env = task.env
    obs, info = env.reset()
    assert keys[task.state_of(obs, info)] == encoder.key(obs)
    changed = {}
    for a in optimal_path(task):
        before = encoder.key(obs)
        obs, _, _, _, info = env.step(a)
        assert keys[task.state_of(obs, info)] == encoder.key(obs)
        if ACTIONS[a] in ("pickup", "toggle"):
            changed[ACTIONS[a]] = encoder.key(obs) != before
    assert changed == {"pickup": True, "toggle": True}
    own_cell = encoder.key(obs).split(":")[1].split(".")[7]  # bottom middle of the 3x3 view
    assert own_cell == "5"  # the key the agent carries to the goal


def test_episode_limit_is_minigrid_s_own_step_limit() -> None:
    """It was None for every MiniGrid id: learn_tabular ran 10,872 steps against the env's 324."""
    assert episode_limit(gym.make(DOORKEY)) == 360  # 10 * size**2
    assert episode_limit(gym.make(CROSSING)) == 4 * 9**2
    assert episode_limit(gym.make(DOORKEY, max_steps=25)) == 25


@pytest.mark.parametrize("compiled", [False, True])
def test_learn_tabular_on_a_minigrid_task_truncates_at_the_env_s_step_limit(compiled: bool) -> None:
    task = minigrid_task(DOORKEY, seed=0, max_steps=25)
    learner = QLearner(7, UniformPrior(7), EgoViewEncoder(3), QLearnerConfig(), np.random.default_rng(0))
    curve = learner.learn_tabular(task, 30, seed=0, compiled=compiled)
    assert curve.steps.max() == 25 and not curve.terminated[curve.steps == 25].any()


def test_learn_and_learn_tabular_agree_on_a_minigrid_task() -> None:
    """Same seeds, same curves: the env pays what the model pays and ends where it ends."""
    task = minigrid_task("MiniGrid-LavaGapS5-v0", seed=2)
    curves = []
    optimistic = QLearnerConfig(q_init=1.0)  # the goal pays 1: untried actions look best
    for run in ("env", "model"):
        learner = QLearner(7, UniformPrior(7), EgoViewEncoder(3), optimistic, np.random.default_rng(5))
        run_ = learner.learn if run == "env" else learner.learn_tabular
        curves.append(run_(task.env, 20, seed=0))
    assert np.array_equal(curves[0].returns, curves[1].returns)
    assert np.array_equal(curves[0].steps, curves[1].steps)
    assert curves[1].success.any() and not curves[1].success.all()  # goals, and some lava


@pytest.mark.parametrize("env_id", [DOORKEY, CROSSING, "MiniGrid-LavaGapS5-v0"])
def test_value_iteration_s_greedy_policy_reaches_the_goal_from_the_start(env_id: str) -> None:
    task = minigrid_task(env_id, seed=4)
    assert isinstance(task, Task)
    assert optimal_return(task, 0.95) == 1.0
    assert len(optimal_path(task)) < episode_limit(task.env)  # type: ignore[operator]


def test_held_out_layouts_are_distinct_tasks() -> None:
    tasks = minigrid_tasks(DOORKEY, range(3, 7))
    assert [t.seed for t in tasks] == [3, 4, 5, 6]
    assert len({t.states[0] for t in tasks}) == 4


def test_moving_obstacles_have_no_deterministic_model() -> None:
    with pytest.raises(ValueError, match="random numbers"):
        minigrid_task("MiniGrid-Dynamic-Obstacles-5x5-v0")


@pytest.mark.parametrize(
    ("env_id", "form"), [(CROSSING, "q_function"), ("MiniGrid-DoorKey-5x5-v0", "trajectories")]
)
def test_run_lifelong_learns_minigrid_layouts_one_after_another(
    store: PriorClient, env_id: str, form: str
) -> None:
    """It said `OrderEnforcing is not a Task`; now each layout feeds the prior of the next."""
    ensure_domain(store, "mg", ACTIONS, encoder="mgview3.v1")
    tasks = minigrid_tasks(env_id, range(3))
    learner = QLearnerConfig(prior_use="tie_break")
    config = LifelongConfig(episodes=15, source="optimal", form=form, learner=learner)  # type: ignore[arg-type]
    results = run_lifelong(store, "mg", tasks, EgoViewEncoder(3), config, np.random.default_rng(0))
    assert [r.prior_version for r in results] == [0, 1, 2]
    assert all(len(r.contributions) == 1 for r in results)
    assert all(r.curve.steps.max() <= episode_limit(t.env) for r, t in zip(results, tasks, strict=True))  # type: ignore[operator]
    if "DoorKey" in env_id:  # wherever the agent faced a key with empty hands, it picked it up
        seen = store.snapshot("mg", format="json")["observations"]
        cells = {k: k.split(":")[1].split(".") for k in seen}  # row by row; the agent is cell 7
        key_ahead = [k for k, view in cells.items() if view[4] == "5" and view[7] == "1"]
        assert key_ahead
        means = store.priors("mg", key_ahead, mode="mean").priors
        assert np.all(np.argmax(means, axis=1) == ACTIONS.index("pickup"))
