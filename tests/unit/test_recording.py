"""RecordKeys: what an agent did, as trajectories the store counts exactly."""

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from actionpriors.client import PriorClient
from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.grid import MOVES, GridWorld
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.priors import UniformPrior
from actionpriors.recording import RecordKeys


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


def test_a_trajectory_ends_with_the_last_observation_and_no_action() -> None:
    grid = GridWorld(np.zeros((1, 3), dtype=bool), goal=2)
    recorder = RecordKeys(grid, Occupancy8Encoder())
    recorder.reset(options={"start": 0})
    recorder.step(2)
    recorder.step(2)
    [trajectory] = recorder.trajectories()
    keys = Occupancy8Encoder().keys(grid.all_observations())
    assert trajectory == [(keys[0], 2), (keys[1], 2), (keys[2], None)]
    assert recorder.trajectories(successful_only=True) == [trajectory]
    with pytest.raises(RuntimeError):
        recorder.step(2)  # the episode is over: reset first
