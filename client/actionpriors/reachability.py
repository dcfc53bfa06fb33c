"""Can a prior cut a task's start states off their goal? Check before pruning with it.

``prune`` removes the actions a prior does not support (mean below ``support / |A|``); a
start state with no path to a goal through the actions left can then never succeed.
``optimism`` and ``guided`` keep those actions but start them lower, so such a start is
still reachable, only later: the same check says where a prior will cost them time.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from actionpriors.encoders import Encoder
from actionpriors.priors import ActionPrior, supported, uncounted
from actionpriors.tasks import as_task, model_of, optimal_q


class Reachability(NamedTuple):
    """``cut_off``: start states with no path to a goal through the supported actions;
    ``optimal_unsupported``: the share of start states whose every optimal action is
    unsupported (a learner that trusts the prior starts off the optimal path there)."""

    cut_off: list[int]
    optimal_unsupported: float


def goal_states(task: Any) -> np.ndarray:
    """[S]: terminal states some move enters with a positive reward (the default success)."""
    model = model_of(as_task(task))
    entering = model.terminal[model.next_state] & (model.reward > 0)
    if model.prob is not None:
        entering &= model.prob > 0
    goals = np.zeros(len(model.terminal), dtype=bool)
    goals[model.next_state[entering]] = True
    return goals


def reachability(
    task: Any, prior: ActionPrior, encoder: Encoder, *, support: float = 0.2, gamma: float = 0.95
) -> Reachability:
    """What ``prior`` takes away from ``task`` (see `Reachability`); needs the task's model."""
    task = as_task(task)
    model = model_of(task)
    keys = task.observation_keys(encoder)
    with uncounted(prior):
        means = np.array([prior.probs(k) for k in keys]).reshape(len(keys), prior.n_actions)
    kept = supported(means, support)
    successors = model.next_state if model.prob is None else np.where(model.prob > 0, model.next_state, -1)
    successors = successors.reshape(len(model.terminal), prior.n_actions, -1)
    reaches = goal_states(task)
    while True:  # grow backwards: a state reaches a goal if a kept move can enter one that does
        padded = np.append(reaches, False)  # index -1 (no outcome) reaches nothing
        grown = reaches | (kept & padded[successors].any(axis=2)).any(axis=1)
        if (grown == reaches).all():
            break
        reaches = grown
    starts = list(task.start_states)
    q = optimal_q(task, gamma)
    best = q >= q.max(axis=1, keepdims=True) - 1e-9
    optimal_unsupported = float(np.mean(~(best & kept)[starts].any(axis=1))) if starts else 0.0
    return Reachability([s for s in starts if not reaches[s]], optimal_unsupported)
