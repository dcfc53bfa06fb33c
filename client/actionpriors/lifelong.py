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
from actionpriors.encoders import Encoder
from actionpriors.learner import Curve, QLearner, QLearnerConfig, SuccessFn, reached_goal
from actionpriors.remote import RemotePrior
from actionpriors.tasks import Task, as_task, model_of, optimal_q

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


def greedy_trajectories(
    task: Any, encoder: Encoder, q: np.ndarray, success_fn: SuccessFn = reached_goal
) -> list[Trajectory]:
    """The greedy path of ``q`` from every start state, keeping only those that succeed.

    A path succeeds when it enters a terminal state and ``success_fn(last reward, True, {})``
    holds (by default: a positive reward, the goal). A path
    that revisits a state would loop forever under a deterministic greedy policy, so it is
    dropped: only successful behaviour is evidence of a useful action. The last step carries
    no action. Needs a deterministic model.
    """
    task = as_task(task)
    model = model_of(task)
    if not model.deterministic:
        raise TypeError("greedy trajectories need a deterministic model; record them with RecordKeys")
    keys = task.observation_keys(encoder)
    best = np.argmax(q, axis=1).tolist()
    next_state, reward, terminal = model.next_state.tolist(), model.reward.tolist(), model.terminal.tolist()
    trajectories = []
    for start in task.start_states:
        path: Trajectory = []
        seen = set()
        state, last = start, 0.0
        while not terminal[state] and state not in seen:
            seen.add(state)
            path.append((keys[state], best[state]))
            last = reward[state][best[state]]
            state = next_state[state][best[state]]
        if terminal[state] and success_fn(last, True, {}):
            trajectories.append([*path, (keys[state], None)])
    return trajectories


def contribute(
    client: PriorClient,
    domain: str,
    task: Any,
    encoder: Encoder,
    q: np.ndarray,
    *,
    form: Form = "q",
    weight: float = 1.0,
    label: str = "",
    rows: np.ndarray | None = None,
    tags: dict[str, str] | None = None,
) -> list[Contribution]:
    """Submit one task's Q-function to the store, as Q rows or as greedy trajectories.

    Q rows go for every live state (non-terminal, reachable), or only those where ``rows`` is True (e.g. those
    a learner actually updated: an untouched row is all ties and says nothing). Actions a
    learner pruned (-inf) go as the lowest finite value: never an argmax.
    """
    task = as_task(task)
    if form == "trajectories":
        trajectories = greedy_trajectories(task, encoder, q)
        return (
            client.submit_trajectories(domain, trajectories, weight=weight, label=label, tags=tags)
            if trajectories
            else []
        )
    states = [s for s in task.live_states if rows is None or rows[s]]
    if not states:
        return []
    keys = task.observation_keys(encoder)
    values = np.nan_to_num(np.asarray(q, dtype=np.float64)[states], neginf=-1e300)
    return client.submit_q_function(
        domain, values, [keys[s] for s in states], weight=weight, label=label, tags=tags
    )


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
