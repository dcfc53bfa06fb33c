"""`noise`: the paper's Figure 4. Q-learning vs eps-QSAP vs eps-QPAP on noise mazes.

Both noise worlds: the paper's (an open grid with 50-80% obstacles, ``NoiseMaze``) and the
lattice with 50-80% of its free cells blocked (``LatticeNoiseMaze``). Two settings in each,
because the two priors transfer differently and both should be seen:

- ``same layout``: training and test tasks are different goals in one noise maze. State
  keys mean the same cell in every task, so eps-QSAP's prior is meaningful here.
- ``new layouts``: every task has its own maze. A state key then names a cell that may be
  a wall elsewhere; only the occupancy keys of eps-QPAP carry over.

Ten training tasks feed each setting's two domains (state and occ8 keys) with their
optimal Q-functions; ten new tasks are learned with the downloaded priors.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from actionpriors.encoders import Occupancy8Encoder, StateEncoder
from actionpriors.envs.mazes import LatticeNoiseMaze, NoiseMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import (
    Context,
    curve_stats,
    learn,
    optimal_return,
    q_learning,
    qpap,
    qsap,
    summarise,
    train,
)
from actionpriors.experiments.results import table, write_comparison

NAME = "noise"
COLUMNS = (
    "setting",
    "method",
    "early_return_mean",
    "early_return_sd",
    "episodes_to_90_mean",
    "episodes_to_90_sd",
    "reached",
)


WORLDS = {"open noise": NoiseMaze, "lattice noise": LatticeNoiseMaze}


def _tasks(ctx: Context, n: int, layout: int | None, maze: type[NoiseMaze]) -> list[NoiseMaze]:
    """``n`` tasks: goals in the maze ``layout``, or each in a fresh maze when it is None."""
    return [
        maze(maze_seed=layout if layout is not None else seed, task_seed=goal)
        for seed, goal in zip(ctx.seeds(n), ctx.seeds(n), strict=True)
    ]


def run(ctx: Context) -> Report:
    n_train, n_test, repeats, episodes = (3, 3, 1, 60) if ctx.quick else (10, 10, 5, 400)
    rows: list[dict[str, Any]] = []
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    domains: dict[str, str] = {}
    layout = ctx.seeds(1)[0]
    settings = [
        (f"{world}, {name}", maze, cls)
        for world, cls in WORLDS.items()
        for name, maze in (("same layout", layout), ("new layouts", None))
    ]
    for setting, maze, cls in settings:
        train_tasks, test_tasks = _tasks(ctx, n_train, maze, cls), _tasks(ctx, n_test, maze, cls)
        tag = setting.replace(", ", "-").replace(" ", "-")
        state_domain, occ_domain = ctx.domain(NAME, tag, "state"), ctx.domain(NAME, tag, "occ8")
        train(ctx.client, state_domain, train_tasks, StateEncoder(), desc=f"{setting} state keys")
        train(ctx.client, occ_domain, train_tasks, Occupancy8Encoder(), desc=f"{setting} occ8 keys")
        domains |= {f"{tag}.state": state_domain, f"{tag}.occ8": occ_domain}
        optimal = [optimal_return(env) for env in test_tasks]
        run_seeds = [ctx.seeds(repeats) for _ in test_tasks]
        for method in (q_learning(), qsap(state_domain), qpap(occ_domain)):
            returns = learn(ctx.client, method, test_tasks, episodes, run_seeds, ctx.learner)
            rows.append(summarise(method.name, returns, optimal, setting=setting))
            series[f"{method.name} ({setting})"] = curve_stats(returns)
    out = ctx.out
    files = [
        *write_comparison(
            out,
            ctx.header(NAME),
            rows,
            series,
            train_tasks=n_train,
            test_tasks=n_test,
            repeats=repeats,
            episodes=episodes,
            domains=domains,
        ),
    ]
    for setting, _, _ in settings:
        picked = {k.split(" (")[0]: v for k, v in series.items() if k.endswith(f"({setting})")}
        files.append(
            plots.curves(
                out / f"curves_{setting.replace(', ', '_').replace(' ', '_')}.png",
                picked,
                title=f"noise mazes, {setting}: {n_test} new tasks, priors from {n_train}",
                ylim_bottom=-1000,
            )
        )
    files.extend(plots.summary_bars(out, rows, groups=[r["setting"] for r in rows]))
    return Report(table(rows, COLUMNS), files)


EXPERIMENT = Experiment(NAME, "Figure 4: the three learners on noise mazes, one layout and new layouts", run)
