"""FrozenLake on any map: a `ToyTextTask` and encoders of the tiles around the agent.

A state is the agent's tile index; the prior's key is what the agent would see of the
lake next to it, so it transfers to maps never seen: ``lake4.v1:FHF#`` reads the tiles
N, E, S, W of the agent (``F`` frozen or start, ``H`` hole, ``G`` goal, ``#`` off the
map); ``lake8.v1`` adds the diagonals, clockwise from N.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.toy_text.frozen_lake import generate_random_map

from actionpriors.encoders import Encoder
from actionpriors.tasks import ToyTextTask

_DELTAS = {
    4: ((-1, 0), (0, 1), (1, 0), (0, -1)),
    8: ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)),
}


class LakeTilesEncoder(Encoder):
    """The 4 or 8 tiles around the agent on one map; keys are precomputed per tile index."""

    def __init__(self, desc: Sequence[str] | np.ndarray, neighbours: int = 4) -> None:
        if neighbours not in _DELTAS:
            raise ValueError("neighbours must be 4 or 8")
        self.name = f"lake{neighbours}.v1"
        tiles = np.array([[_tile(c) for c in row] for row in _rows(desc)])
        h, w = tiles.shape
        padded = np.pad(tiles, 1, constant_values="#")
        self._keys = [
            f"{self.name}:" + "".join(padded[1 + r + dr, 1 + c + dc] for dr, dc in _DELTAS[neighbours])
            for r in range(h)
            for c in range(w)
        ]

    def key(self, obs: Any) -> str:
        return self._keys[int(obs)]


def frozen_lake(
    desc: Sequence[str] | None = None,
    *,
    size: int = 8,
    frozen: float = 0.8,
    map_seed: int | None = None,
    is_slippery: bool = False,
    **kwargs: Any,
) -> ToyTextTask:
    """A FrozenLake task on ``desc``, or on a random ``size`` x ``size`` map from ``map_seed``
    (``frozen`` is the share of frozen tiles; a path to the goal always exists)."""
    if desc is None:
        desc = generate_random_map(size=size, p=frozen, seed=map_seed)
    return ToyTextTask(gym.make("FrozenLake-v1", desc=list(desc), is_slippery=is_slippery, **kwargs))


def lake_encoder(task: ToyTextTask, neighbours: int = 4) -> LakeTilesEncoder:
    """The tile encoder of the task's map."""
    return LakeTilesEncoder(task.env.unwrapped.desc, neighbours)  # type: ignore[attr-defined]


def _rows(desc: Sequence[str] | np.ndarray) -> list[str]:
    """Map rows as strings, from a list of strings or the env's array of bytes."""
    if isinstance(desc, np.ndarray):
        return ["".join(c.decode() for c in row) for row in desc]
    return [str(row) for row in desc]


def _tile(c: str) -> str:
    return "F" if c == "S" else c
