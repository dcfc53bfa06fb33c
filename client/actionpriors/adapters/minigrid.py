"""MiniGrid (the optional ``minigrid`` extra): one layout as a `Task` with its exact model,
a Markov state function and a small egocentric-view encoder.

MiniGrid draws a new layout at every unseeded reset. `minigrid_task(env_id, seed=N)` holds
the layout of seed N: its env resets to that seed every episode and pays 1 at the goal (see
`minigrid_model` for why not MiniGrid's step-dependent reward), and its model covers every
state reachable from the start, so `optimal_q`, `learn_tabular` and `run_lifelong` work on
it. Its observations carry the state index as ``cell`` (the Q-table key, as in the grid
worlds). Without a task, `state_fn(env)` keys the Q-table by the full Markov state (with
``reset_seed`` fixed). The prior's key is the object type of the ``size`` x ``size`` cells
ahead of and beside the agent (``mgview3.v1:...``), which transfers across layouts and seeds.
"""

from __future__ import annotations

import copy
from collections.abc import Hashable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from actionpriors.adapters.minigrid_model import LayoutObjects, LayoutState, build_model, goal_reward
from actionpriors.adapters.minigrid_model import observations as layout_observations
from actionpriors.encoders import Encoder
from actionpriors.extras import require_extra
from actionpriors.features import FeatureLayout
from actionpriors.tabular import TabularModel
from actionpriors.tasks import TaskEnv, reachable

require_extra("minigrid", "actionpriors.adapters.minigrid")

import minigrid  # noqa: E402, F401  (registers the MiniGrid ids)
from minigrid.core.constants import OBJECT_TO_IDX  # noqa: E402

#: The object-type indices a view cell can show (MiniGrid's ``OBJECT_TO_IDX``).
OBJECT_INDICES = tuple(range(max(OBJECT_TO_IDX.values()) + 1))

#: MiniGrid's actions, in env order.
ACTIONS = ("left", "right", "forward", "pickup", "drop", "toggle", "done")


def state_fn(env: gym.Env[Any, Any]) -> Any:
    """``state_fn(obs, info)``: ``env``'s Markov state within one layout (position, direction,
    carried object, object cells and door states; see `minigrid_model`). Call it right after
    each reset, as learners do: that call takes stock of the new layout's objects."""
    base = env.unwrapped
    tracked: list[LayoutObjects] = []

    def state(obs: Any, info: dict[str, Any]) -> Hashable:
        if not tracked or tracked[0].grid is not base.grid:  # type: ignore[attr-defined]
            tracked[:] = [LayoutObjects(base)]  # a reset made a new grid
        return tracked[0].read()

    return state


class EgoViewEncoder(Encoder):
    """Object types of the ``size`` x ``size`` cells ahead of and beside the agent (the
    agent's own cell shows what it carries), read from each observation as it comes.

    Structured: one feature per cell, rows from the farthest ahead to the agent's own, each
    left to right (``ahead2_left1``, ..., ``self``), valued by MiniGrid's object indices; the
    key joins them with ``"."``."""

    def __init__(self, size: int = 3) -> None:
        if size < 1 or size > 7 or size % 2 == 0:
            raise ValueError("size must be odd, 1 to 7")
        self.name = f"mgview{size}.v1"
        half = size // 2
        self._cols = slice(3 - half, 4 + half)
        self._rows = slice(7 - size, 7)
        self.features = FeatureLayout.of([(name, OBJECT_INDICES) for name in cell_names(size)], ".")

    def key(self, obs: Any) -> str:
        view = np.asarray(obs["image"])[self._cols, self._rows, 0]
        return f"{self.name}:" + ".".join(map(str, view.T.ravel().tolist()))


def cell_names(size: int) -> list[str]:
    """The ego view's cells in key order: ``ahead{d}_left{k}``/``ahead{d}_right{k}``, ``d``
    rows ahead of the agent, ``self`` for its own cell."""
    half, names = size // 2, []
    for row in range(size):
        ahead = size - 1 - row
        for offset in range(-half, half + 1):
            side = f"_left{-offset}" if offset < 0 else f"_right{offset}" if offset > 0 else ""
            names.append("self" if ahead == 0 and offset == 0 else f"ahead{ahead}{side}")
    return names


class LayoutEnv(TaskEnv):
    """One MiniGrid layout as an env: every reset draws the layout's seed (whatever seed is
    passed: a learner's seed then seeds only the learner), the reward is 1 at the goal and 0
    elsewhere, and the observation adds ``cell``, the state's index in the task's model
    (``task``)."""

    def __init__(self, env: gym.Env[Any, Any], task: MiniGridTask) -> None:
        super().__init__(env, task)  # so learn_tabular(task.env) finds its model
        self.layout_seed = task.seed
        self._index = {state: i for i, state in enumerate(task.states)}
        self._objects: LayoutObjects | None = None
        inner = env.observation_space.spaces  # type: ignore[attr-defined]
        self.observation_space = spaces.Dict({**inner, "cell": spaces.Discrete(len(self._index))})

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = self.env.reset(seed=self.layout_seed, options=options)
        self._objects = LayoutObjects(self.env.unwrapped)
        return self._with_cell(obs, False), info

    def step(self, action: int) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._with_cell(obs, terminated), goal_reward(float(reward)), terminated, truncated, info

    def _with_cell(self, obs: dict[str, Any], terminated: bool) -> dict[str, Any]:
        if self._objects is None:
            raise gym.error.ResetNeeded("reset the env before stepping it")
        state = (*self._objects.read(), int(terminated))
        if state not in self._index:
            raise RuntimeError(f"state {state} is not in the layout's model: the layout changed")
        return {**obs, "cell": self._index[state]}


class MiniGridTask:
    """The `Task` of one MiniGrid layout: the one ``env.reset(seed=seed)`` draws.

    States are indices into the layout's reachable states (state 0 is the start); the
    model is exact and deterministic (`minigrid_model.build_model`). ``env`` is a
    `LayoutEnv` over the given env; ``max_steps``, MiniGrid's own, truncates its episodes.
    """

    def __init__(self, env: gym.Env[Any, Any], seed: int) -> None:
        #: The env's actions: MiniGrid's, or the first few of them (moving obstacles: 3).
        self.action_names = ACTIONS[: int(env.action_space.n)]  # type: ignore[attr-defined]
        env.reset(seed=seed)
        self.seed = seed
        self._layout = copy.deepcopy(env.unwrapped)  # the start, kept: the env itself moves on
        self._states, self._model = build_model(self._layout)
        self._env = LayoutEnv(env, self)
        self._live = reachable(self._model, [0])
        self._keys: dict[str, list[str]] = {}

    @property
    def start_states(self) -> list[int]:
        return [0]

    @property
    def env(self) -> LayoutEnv:
        return self._env

    @property
    def live_states(self) -> list[int]:
        return self._live

    @property
    def states(self) -> list[LayoutState]:
        """Each state index's Markov state (see `minigrid_model`)."""
        return self._states

    def state_of(self, obs: Any, info: dict[str, Any]) -> int:
        return int(obs["cell"])

    def observation_keys(self, encoder: Encoder) -> list[str]:
        """Each state's key of the observation MiniGrid renders in it (cached per encoder name)."""
        if encoder.name not in self._keys:
            seen = layout_observations(self._layout, self._states)
            self._keys[encoder.name] = [encoder.key(obs) for obs in seen]
        return self._keys[encoder.name]

    def tabular_model(self) -> TabularModel:
        return self._model


def minigrid_task(env: str | gym.Env[Any, Any], seed: int = 0, **kwargs: Any) -> MiniGridTask:
    """The task of one layout: of a MiniGrid id (made with ``kwargs``) or an env, at ``seed``."""
    return MiniGridTask(gym.make(env, **kwargs) if isinstance(env, str) else env, seed)


def minigrid_tasks(env_id: str, seeds: Iterable[int], **kwargs: Any) -> list[MiniGridTask]:
    """One task per seed of a MiniGrid id: e.g. held-out layouts for a transfer run."""
    return [minigrid_task(env_id, seed, **kwargs) for seed in seeds]
