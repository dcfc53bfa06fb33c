"""`Task`: what lifelong learning and the experiments need from an environment.

A task names its actions in the env's order, says where episodes start and which states
are live (non-terminal and reachable: the Q rows worth submitting), maps an observation to
a state index (the Q-table key) and every state to its observation key, and, when it
knows one, gives its exact model (for the solver, the fast learner path and evaluation).
`GridWorld` is a task; `ToyTextTask` makes one of a Gymnasium toy-text env from its ``P``.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from actionpriors.encoders import Encoder
from actionpriors.solver import policy_return, value_iteration
from actionpriors.tabular import TabularModel

#: Action names, in env order, of the toy-text envs ``ToyTextTask`` knows.
TOY_TEXT_ACTIONS: dict[str, tuple[str, ...]] = {
    "FrozenLake": ("W", "S", "E", "N"),
    "CliffWalking": ("N", "E", "S", "W"),
    "Taxi": ("S", "N", "E", "W", "pickup", "dropoff"),
}


@runtime_checkable
class Task(Protocol):
    """One task of a domain (see the module docstring)."""

    @property
    def action_names(self) -> Sequence[str]: ...

    @property
    def start_states(self) -> Sequence[int]: ...

    @property
    def env(self) -> gym.Env[Any, Any]:
        """The environment a learner steps for this task."""
        ...

    @property
    def live_states(self) -> Sequence[int]:
        """The non-terminal states an episode can be in: the Q rows worth submitting."""
        ...

    def state_of(self, obs: Any, info: dict[str, Any]) -> Hashable:
        """The Q-table key of an observation (a state index when the task has a model)."""
        ...

    def observation_keys(self, encoder: Encoder) -> list[str]:
        """The observation key of every state index, for submitting and the fast path."""
        ...

    def tabular_model(self) -> TabularModel | None: ...


def as_task(env_or_task: Any) -> Task:
    """The task itself, the task under an env's wrappers (e.g. a ``gym.make`` GridWorld), or
    the task whose env this is (``TaskEnv``, a MiniGrid layout's env)."""
    owner = None
    if isinstance(env_or_task, gym.Env):
        try:
            owner = env_or_task.get_wrapper_attr("task")
        except AttributeError:
            owner = None
    for candidate in (env_or_task, getattr(env_or_task, "unwrapped", None), owner):
        if isinstance(candidate, Task):
            return candidate
    raise TypeError(f"{type(env_or_task).__name__} is not a Task (see actionpriors.tasks.Task)")


class TaskEnv(gym.Wrapper[Any, Any, Any, Any]):
    """A task's env, knowing its task: a learner given ``task.env`` still checks the task's
    action names against the prior's and keys the Q-table as the task does."""

    def __init__(self, env: gym.Env[Any, Any], task: Task) -> None:
        super().__init__(env)
        self.task = task
        self.action_names = tuple(task.action_names)


def model_of(task: Task) -> TabularModel:
    model = task.tabular_model()
    if model is None:
        raise TypeError(f"{type(task).__name__} has no tabular model")
    return model


def optimal_q(task: Any, gamma: float) -> np.ndarray:
    """The task's exact optimal Q[S, A] (deterministic or stochastic model)."""
    return value_iteration(*model_of(as_task(task)), gamma=gamma)


def reachable(model: TabularModel, starts: Sequence[int]) -> list[int]:
    """The non-terminal states reachable from ``starts`` (outcomes of probability > 0)."""
    targets = model.next_state if model.prob is None else np.where(model.prob > 0, model.next_state, -1)
    successors = targets.reshape(len(model.terminal), -1)
    seen = np.zeros(len(model.terminal), dtype=bool)
    seen[list(starts)] = True
    frontier = np.asarray(starts)
    while frontier.size:
        nxt = successors[frontier[~model.terminal[frontier]]].ravel()
        nxt = np.unique(nxt[nxt >= 0])
        frontier = nxt[~seen[nxt]]
        seen[frontier] = True
    return np.flatnonzero(seen & ~model.terminal).tolist()


#: Where envs keep their own step limit: the grid worlds, MiniGrid.
_OWN_LIMITS = ("max_episode_steps", "max_steps")


def episode_limit(env: gym.Env[Any, Any]) -> int | None:
    """The step at which ``env`` truncates: its own limit or a TimeLimit from make, the tighter."""
    own = [getattr(env.unwrapped, name, None) for name in _OWN_LIMITS]
    spec = env.spec.max_episode_steps if env.spec is not None else None
    limits = [int(x) for x in (*own, spec) if isinstance(x, int | np.integer) and x > 0]
    return min(limits) if limits else None


def optimal_return(task: Any, gamma: float) -> float:
    """The optimal policy's expected undiscounted return, averaged over start states."""
    task = as_task(task)
    model = model_of(task)
    policy = np.argmax(optimal_q(task, gamma), axis=1)
    horizon = episode_limit(task.env) or 10_000
    return float(np.mean(policy_return(*model, policy, horizon)[list(task.start_states)]))


class ToyTextTask:
    """A task of a Gymnasium toy-text env (FrozenLake, CliffWalking, Taxi): model from ``P``.

    States are the env's ``Discrete`` observations; start states are those its initial
    distribution can draw. ``action_names`` defaults to the env's own order.
    """

    def __init__(self, env: gym.Env[Any, Any], action_names: Sequence[str] | None = None) -> None:
        self._env = env
        self._model = TabularModel.from_gym_P(env)
        if action_names is None:
            family = type(env.unwrapped).__name__.removesuffix("Env")
            if family not in TOY_TEXT_ACTIONS:
                raise ValueError(f"name the actions of {family}: action_names=[...]")
            action_names = TOY_TEXT_ACTIONS[family]
        if len(action_names) != env.action_space.n:  # type: ignore[attr-defined]
            raise ValueError("one action name per action of the env")
        self._actions = tuple(action_names)
        self._env = TaskEnv(env, self)
        initial = np.asarray(env.unwrapped.initial_state_distrib)  # type: ignore[attr-defined]
        self._starts = np.flatnonzero(initial > 0).tolist()
        self._live = reachable(self._model, self._starts)

    @property
    def action_names(self) -> tuple[str, ...]:
        return self._actions

    @property
    def start_states(self) -> list[int]:
        return self._starts

    @property
    def env(self) -> gym.Env[Any, Any]:
        return self._env

    @property
    def live_states(self) -> list[int]:
        return self._live

    def state_of(self, obs: Any, info: dict[str, Any]) -> int:
        return int(obs)

    def observation_keys(self, encoder: Encoder) -> list[str]:
        return encoder.keys(range(len(self._model.terminal)))

    def tabular_model(self) -> TabularModel:
        return self._model
