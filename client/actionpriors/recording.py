"""Recording what an agent did, as trajectories the store counts, and evaluating greedy policies."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from actionpriors.encoders import Encoder
from actionpriors.learner import QLearner, SuccessFn, default_state_fn, reached_goal
from actionpriors.tasks import Task, as_task

#: One trajectory: (observation key, action) per step; the last step's action is None.
Trajectory = list[tuple[str, int | None]]


class RecordKeys(gym.Wrapper[Any, Any, Any, Any]):
    """Records (observation key, action) at every step of ``env``, one trajectory per episode.

    An episode's trajectory ends with the key of the observation it ended on and no action,
    as ``submit_trajectories`` takes it. Whether an episode succeeded is ``success_fn(last
    reward, terminated, info)`` (default: terminated on a positive reward).
    """

    def __init__(
        self, env: gym.Env[Any, Any], encoder: Encoder, success_fn: SuccessFn = reached_goal
    ) -> None:
        super().__init__(env)
        self.encoder = encoder
        self.success_fn = success_fn
        self.episodes: list[tuple[Trajectory, bool]] = []
        self._current: Trajectory | None = None
        self._key: str | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._current, self._key = [], self.encoder.key(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        if self._current is None or self._key is None:
            raise RuntimeError("reset the env before stepping it")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._current.append((self._key, int(action)))
        self._key = self.encoder.key(obs)
        if terminated or truncated:
            success = self.success_fn(float(reward), bool(terminated), info)
            self.episodes.append(([*self._current, (self._key, None)], success))
            self._current = self._key = None
        return obs, reward, terminated, truncated, info

    def trajectories(self, successful_only: bool = False) -> list[Trajectory]:
        """The finished episodes' trajectories (or only the successful ones), oldest first."""
        return [t for t, success in self.episodes if success or not successful_only]

    def clear(self) -> None:
        self.episodes = []


class Evaluation(NamedTuple):
    success_rate: float
    mean_return: float
    returns: np.ndarray


def evaluate_greedy(
    learner: QLearner,
    env: gym.Env[Any, Any] | Task,
    *,
    seeds: Sequence[int | None] = (None,),
    options: Sequence[dict[str, Any] | None] | None = None,
    max_steps: int | None = None,
) -> Evaluation:
    """Success rate and mean undiscounted return of the learner's greedy policy (no
    exploration, no learning; ties broken as ``QLearner.greedy`` does, by the prior where
    the learner breaks them by it), one episode per reset seed (or option: e.g.
    ``{"start": cell}`` for the grid worlds) given. ``env`` is an env or a ``Task`` (its env
    is stepped); states are keyed as the learner keyed them. ``max_steps`` caps an episode
    on top of the env's own truncation."""
    task = None if isinstance(env, gym.Env) else as_task(env)
    stepped: gym.Env[Any, Any] = env if isinstance(env, gym.Env) else as_task(env).env
    options = list(options) if options is not None else [None] * len(seeds)
    if len(seeds) == 1 and len(options) > 1:
        seeds = list(seeds) * len(options)
    state_fn = learner.state_fn or (task.state_of if task is not None else default_state_fn(stepped))
    key = learner.encoder.key
    returns, successes = [], []
    for seed, option in zip(seeds, options, strict=True):
        obs, info = stepped.reset(seed=seed, options=option)
        total, steps, success = 0.0, 0, False
        while True:
            action = learner.greedy(state_fn(obs, info), key(obs))
            obs, reward, terminated, truncated, info = stepped.step(action)
            total += float(reward)
            steps += 1
            if terminated or truncated or steps == max_steps:
                success = learner.success_fn(float(reward), bool(terminated), info)
                break
        returns.append(total)
        successes.append(success)
    return Evaluation(float(np.mean(successes)), float(np.mean(returns)), np.array(returns))
