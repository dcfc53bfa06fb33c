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
    SUMMARY_COLUMNS,
    Comparison,
    Context,
    compare,
    q_learning,
    qpap,
    qsap,
    train,
)
from actionpriors.experiments.results import table

NAME = "lattice"
COLUMNS = ("method", *SUMMARY_COLUMNS)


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
    methods = (q_learning(), qsap(state_domain), qpap(occ_domain))
    rows, series = compare(ctx, methods, test_tasks, sizes.episodes, run_seeds)
    domains = {"state": state_domain, "occ8": occ_domain}
    files = [
        *ctx.write_results(NAME, rows, series, domains=domains, domain_versions=versions),
        plots.curves(
            ctx.out / "curves.png",
            series,
            title=f"23x23 lattice: {sizes.tasks} new tasks, priors from {sizes.train} training tasks",
            optimal=rows[0]["optimal_return_mean"],
            ylim_bottom=-1000,
            note=plots.run_note(ctx),
        ),
        *plots.summary_bars(ctx.out, rows, note=plots.run_note(ctx)),
    ]
    return Report(table(rows, COLUMNS), files)


EXPERIMENT = Experiment(NAME, "Figure 2: Q-learning vs eps-QSAP vs eps-QPAP on the 23x23 lattice", run)
