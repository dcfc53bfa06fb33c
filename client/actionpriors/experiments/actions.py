"""`actions`: does the prior's benefit grow with the size of the action set?

The paper predicts it (a prior prunes useless actions, and there are more to prune) but
does not show it. Each noise maze gets 0, 4, 12 or 28 useless no-op actions (4 to 32
actions). The same training mazes submit their optimal Q-functions (no-ops are never
optimal, so they only ever hold alpha0) and the same new mazes are learned by Q-learning
and by eps-QPAP; the benefit is eps-QPAP's gain in early return and in episodes to 90%.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.mazes import NoiseMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import (
    SUMMARY_COLUMNS,
    Context,
    RunSizes,
    compare,
    q_learning,
    qpap,
    train,
)
from actionpriors.experiments.results import table, write_rows

NAME = "actions"
EXTRA = (0, 4, 12, 28)
COLUMNS = ("actions", "method", *SUMMARY_COLUMNS)


@dataclass(frozen=True)
class Sizes(RunSizes):
    """Training and held-out mazes, runs per held-out maze, episodes per run, no-ops added."""

    train: int = 10
    tasks: int = 10
    repeats: int = 3
    episodes: int = 400
    extras: tuple[int, ...] = EXTRA

    @classmethod
    def quick(cls) -> Self:
        return cls(train=3, tasks=2, repeats=1, episodes=60, extras=EXTRA[:2])


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Sizes)
    extras = sizes.extras
    train_seeds = list(zip(ctx.seeds(sizes.train), ctx.seeds(sizes.train), strict=True))
    test_seeds = list(zip(ctx.seeds(sizes.tasks), ctx.seeds(sizes.tasks), strict=True))
    run_seeds = [ctx.seeds(sizes.repeats) for _ in test_seeds]
    rows: list[dict[str, Any]] = []
    gains: list[dict[str, Any]] = []
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    domains: dict[int, str] = {}
    for extra in extras:
        n_actions = 4 + extra
        train_tasks = [NoiseMaze(maze_seed=m, task_seed=g, extra_actions=extra) for m, g in train_seeds]
        test_tasks = [NoiseMaze(maze_seed=m, task_seed=g, extra_actions=extra) for m, g in test_seeds]
        domains[n_actions] = ctx.domain(NAME, f"a{n_actions}", "occ8")
        train(ctx, domains[n_actions], train_tasks, Occupancy8Encoder(), desc=f"{n_actions} actions")
        methods = (q_learning(), qpap(domains[n_actions]))
        method_rows, method_series = compare(
            ctx,
            methods,
            test_tasks,
            sizes.episodes,
            run_seeds,
            "{method}, {actions} actions",
            actions=n_actions,
        )
        rows += method_rows
        series |= method_series
        base, prior = method_rows
        gains.append(
            {
                "actions": n_actions,
                "early_return_gain": prior["early_return_mean"] - base["early_return_mean"],
                "episodes_to_90_saved": base["episodes_to_90_mean"] - prior["episodes_to_90_mean"],
                "episodes_to_90_ratio": prior["episodes_to_90_mean"] / base["episodes_to_90_mean"],
            }
        )
    out = ctx.out
    files = [
        *ctx.write_results(NAME, rows, series, domains=domains, gains=gains),
        write_rows(out / "gains.csv", gains),
        plots.curves(
            out / "curves.png",
            {
                k: v
                for k, v in series.items()
                if k.endswith((f" {4 + extras[0]} actions", f" {4 + extras[-1]} actions"))
            },
            title="noise mazes, new layouts: fewest and most actions",
            ylim_bottom=-1200,
            note=plots.run_note(ctx),
        ),
        *plots.summary_bars(
            out, rows, groups=[f"{r['actions']} actions" for r in rows], note=plots.run_note(ctx)
        ),
    ]
    gain_columns = ("actions", "early_return_gain", "episodes_to_90_saved", "episodes_to_90_ratio")
    return Report(table(rows, COLUMNS) + "\n\n" + table(gains, gain_columns), files)


EXPERIMENT = Experiment(NAME, "the prior's benefit as useless actions are added (4 to 32 actions)", run)
