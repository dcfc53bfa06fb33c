"""The learner's schedules: epsilon and the learning rate, annealed geometrically per episode."""

from __future__ import annotations

from functools import lru_cache
from typing import Protocol

import numpy as np


class Annealed(Protocol):
    """The schedule fields of a learner's configuration (``QLearnerConfig`` has them)."""

    @property
    def eps_start(self) -> float: ...
    @property
    def eps_end(self) -> float: ...
    @property
    def eps_decay(self) -> float: ...
    @property
    def lr_start(self) -> float: ...
    @property
    def lr_end(self) -> float: ...
    @property
    def lr_decay(self) -> float: ...


def decayed(start: float, end: float, decay: float, episode: int) -> float:
    """``end + (start - end) * decay**episode``: a geometric anneal from start to end."""
    return end + (start - end) * decay**episode


def epsilon(config: Annealed, episode: int) -> float:
    """Exploration probability in ``episode`` (counted from 0)."""
    return decayed(config.eps_start, config.eps_end, config.eps_decay, episode)


def learning_rate(config: Annealed, episode: int) -> float:
    """Learning rate in ``episode`` (counted from 0)."""
    return decayed(config.lr_start, config.lr_end, config.lr_decay, episode)


@lru_cache(maxsize=64)
def per_episode(config: Annealed, first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Epsilon and the learning rate of episodes first..first+count-1, read-only (runs of
    the compiled loop with one configuration share them)."""
    episodes = range(first, first + count)
    eps = np.array([epsilon(config, e) for e in episodes], dtype=np.float64)
    lr = np.array([learning_rate(config, e) for e in episodes], dtype=np.float64)
    eps.setflags(write=False)
    lr.setflags(write=False)
    return eps, lr
