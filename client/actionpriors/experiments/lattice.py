"""`lattice`: the paper's Figure 2. Q-learning vs eps-QSAP vs eps-QPAP on the 23x23 lattice.

Ten training tasks (random goals) submit their optimal Q-functions to the store, once keyed
by state (eps-QSAP) and once by 8-neighbour occupancy (eps-QPAP); ten new goals on the same
lattice are then learned with each prior, downloaded from the store.
"""

from __future__ import annotations

from actionpriors.encoders import Occupancy8Encoder, StateEncoder
from actionpriors.envs.mazes import LatticeMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import (
    Comparison,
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

NAME = "lattice"
COLUMNS = (
    "method",
    "early_return_mean",
    "early_return_sd",
    "episodes_to_90_mean",
    "episodes_to_90_sd",
    "reached",
)


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Comparison)
    train_tasks = [LatticeMaze(task_seed=s) for s in ctx.seeds(sizes.train)]
    test_tasks = [LatticeMaze(task_seed=s) for s in ctx.seeds(sizes.tasks)]
    run_seeds = [ctx.seeds(sizes.repeats) for _ in test_tasks]
    state_domain, occ_domain = ctx.domain(NAME, "state"), ctx.domain(NAME, "occ8")
    versions = {
        "state": train(ctx, state_domain, train_tasks, StateEncoder(), desc="lattice state keys"),
        "occ8": train(ctx, occ_domain, train_tasks, Occupancy8Encoder(), desc="lattice occ8 keys"),
    }
    optimal = [optimal_return(env) for env in test_tasks]
    rows, series = [], {}
    for method in (q_learning(), qsap(state_domain), qpap(occ_domain)):
        returns = learn(ctx, method, test_tasks, sizes.episodes, run_seeds, ctx.learner)
        rows.append(summarise(method.name, returns, optimal))
        series[method.name] = curve_stats(returns)
    out = ctx.out
    files = [
        *write_comparison(
            out,
            ctx.header(NAME),
            rows,
            series,
            domains={"state": state_domain, "occ8": occ_domain},
            domain_versions=versions,
        ),
        plots.curves(
            out / "curves.png",
            series,
            title=f"23x23 lattice: {sizes.tasks} new tasks, priors from {sizes.train} training tasks",
            optimal=float(sum(optimal) / len(optimal)),
            ylim_bottom=-1000,
        ),
        *plots.summary_bars(out, rows),
    ]
    return Report(table(rows, COLUMNS), files)


EXPERIMENT = Experiment(NAME, "Figure 2: Q-learning vs eps-QSAP vs eps-QPAP on the 23x23 lattice", run)
