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

from actionpriors.client import PriorClient
from actionpriors.client.types import Contribution
from actionpriors.encoders import Encoder
from actionpriors.learner import Curve, QLearner, QLearnerConfig
from actionpriors.remote import RemotePrior
from actionpriors.task_contributions import Form, contribute
from actionpriors.tasks import Task, as_task, model_of, optimal_q

#: Which Q-function a finished task contributes.
Source = Literal["learned", "optimal"]


@dataclass(frozen=True)
class LifelongConfig:
    """How each task is learned and what it contributes afterwards."""

    episodes: int = 200  # learning episodes per task
    source: Source = "learned"
    form: Form = "q_function"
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


def run_lifelong(
    client: PriorClient,
    domain: str,
    tasks: Iterable[Task | Any],
    encoder: Encoder | Callable[[Task], Encoder],
    config: LifelongConfig,
    rng: np.random.Generator,
    *,
    prior: RemotePrior | None = None,
    on_task: Callable[[TaskResult], None] | None = None,
) -> list[TaskResult]:
    """Learn each task with the domain's current prior, then contribute it; returns the curves.

    ``encoder`` is one encoder for every task, or a function giving each task its own (an
    encoder that reads a map, like FrozenLake's tiles). ``prior`` may be passed to share its
    download with the caller; it is refreshed (one
    conditional request) before every task. ``on_task`` sees each result as it finishes.
    """
    prior = prior if prior is not None else RemotePrior(client, domain)
    results = []
    for index, env in enumerate(tasks):
        prior.refresh()
        version = prior.version
        task = as_task(env)
        task_encoder = encoder if isinstance(encoder, Encoder) else encoder(task)
        learner = QLearner(len(task.action_names), prior, task_encoder, config.learner, rng)
        seed = int(rng.integers(2**31))
        deterministic = task.tabular_model() is not None and model_of(task).deterministic
        if deterministic:  # the fast path takes the task, or an env over one
            curve = learner.learn_tabular(env, config.episodes, seed=seed)
        else:
            curve = learner.learn(env if isinstance(env, gym.Env) else task.env, config.episodes, seed=seed)
        keys = task.observation_keys(task_encoder)
        learned = learner.to_q_table(len(keys), keys)
        if config.source == "learned":
            initial = np.array([learner.initial_values(k) for k in keys])
            q, touched = learned, np.any(learned != initial, axis=1)
        else:
            q, touched = optimal_q(task, config.learner.gamma), None
        label = f"lifelong task {index} ({config.source} {config.form})"
        added = contribute(
            client,
            domain,
            env,
            task_encoder,
            q,
            form=config.form,
            weight=config.weight,
            label=label,
            rows=touched,
        )
        result = TaskResult(index, label, version, curve, added)
        results.append(result)
        if on_task is not None:
            on_task(result)
    return results
