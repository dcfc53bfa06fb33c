"""The lifelong loop: each task is learned with the store's current prior, then feeds it.

For every task in a sequence the learner explores with a `RemotePrior` revalidated just
before the task starts, learns for a fixed number of episodes, and then contributes what
it found: the learned Q-function, the task's optimal one (value iteration, the paper's
training policies), or the greedy trajectories of either. The next task therefore starts
from a prior that includes every earlier task.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from actionpriors.client import Contribution, PriorClient
from actionpriors.client import ensure_domain as ensure_domain  # re-exported: it moved into the SDK
from actionpriors.encoders import Encoder, observation_rows
from actionpriors.envs.grid import GridWorld
from actionpriors.learner import Curve, QLearner, QLearnerConfig
from actionpriors.remote import RemotePrior
from actionpriors.solver import value_iteration

#: Which Q-function a finished task contributes.
Source = Literal["learned", "optimal"]
#: What is sent: Q rows (argmax counts) or greedy trajectories (presence counts).
Form = Literal["q", "trajectories"]
Trajectory = list[tuple[str, int | None]]


@dataclass(frozen=True)
class LifelongConfig:
    """How each task is learned and what it contributes afterwards."""

    episodes: int = 200  # learning episodes per task
    source: Source = "learned"
    form: Form = "q"
    weight: float = 1.0  # the contribution's weight in the store
    learner: QLearnerConfig = field(default_factory=QLearnerConfig)


@dataclass(frozen=True)
class TaskResult:
    """One task of the sequence: its learning curve and what it added to the store."""

    index: int
    label: str
    prior_version: int  # the domain version the task explored with
    curve: Curve
    contributions: list[Contribution]


def optimal_q(env: gym.Env[Any, Any], gamma: float) -> np.ndarray:
    """The task's exact optimal Q[S, A]."""
    return value_iteration(*as_grid(env).transition_table(), gamma=gamma)


def greedy_trajectories(env: gym.Env[Any, Any], encoder: Encoder, q: np.ndarray) -> list[Trajectory]:
    """The greedy path of ``q`` from every start cell, keeping only those that reach the goal.

    A path that revisits a cell would loop forever under a deterministic greedy policy, so it
    is dropped: only successful behaviour is evidence of a useful action. The goal step
    carries no action.
    """
    grid = as_grid(env)
    model = grid.transition_table()
    keys = encoder.keys(grid.all_observations())
    best = np.argmax(q, axis=1).tolist()
    next_state = model.next_state.tolist()
    trajectories = []
    for start in grid.start_cells:
        path: Trajectory = []
        seen = set()
        cell = start
        while cell != grid.goal and cell not in seen:
            seen.add(cell)
            path.append((keys[cell], best[cell]))
            cell = next_state[cell][best[cell]]
        if cell == grid.goal:
            trajectories.append([*path, (keys[cell], None)])
    return trajectories


def contribute(
    client: PriorClient,
    domain: str,
    env: gym.Env[Any, Any],
    encoder: Encoder,
    q: np.ndarray,
    *,
    form: Form = "q",
    weight: float = 1.0,
    label: str = "",
    rows: np.ndarray | None = None,
) -> list[Contribution]:
    """Submit one task's Q-function to the store, as Q rows or as greedy trajectories.

    Q rows go for every start cell, or only the cells where ``rows`` is True (e.g. those
    a learner actually updated: an untouched row is all ties and says nothing).
    """
    grid = as_grid(env)
    if form == "trajectories":
        trajectories = greedy_trajectories(env, encoder, q)
        return (
            client.submit_trajectories(domain, trajectories, weight=weight, label=label)
            if trajectories
            else []
        )
    cells = grid.start_cells if rows is None else [c for c in grid.start_cells if rows[c]]
    if not cells:
        return []
    keys, values = observation_rows(encoder, grid.all_observations(), q, cells)
    return client.submit_q_function(domain, values, keys, weight=weight, label=label)


def run_lifelong(
    client: PriorClient,
    domain: str,
    tasks: Iterable[gym.Env[Any, Any]],
    encoder: Encoder,
    config: LifelongConfig,
    rng: np.random.Generator,
    *,
    prior: RemotePrior | None = None,
    on_task: Callable[[TaskResult], None] | None = None,
) -> list[TaskResult]:
    """Learn each task with the domain's current prior, then contribute it; returns the curves.

    ``prior`` may be passed to share its download with the caller; it is refreshed (one
    conditional request) before every task. ``on_task`` sees each result as it finishes.
    """
    prior = prior if prior is not None else RemotePrior(client, domain)
    results = []
    for index, env in enumerate(tasks):
        prior.refresh()
        version = prior.version
        grid = as_grid(env)
        learner = QLearner(len(grid.action_names), prior, encoder, config.learner, rng)
        curve = learner.learn_tabular(env, config.episodes, seed=int(rng.integers(2**31)))
        learned = learner.to_q_table(grid.height * grid.width)
        if config.source == "learned":
            q, touched = learned, np.any(learned != config.learner.q_init, axis=1)
        else:
            q, touched = optimal_q(env, config.learner.gamma), None
        label = f"lifelong task {index} ({config.source} {config.form})"
        added = contribute(
            client, domain, env, encoder, q, form=config.form, weight=config.weight, label=label, rows=touched
        )
        result = TaskResult(index, label, version, curve, added)
        results.append(result)
        if on_task is not None:
            on_task(result)
    return results


def as_grid(env: gym.Env[Any, Any]) -> GridWorld:
    """The GridWorld under any wrappers: the loop needs its model and start cells."""
    grid = env.unwrapped
    if not isinstance(grid, GridWorld):
        raise TypeError("the lifelong loop needs GridWorld tasks")
    return grid
