"""Gymnasium environments against the real store in process: the adapters' priors (FrozenLake,
CliffWalking, Taxi, MiniGrid) from training maps or seeds help on held-out ones, and the
trajectories RecordKeys records of what an agent did are counted exactly."""

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from actionpriors.adapters.frozen_lake import frozen_lake, lake_encoder
from actionpriors.adapters.toy_text import cliff_success, cliff_walking, taxi
from actionpriors.client import PriorClient
from actionpriors.client.domains import ensure_domain
from actionpriors.encoders import Occupancy8Encoder, StateEncoder
from actionpriors.envs.grid import MOVES, GridWorld
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.priors import UniformPrior
from actionpriors.recording import RecordKeys
from actionpriors.remote import RemotePrior
from actionpriors.task_contributions import contribute
from actionpriors.tasks import optimal_q, optimal_return

PRIOR_ALONE = QLearnerConfig(eps_start=1.0, eps_end=1.0)  # every action drawn from the prior


def test_frozen_lake_priors_from_training_maps_transfer_to_held_out_maps(store: PriorClient) -> None:
    ensure_domain(store, "lake", ["W", "S", "E", "N"], pseudocount=0.1, encoder="lake4.v1")
    for seed in range(20):
        task = frozen_lake(map_seed=seed)
        contribute(store, "lake", task, lake_encoder(task), optimal_q(task, 0.95))
    prior = RemotePrior(store, "lake")
    alone, uniform_alone, learned, uniform_learned = [], [], [], []
    for seed in range(100, 110):  # maps no training task used
        task = frozen_lake(map_seed=seed)
        encoder = lake_encoder(task)
        for out, p, config in (
            (alone, prior, PRIOR_ALONE),
            (uniform_alone, UniformPrior(4), PRIOR_ALONE),
            (learned, prior, QLearnerConfig(prior_use="tie_break")),
            (uniform_learned, UniformPrior(4), QLearnerConfig(prior_use="tie_break")),
        ):
            learner = QLearner(4, p, encoder, config, np.random.default_rng(seed))
            out.append(learner.learn_tabular(task, 50, seed=seed).success.mean())
    assert np.mean(alone) > 0.3 > 0.05 > np.mean(uniform_alone), (alone, uniform_alone)
    assert np.mean(learned) > np.mean(uniform_learned) + 0.3, (learned, uniform_learned)
    assert prior.coverage().share > 0.9


@pytest.mark.parametrize(
    ("make", "actions", "optimal"), [(cliff_walking, 4, -13.0), (taxi, 6, None)], ids=["cliff", "taxi"]
)
def test_toy_text_tasks_solve_and_a_state_prior_from_the_solved_task_speeds_relearning(
    make, actions: int, optimal: float | None, store: PriorClient
) -> None:
    task = make()
    check_env(task.env.unwrapped)
    assert len(task.action_names) == actions
    if optimal is not None:
        assert optimal_return(task, 0.95) == optimal
    success = cliff_success if make is cliff_walking else None
    ensure_domain(store, "toy", task.action_names, encoder="state.v1")
    contribute(store, "toy", task, StateEncoder(), optimal_q(task, 0.95))
    early = {}
    for name, prior in (("prior", RemotePrior(store, "toy")), ("uniform", UniformPrior(actions))):
        returns = []
        for seed in range(3):
            kwargs = {"success_fn": success} if success else {}
            learner = QLearner(
                actions,
                prior,
                StateEncoder(),
                QLearnerConfig(prior_use="tie_break"),
                np.random.default_rng(seed),
                **kwargs,
            )
            curve = learner.learn_tabular(make(), 20, seed=seed)
            returns.append(curve.returns.mean())
        early[name] = np.mean(returns)
    assert early["prior"] > early["uniform"] + 50, early


def test_minigrid_adapter_passes_the_checker_and_its_view_prior_transfers_to_new_seeds(
    store: PriorClient,
) -> None:
    pytest.importorskip("minigrid")
    from actionpriors.adapters.minigrid import ACTIONS, EgoViewEncoder, state_fn
    from actionpriors.recording import RecordKeys

    env_id = "MiniGrid-Empty-Random-6x6-v0"
    check_env(gym.make(env_id).unwrapped, skip_render_check=True)
    ensure_domain(store, "mg", ACTIONS, encoder="mgview3.v1")
    for seed in range(4):  # training seeds: learn each, submit its successful late episodes
        env = gym.make(env_id)
        encoder = EgoViewEncoder(3)
        recorder = RecordKeys(env, encoder)
        learner = QLearner(
            7, UniformPrior(7), encoder, QLearnerConfig(), np.random.default_rng(seed), state_fn=state_fn(env)
        )
        learner.learn(recorder, 60, reset_seed=seed)
        store.submit_trajectories("mg", recorder.trajectories(successful_only=True)[-20:])
    prior = RemotePrior(store, "mg")
    useless = [ACTIONS.index(a) for a in ("pickup", "drop", "toggle", "done")]
    mass = np.mean([prior.probs(k)[useless].sum() for k in prior.table.known_keys()])
    assert mass < 0.4 < 4 / 7, mass  # the prior learned that these four do nothing here
    steps = {}
    for name, p in (("prior", prior), ("uniform", UniformPrior(7))):
        per_seed = []
        for seed in range(100, 105):  # held-out seeds: new starts and goals
            env = gym.make(env_id)
            learner = QLearner(
                7,
                p,
                EgoViewEncoder(3),
                QLearnerConfig(prior_use="tie_break"),
                np.random.default_rng(seed),
                state_fn=state_fn(env),
            )
            per_seed.append(learner.learn(env, 10, reset_seed=seed).steps.mean())
        steps[name] = np.mean(per_seed)
    assert steps["prior"] < 0.6 * steps["uniform"], steps


class CellLog(gym.Wrapper):
    """An independent log of (cell, action) per step and each episode's outcome."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.episodes: list[dict[str, Any]] = []

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self.episodes.append({"cells": [int(obs["cell"])], "actions": [], "goal": False})
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.episodes[-1]["cells"].append(int(obs["cell"]))
        self.episodes[-1]["actions"].append(int(action))
        self.episodes[-1]["goal"] = bool(terminated)
        return obs, reward, terminated, truncated, info


def test_recorded_trajectories_are_counted_exactly_by_the_store(store: PriorClient) -> None:
    grid = GridWorld(
        np.array([[0, 0, 0, 0], [0, 1, 1, 0], [0, 0, 0, 0]], dtype=bool), goal=3, max_episode_steps=15
    )
    encoder = Occupancy8Encoder()
    log = CellLog(grid)
    recorder = RecordKeys(log, encoder)
    learner = QLearner(4, UniformPrior(4), encoder, QLearnerConfig(), np.random.default_rng(1))
    curve = learner.learn(recorder, 30, seed=2)
    assert 0 < curve.success.sum() < 30, "some episodes should time out, some succeed"
    assert [success for _, success in recorder.episodes] == curve.success.tolist()

    store.create_domain("rec", list(MOVES), encoder=encoder.name)
    store.submit_trajectories("rec", recorder.trajectories(), mode="presence")
    store.create_domain("rec-ok", list(MOVES), encoder=encoder.name)
    store.submit_trajectories("rec-ok", recorder.trajectories(successful_only=True), mode="visits")

    keys = encoder.keys(grid.all_observations())
    presence: dict[str, np.ndarray] = {}
    visits: dict[str, np.ndarray] = {}
    for episode in log.episodes:
        pairs = [(keys[c], a) for c, a in zip(episode["cells"], episode["actions"], strict=False)]
        for key, action in set(pairs):
            presence.setdefault(key, np.zeros(4))[action] += 1
        if episode["goal"]:
            for key, action in pairs:
                visits.setdefault(key, np.zeros(4))[action] += 1
    for domain, expected in (("rec", presence), ("rec-ok", visits)):
        snapshot = store.snapshot(domain)
        got = dict(zip(snapshot["observations"], snapshot["alpha"] - snapshot["alpha0"], strict=True))
        assert set(got) == set(expected)
        for key, counts in expected.items():
            np.testing.assert_allclose(got[key], counts)
