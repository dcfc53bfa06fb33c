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

`noise-loo` is the leave-one-out variant: N tasks, each in its own maze, all feed one occ8
domain (each tagged with its index), and each task is then learned with the prior of the
other N-1 (``exclude_tag=task:i``), beside Q-learning and the in-sample prior of all N
(which has seen the task's own optimal policy, so it overstates what a prior can do).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Self

import numpy as np

from actionpriors.encoders import Occupancy8Encoder, StateEncoder
from actionpriors.envs.mazes import LatticeNoiseMaze, NoiseMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import (
    SUMMARY_COLUMNS,
    Comparison,
    Context,
    RunSizes,
    compare,
    curve_stats,
    learn,
    optimal_return,
    q_learning,
    qpap,
    qsap,
    summarise,
    train,
)
from actionpriors.experiments.results import table

NAME = "noise"
COLUMNS = ("setting", "method", *SUMMARY_COLUMNS)


WORLDS = {"open noise": NoiseMaze, "lattice noise": LatticeNoiseMaze}


def _tasks(ctx: Context, n: int, layout: int | None, maze: type[NoiseMaze]) -> list[NoiseMaze]:
    """``n`` tasks: goals in the maze ``layout``, or each in a fresh maze when it is None."""
    return [
        maze(maze_seed=layout if layout is not None else seed, task_seed=goal)
        for seed, goal in zip(ctx.seeds(n), ctx.seeds(n), strict=True)
    ]


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Comparison)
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
        train_tasks, test_tasks = _tasks(ctx, sizes.train, maze, cls), _tasks(ctx, sizes.tasks, maze, cls)
        tag = setting.replace(", ", "-").replace(" ", "-")
        state_domain, occ_domain = ctx.domain(NAME, tag, "state"), ctx.domain(NAME, tag, "occ8")
        train(ctx, state_domain, train_tasks, StateEncoder(), desc=f"{setting} state keys")
        train(ctx, occ_domain, train_tasks, Occupancy8Encoder(), desc=f"{setting} occ8 keys")
        domains |= {f"{tag}.state": state_domain, f"{tag}.occ8": occ_domain}
        run_seeds = [ctx.seeds(sizes.repeats) for _ in test_tasks]
        methods = (q_learning(), qsap(state_domain), qpap(occ_domain))
        setting_rows, setting_series = compare(
            ctx,
            methods,
            test_tasks,
            sizes.episodes,
            run_seeds,
            "{method} ({setting})",
            setting=setting,
        )
        rows += setting_rows
        series |= setting_series
    out = ctx.out
    files = ctx.write_results(NAME, rows, series, domains=domains)
    for setting, _, _ in settings:
        picked = {k.split(" (")[0]: v for k, v in series.items() if k.endswith(f"({setting})")}
        files.append(
            plots.curves(
                out / f"curves_{setting.replace(', ', '_').replace(' ', '_')}.png",
                picked,
                title=f"noise mazes, {setting}: {sizes.tasks} new tasks, priors from {sizes.train}",
                ylim_bottom=-1000,
                note=plots.run_note(ctx),
            )
        )
    files.extend(plots.summary_bars(out, rows, groups=[r["setting"] for r in rows], note=plots.run_note(ctx)))
    return Report(table(rows, COLUMNS), files)


EXPERIMENT = Experiment(NAME, "Figure 4: the three learners on noise mazes, one layout and new layouts", run)

LOO_NAME = "noise-loo"
LOO_COLUMNS = COLUMNS[1:]


@dataclasses.dataclass(frozen=True)
class LeaveOneOutSizes(RunSizes):
    """Tasks (each learned with the prior of the others), runs per task, episodes per run."""

    tasks: int = 10
    repeats: int = 5
    episodes: int = 400

    @classmethod
    def quick(cls) -> Self:
        return cls(tasks=3, repeats=1, episodes=60)


def run_leave_one_out(ctx: Context) -> Report:
    sizes = ctx.sizes(LeaveOneOutSizes)
    episodes = sizes.episodes
    tasks = _tasks(ctx, sizes.tasks, None, NoiseMaze)
    domain = ctx.domain(LOO_NAME, "occ8")
    train(ctx, domain, tasks, Occupancy8Encoder(), desc="every task, occ8 keys")
    optimal = [optimal_return(env) for env in tasks]
    run_seeds = [ctx.seeds(sizes.repeats) for _ in tasks]
    in_sample = dataclasses.replace(qpap(domain), name="eps-QPAP, all N tasks (in-sample)")
    leave_out = dataclasses.replace(qpap(domain), name="eps-QPAP, the other N-1 (leave-one-out)")
    results = {
        "Q-learning": learn(ctx, q_learning(), tasks, episodes, run_seeds, ctx.learner),
        leave_out.name: np.concatenate(
            [
                learn(
                    ctx,
                    dataclasses.replace(leave_out, exclude_tags=(f"task:{i}",)),
                    [env],
                    episodes,
                    [seeds],
                    ctx.learner,
                )
                for i, (env, seeds) in enumerate(zip(tasks, run_seeds, strict=True))
            ]
        ),
        in_sample.name: learn(ctx, in_sample, tasks, episodes, run_seeds, ctx.learner),
    }
    rows = [summarise(name, returns, optimal) for name, returns in results.items()]
    series = {name: curve_stats(returns) for name, returns in results.items()}
    files = [
        *ctx.write_results(LOO_NAME, rows, series, domains={"occ8": domain}),
        plots.curves(
            ctx.out / "curves.png",
            series,
            title=f"noise mazes, new layouts: each of {sizes.tasks} tasks with the prior of the others",
            ylim_bottom=-1000,
            note=plots.run_note(ctx),
        ),
        *plots.summary_bars(ctx.out, rows, note=plots.run_note(ctx)),
    ]
    return Report(table(rows, LOO_COLUMNS), files)


LEAVE_ONE_OUT = Experiment(
    LOO_NAME,
    "noise mazes, leave one task out: each task learned with the prior of the other N-1",
    run_leave_one_out,
)
