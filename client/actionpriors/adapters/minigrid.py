"""MiniGrid (the optional ``minigrid`` extra): a (position, direction) state and a small
egocentric-view encoder.

MiniGrid observes a 7x7x3 egocentric image (the agent at the bottom middle, facing up) and a
direction. The Q-table key is the agent's (x, y, direction), which is Markov within one
layout: learn with ``reset_seed`` fixed (MiniGrid draws a new layout at every unseeded
reset). The prior's key is the object type of the ``size`` x ``size`` cells ahead of and
beside the agent (``mgview3.v1:...``), which transfers across layouts and seeds.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import gymnasium as gym
import numpy as np

from actionpriors.encoders import Encoder

try:
    import minigrid  # noqa: F401  (registers the MiniGrid ids)
except ImportError as exc:  # pragma: no cover - depends on the extra
    raise ImportError("install the minigrid extra: pip install 'action-priors[minigrid]'") from exc

#: MiniGrid's actions, in env order.
ACTIONS = ("left", "right", "forward", "pickup", "drop", "toggle", "done")


def state_fn(env: gym.Env[Any, Any]) -> Any:
    """``state_fn(obs, info) -> (x, y, direction)`` of ``env``'s agent."""
    base = env.unwrapped

    def state(obs: Any, info: dict[str, Any]) -> Hashable:
        x, y = base.agent_pos  # type: ignore[attr-defined]
        return (int(x), int(y), int(base.agent_dir))  # type: ignore[attr-defined]

    return state


class EgoViewEncoder(Encoder):
    """Object types of the ``size`` x ``size`` cells ahead of and beside the agent.

    With ``env`` given, keys are cached per (layout, state): the view of a state does not
    change while the layout does not, which holds in layouts without doors or keys to move
    (Empty, SimpleCrossing, FourRooms). Leave ``env`` out for layouts that change.
    """

    def __init__(self, size: int = 3, env: gym.Env[Any, Any] | None = None) -> None:
        if size < 1 or size > 7 or size % 2 == 0:
            raise ValueError("size must be odd, 1 to 7")
        self.name = f"mgview{size}.v1"
        half = size // 2
        self._cols = slice(3 - half, 4 + half)
        self._rows = slice(7 - size, 7)
        self._base = env.unwrapped if env is not None else None
        self._grid: object = None
        self._cache: dict[tuple[int, int, int], str] = {}

    def key(self, obs: Any) -> str:
        if self._base is None:
            return self._encode(obs)
        base = self._base
        if base.grid is not self._grid:  # type: ignore[attr-defined]
            self._grid, self._cache = base.grid, {}  # type: ignore[attr-defined]
        state = (*map(int, base.agent_pos), int(base.agent_dir))  # type: ignore[attr-defined]
        key = self._cache.get(state)  # type: ignore[arg-type]
        if key is None:
            key = self._cache[state] = self._encode(obs)  # type: ignore[index]
        return key

    def _encode(self, obs: Any) -> str:
        view = np.asarray(obs["image"])[self._cols, self._rows, 0]
        return f"{self.name}:" + ".".join(map(str, view.T.ravel().tolist()))
