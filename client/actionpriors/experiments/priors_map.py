"""`priors-map`: the paper's Figure 1. Which moves the store's prior keeps on 7x7 mazes.

Fifty random perfect mazes, each with a random goal, submit their optimal Q-functions keyed
by 8-neighbour occupancy. The prior is then downloaded and drawn on a maze none of them
used: one arrow per move, as long as its prior mean. Over held-out mazes we also measure
how much of the action set it keeps:

- ``kept``: the fraction of actions whose prior mean is at least half the uniform share
  (``>= 0.5 / A``), averaged over free cells;
- ``perplexity``: ``exp(entropy) / A`` of the prior mean, averaged over free cells (1 is
  uniform, 1/A is a single action);
- ``open``: the fraction of moves that do not bump into a wall, the most a perfect prior
  could keep without losing a useful move, and ``kept_open``, the share of kept actions
  that are open moves.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Self

import numpy as np

from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.grid import GOAL_REWARD, STEP_REWARD
from actionpriors.envs.mazes import RandomMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import Context, RunSizes, qpap, train
from actionpriors.experiments.results import table
from actionpriors.remote import RemotePrior

NAME = "priors-map"
KEEP_SHARE = 0.5
COLUMNS = ("mazes", "cells", "kept", "perplexity", "open", "kept_open")


def _measure(prior: RemotePrior, maze: RandomMaze) -> tuple[np.ndarray, dict[str, float]]:
    """The prior mean per cell [S, A] (zeros on walls) and the kept-fraction measures."""
    encoder = Occupancy8Encoder()
    keys = encoder.keys(maze.all_observations())
    free = maze.free_cells
    means = np.zeros((len(keys), prior.n_actions))
    means[free] = [prior.probs(keys[c]) for c in free]
    a = prior.n_actions
    kept = means[free] >= KEEP_SHARE / a
    reward = maze.transition_table().reward[free]
    is_open = np.isin(reward, (STEP_REWARD, GOAL_REWARD))
    entropy = -np.sum(means[free] * np.log(means[free]), axis=1)
    return means, {
        "kept": float(kept.mean()),
        "perplexity": float(np.mean(np.exp(entropy)) / a),
        "open": float(is_open.mean()),
        "kept_open": float((kept & is_open).sum() / kept.sum()),
    }


@dataclass(frozen=True)
class Sizes(RunSizes):
    """Training mazes, and held-out mazes the prior is measured on."""

    train: int = 50
    tasks: int = 20

    @classmethod
    def quick(cls) -> Self:
        return cls(train=8, tasks=3)


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Sizes)
    n_train, n_heldout = sizes.train, sizes.tasks
    train_tasks = [
        RandomMaze(maze_seed=m, task_seed=g)
        for m, g in zip(ctx.seeds(n_train), ctx.seeds(n_train), strict=True)
    ]
    domain = ctx.domain(NAME, "occ8")
    version = train(ctx, domain, train_tasks, Occupancy8Encoder(), desc="7x7 mazes, occ8 keys")
    prior = ctx.remote_prior(qpap(domain))
    shown, *others = [RandomMaze(maze_seed=m) for m in ctx.seeds(1 + n_heldout)]
    means, shown_stats = _measure(prior, shown)
    heldout = [_measure(prior, maze)[1] for maze in others]
    rows = [
        {"mazes": "shown maze", "cells": len(shown.free_cells), **shown_stats},
        {
            "mazes": f"{n_heldout} held-out mazes",
            "cells": int(np.mean([len(m.free_cells) for m in others])),
            **{k: float(np.mean([h[k] for h in heldout])) for k in shown_stats},
        },
    ]
    files = [
        *ctx.write_results(
            NAME,
            rows,
            domain=domain,
            domain_version=version,
            known_observations=len(prior.table),
            keep_share=KEEP_SHARE,
            shown_blocked=shown.blocked.astype(int),
            shown_means=means,
        ),
        plots.prior_map(
            ctx.out / "priors_map.png",
            shown.blocked,
            means,
            title=f"occ8 prior mean from {n_train} optimal policies on 7x7 mazes (held-out maze)",
            note=plots.run_note(ctx),
        ),
    ]
    return Report(table(rows, COLUMNS), files)


EXPERIMENT = Experiment(  # no learner: only the pseudocount applies
    NAME,
    "Figure 1: arrows of the prior's useful moves on a 7x7 maze",
    run,
    frozenset({"--pseudocount-per-action"}),
)
