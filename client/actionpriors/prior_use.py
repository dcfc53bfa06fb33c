"""How a learner uses its prior: every ``prior_use`` mode, and the one epsilon-greedy step.

An unseen observation key gets alpha0, so with one pseudocount for every action a learner
behaves as under a uniform prior in all. ``c`` below is the task's cheapest step cost
(``QLearnerConfig.step_cost``): 1 where every step costs -1, 0 where rewards are sparse.

- ``guided`` (the default): greedy ties are broken by the prior's mean, so the prior orders
  which untried action goes first, and actions it does not support (mean below
  ``support / |A|``) start ``gamma * c / (1 - gamma)`` below the rest: one cheapest step
  above ``-c / (1 - gamma)``, the value a move that only loops falls towards, so a wrong
  supported move sinks under them and they get tried. With sparse rewards (c = 0) that gap
  is 0: nothing starts lower and no goal is cut off; with a step cost it uses the prior
  as ``optimism`` does. Needs no knowledge of the reward scale: ``c`` comes from the
  task's model, or from the rewards seen so far;
- ``explore`` (Rosman & Ramamoorthy 2012, eps-QPAP): only the epsilon draws come from it.
  Helps where every step costs (Q = 0 is optimistic, the greedy step tries everything
  anyway) only on the draws, and barely where rewards are sparse (all Q tie at 0);
- ``tie_break``: greedy ties are also broken by the prior's mean. Best where rewards are
  sparse (Q ties until the goal is found, so the prior leads); with a step cost the
  greedy step still tries every action once before it repeats one;
- ``optimism``: unsupported actions start at ``q_unsupported`` (default as ``guided``'s,
  from the step cost), the rest at ``q_init``; ties stay uniform. Best with many actions
  and a step cost; with sparse rewards its gap is 0 and it is ``explore``. A prior that
  points elsewhere costs the loop's fall to ``-c / (1 - gamma)`` per wrong move;
- ``prune`` (Rosman & Ramamoorthy 2015's context pruning; Abel et al. 2015 prune below
  0.2/|A|): unsupported actions are removed from the greedy argmax, from exploration and
  from the bootstrap max (their Q is -inf); never every action. It can cut a start off
  its goal when the prior points elsewhere: check with ``reachability.cut_off_starts``.

The learner's Python loops step with `PriorUsage.act`; the compiled loop (``fastloop``)
reads the same rows, kept actions and tie-breaking from a `PriorUsage` as arrays.
"""

from __future__ import annotations

import random
from bisect import bisect_right
from typing import Literal, get_args

import numpy as np

from actionpriors.priors import ActionPrior, supported, uncounted

PriorUse = Literal["guided", "explore", "tie_break", "optimism", "prune"]
PRIOR_USES: tuple[PriorUse, ...] = get_args(PriorUse)
#: The uses that shape a state's initial Q row by the prior.
SHAPING_USES: frozenset[PriorUse] = frozenset({"guided", "optimism", "prune"})
#: The uses that break greedy ties by the prior's mean.
TIE_BREAKING_USES: frozenset[PriorUse] = frozenset({"guided", "tie_break"})
#: A state's actions left by ``prune``: the cumulative prior mean over them, and them.
Kept = tuple[list[float], list[int]]


class PriorUsage:
    """A prior as a learner uses it under one ``prior_use``: where each Q row starts,
    which actions ``prune`` keeps, how greedy ties are broken, and the epsilon-greedy step.

    Rows are Python lists of floats, one value per action; pruned actions hold -inf.
    """

    def __init__(self, prior: ActionPrior, use: PriorUse, support: float, q_init: float) -> None:
        self.prior = prior
        self.use = use
        self.support = support
        self.q_init = q_init
        self.shaped = use in SHAPING_USES
        self.ties_by_prior = use in TIE_BREAKING_USES

    def initial_row(self, key: str | None, unsupported_start: float) -> list[float]:
        """The Q row a state with observation ``key`` starts from: ``q_init``, and, under
        the shaping uses, ``unsupported_start`` (-inf under ``prune``) for the actions the
        prior does not support. Its look-up leaves the prior's coverage as it was."""
        n = self.prior.n_actions
        if not self.shaped or key is None:
            return [self.q_init] * n
        with uncounted(self.prior):  # coverage counts what a learner explores with, not this
            kept = supported(self.prior.probs(key), self.support).tolist()
        bad = -np.inf if self.use == "prune" else unsupported_start
        return [self.q_init if x else bad for x in kept]

    def kept(self, key: str, row: list[float]) -> Kept | None:
        """The actions a pruned row keeps, with the prior's mean renormalised over them; None
        when nothing is pruned (exploration then samples the prior itself)."""
        if -np.inf not in row:
            return None
        actions = [a for a, v in enumerate(row) if v != -np.inf]
        weights = np.asarray(self.prior.probs(key))[actions]
        return np.cumsum(weights / weights.sum()).tolist(), actions

    def act(
        self, row: list[float], key: str, kept: Kept | None, u: float, eps: float, rng: random.Random
    ) -> int:
        """The epsilon-greedy action from the step's one uniform draw ``u``: explore when
        ``u < eps`` (a draw from the prior, or from the kept actions), else greedy.

        Given ``u >= eps``, ``(u - eps) / (1 - eps)`` is uniform on [0, 1), so the draw that
        decided "not exploring" also breaks a greedy tie."""
        if u < eps:
            return self.prior.sample(key, rng) if kept is None else draw_kept(kept, rng)
        best = max(row)
        action = row.index(best)
        if row.count(best) == 1:
            return action
        return self.break_tie(row, key, (u - eps) / (1.0 - eps))

    def break_tie(self, row: list[float], key: str, v: float) -> int:
        """A greedy action chosen by ``v`` in [0, 1): by the prior's mean among the tied
        actions where this use breaks ties by it (and the mean differs), else uniformly."""
        best = max(row)
        ties = [a for a, value in enumerate(row) if value == best]
        if len(ties) == 1:
            return ties[0]
        if self.ties_by_prior:
            probs = self.prior.probs(key)
            weights = [float(probs[a]) for a in ties]
            if max(weights) != min(weights):
                cdf = np.cumsum(weights) / sum(weights)
                return ties[min(bisect_right(cdf.tolist(), v), len(ties) - 1)]
        return ties[int(v * len(ties))]

    def greedy(self, row: list[float], key: str | None) -> int:
        """The greedy action for evaluation, deterministic: among ties, the prior's likeliest
        where this use breaks ties by it and ``key`` is given, else the lowest index."""
        best = max(row)
        ties = [a for a, value in enumerate(row) if value == best]
        if len(ties) > 1 and self.ties_by_prior and key is not None:
            with uncounted(self.prior):
                probs = self.prior.probs(key)
            return max(ties, key=lambda a: float(probs[a]))
        return ties[0]


def draw_kept(kept: Kept, rng: random.Random) -> int:
    """An exploration action from the prior restricted to the actions ``prune`` kept."""
    cdf, actions = kept
    return actions[min(bisect_right(cdf, rng.random()), len(actions) - 1)]
