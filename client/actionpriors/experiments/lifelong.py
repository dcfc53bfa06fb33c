"""`lifelong`: how a new task's cost falls as the store accumulates tasks.

A sequence of noise mazes, each with its own layout, goes through the lifelong loop: each
task is learned with the store's current eps-QPAP prior, then contributes to it. After 0,
1, 2, 4, 8 and 16 tasks the prior is frozen and a fixed set of held-out mazes is learned
with it. Three contribution rules run side by side, each in its own domain:

- ``optimal Q``: the task's exact optimal Q-function (what the paper trains on);
- ``learned Q``: the learner's own Q-table, rows it never updated left out;
- ``learned trajectories``: the learned greedy paths that reach the goal (presence counts).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.mazes import NoiseMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import (
    EARLY,
    THRESHOLD,
    Context,
    alpha0,
    curve_stats,
    learn,
    optimal_return,
    qpap,
    summarise,
)
from actionpriors.experiments.results import table, write_comparison
from actionpriors.lifelong import Form, LifelongConfig, Source, ensure_domain, run_lifelong
from actionpriors.remote import RemotePrior

NAME = "lifelong"
RULES: dict[str, tuple[Source, Form]] = {
    "optimal Q": ("optimal", "q"),
    "learned Q": ("learned", "q"),
    "learned trajectories": ("learned", "trajectories"),
}
COLUMNS = (
    "rule",
    "tasks_in_store",
    "version",
    "early_return_mean",
    "early_return_sd",
    "episodes_to_90_mean",
    "episodes_to_90_sd",
    "reached",
)


def _learn_sequence(
    ctx: Context, rule: str, domain: str, sequence: list[NoiseMaze], episodes: int
) -> tuple[list[dict[str, Any]], list[int]]:
    """The whole sequence through the lifelong loop; returns each task's record and the
    domain's version after 0, 1, ... tasks. A replay learns nothing (its versions are pinned)."""
    if ctx.replaying:
        return [], []
    source, form = RULES[rule]
    actions = sequence[0].action_names
    ensure_domain(ctx.client, domain, actions, pseudocount=alpha0(actions), description=f"lifelong, {rule}")
    config = LifelongConfig(episodes=episodes, source=source, form=form, learner=ctx.learner)
    prior = RemotePrior(ctx.client, domain)
    results = run_lifelong(ctx.client, domain, sequence, Occupancy8Encoder(), config, ctx.rng, prior=prior)
    records = [
        {
            "task": result.index,
            "prior_version": result.prior_version,
            "early_return": float(result.curve.returns[:EARLY].mean()),
            "contributions": len(result.contributions),
        }
        for result in results
    ]
    after = [result.prior_version for result in results] + [ctx.client.get_domain(domain).version]
    return records, after


def run(ctx: Context) -> Report:
    checkpoints, n_test, repeats, episodes, task_episodes = (
        ((0, 1, 2), 2, 1, 60, 40) if ctx.quick else ((0, 1, 2, 4, 8, 16), 8, 2, 300, 200)
    )
    n_tasks = checkpoints[-1]
    sequence = [
        NoiseMaze(maze_seed=m, task_seed=g)
        for m, g in zip(ctx.seeds(n_tasks), ctx.seeds(n_tasks), strict=True)
    ]
    test_tasks = [
        NoiseMaze(maze_seed=m, task_seed=g) for m, g in zip(ctx.seeds(n_test), ctx.seeds(n_test), strict=True)
    ]
    optimal = [optimal_return(env) for env in test_tasks]
    run_seeds = [ctx.seeds(repeats) for _ in test_tasks]
    rows: list[dict[str, Any]] = []
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    sequence_curves: dict[str, list[dict[str, Any]]] = {}
    domains = {}
    for rule, (source, form) in RULES.items():
        domain = ctx.domain(NAME, source, form)
        domains[rule] = domain
        sequence_curves[rule], after = _learn_sequence(ctx, rule, domain, sequence, task_episodes)
        for k in checkpoints:
            # The store's prior as it was after k tasks: as_of pins it, nothing is rebuilt.
            method = dataclasses.replace(qpap(domain), as_of=after[k] if after else None)
            returns = learn(ctx, method, test_tasks, episodes, run_seeds, ctx.learner)
            version = ctx.served[-1]["version"]
            rows.append(summarise(rule, returns, optimal, tasks_in_store=k, version=version))
            if k in (checkpoints[0], checkpoints[-1]):
                series[f"{rule}, {k} tasks"] = curve_stats(returns)
    out = ctx.out
    by_rule = {rule: [r for r in rows if r["method"] == rule] for rule in RULES}
    for row in rows:
        row["rule"] = row.pop("method")
    files = [
        *write_comparison(
            out,
            ctx.header(NAME),
            rows,
            series,
            checkpoints=checkpoints,
            test_tasks=n_test,
            repeats=repeats,
            episodes=episodes,
            task_episodes=task_episodes,
            domains=domains,
            sequence=sequence_curves,
        ),
        plots.lines(
            out / "early_return.png",
            list(checkpoints),
            {
                r: ([x["early_return_mean"] for x in v], [x["early_return_sd"] for x in v])
                for r, v in by_rule.items()
            },
            title=f"held-out noise mazes: mean return over the first {EARLY} episodes",
            xlabel="tasks in the store",
            ylabel="return (higher is better)",
            logx=True,
        ),
        plots.lines(
            out / "episodes_to_90.png",
            list(checkpoints),
            {
                r: ([x["episodes_to_90_mean"] for x in v], [x["episodes_to_90_sd"] for x in v])
                for r, v in by_rule.items()
            },
            title=f"held-out noise mazes: episodes to {THRESHOLD:.0%} of optimal return",
            xlabel="tasks in the store",
            ylabel="episodes (lower is better)",
            logx=True,
        ),
        plots.curves(
            out / "curves.png",
            series,
            title="eps-QPAP on held-out mazes, empty vs full store",
            ylim_bottom=-1000,
        ),
    ]
    return Report(table(rows, COLUMNS), files)


EXPERIMENT = Experiment(NAME, "new-task cost as the store accumulates 0, 1, 2, 4, 8, 16 tasks", run)
