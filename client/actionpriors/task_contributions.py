"""What a finished task contributes to the store: its Q rows, or its greedy trajectories.

The lifelong loop calls `contribute` after each task, and the experiments' training step
calls it with each training task's optimal Q-function.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from actionpriors.client import PriorClient
from actionpriors.client.types import Contribution
from actionpriors.encoders import Encoder
from actionpriors.learner import SuccessFn, reached_goal
from actionpriors.tasks import as_task, model_of

#: What is sent: Q rows (argmax counts) or greedy trajectories (presence counts).
Form = Literal["q_function", "trajectories"]
Trajectory = list[tuple[str, int | None]]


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
    form: Form = "q_function",
    weight: float = 1.0,
    label: str = "",
    rows: np.ndarray | None = None,
    tags: dict[str, str] | None = None,
) -> list[Contribution]:
    """Submit one task's Q-function to the store, as Q rows or as greedy trajectories.

    Q rows go for every live state (non-terminal, reachable), or only those where ``rows`` is True (e.g. those
    a learner actually updated: an untouched row is all ties and says nothing). Actions a
    learner pruned (-inf) go as the lowest finite value: never an argmax.

    A task's n greedy trajectories share its ``weight`` (each counts weight / n): they all
    head for one goal, so counted one by one they made one task's moves look like the
    evidence of n tasks, and `optimism` then started every other move pessimistic.
    """
    task = as_task(task)
    if form == "trajectories":
        trajectories = greedy_trajectories(task, encoder, q)
        if not trajectories:
            return []
        share = weight / len(trajectories)
        return client.submit_trajectories(domain, trajectories, weight=share, label=label, tags=tags)
    states = [s for s in task.live_states if rows is None or rows[s]]
    if not states:
        return []
    keys = task.observation_keys(encoder)
    values = np.nan_to_num(np.asarray(q, dtype=np.float64)[states], neginf=-1e300)
    return client.submit_q_function(
        domain, values, [keys[s] for s in states], weight=weight, label=label, tags=tags
    )
