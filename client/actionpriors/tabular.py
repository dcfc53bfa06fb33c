"""A task's exact model over state indices: deterministic ``[S, A]`` or stochastic ``[S, A, K]``."""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np


class TabularModel(NamedTuple):
    """``next_state``/``reward`` per (state, action), and per outcome k when ``prob`` is set.

    Deterministic models (the grid worlds) have ``[S, A]`` arrays and ``prob`` None. Stochastic
    ones (slippery FrozenLake) have ``[S, A, K]`` arrays and ``prob[s, a, k]`` summing to 1
    over k (padded outcomes have probability 0). ``terminal[s]``: entering s ends the episode.
    """

    next_state: np.ndarray
    reward: np.ndarray
    terminal: np.ndarray
    prob: np.ndarray | None = None

    @property
    def deterministic(self) -> bool:
        return self.prob is None

    @classmethod
    def from_gym_P(cls, env: gym.Env[Any, Any]) -> TabularModel:
        """The model of a toy-text env (FrozenLake, CliffWalking, Taxi) from its ``P`` table.

        ``P[s][a]`` lists ``(probability, next_state, reward, terminated)``; a state is
        terminal when a terminating transition enters it. A table whose every entry has one
        sure outcome gives a deterministic model.
        """
        table = env.unwrapped.P  # type: ignore[attr-defined]
        n_states, n_actions = len(table), len(table[0])
        k = max(len(outcomes) for row in table.values() for outcomes in row.values())
        next_state = np.zeros((n_states, n_actions, k), dtype=np.int64)
        reward = np.zeros((n_states, n_actions, k))
        prob = np.zeros((n_states, n_actions, k))
        terminal = np.zeros(n_states, dtype=bool)
        for s, row in table.items():
            next_state[s] = s
            for a, outcomes in row.items():
                for i, (p, s2, r, done) in enumerate(outcomes):
                    next_state[s, a, i], reward[s, a, i], prob[s, a, i] = s2, r, p
                    terminal[s2] |= bool(done) and p > 0
        if k == 1 and np.all(prob == 1.0):
            return cls(next_state[..., 0], reward[..., 0], terminal)
        return cls(next_state, reward, terminal, prob)
