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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import numpy as np

from actionpriors.client.domains import ensure_domain
from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.mazes import NoiseMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import (
    EARLY,
    SUMMARY_COLUMNS,
    Context,
    RunSizes,
    curve_stats,
    learn,
    optimal_return,
    qpap,
    summarise,
)
from actionpriors.experiments.results import table
from actionpriors.lifelong_loop import LifelongConfig, Source, run_lifelong
from actionpriors.remote import RemotePrior
from actionpriors.task_contributions import Form
from actionpriors.tasks import Task

NAME = "lifelong"
RULES: dict[str, tuple[Source, Form]] = {
    "optimal Q": ("optimal", "q_function"),
    "learned Q": ("learned", "q_function"),
    "learned trajectories": ("learned", "trajectories"),
}
COLUMNS = ("rule", "tasks_in_store", "version", *SUMMARY_COLUMNS)


def learn_sequence(
    ctx: Context,
    rule: str,
    domain: str,
    sequence: Sequence[Task],
    episodes: int,
    description: str | None = None,
) -> tuple[list[dict[str, Any]], list[int]]:
    """The whole sequence through the lifelong loop into ``domain`` (made if missing, with
    ``description``), contributing by ``rule`` (one of `RULES`); returns each task's record
    and the domain's version after 0, 1, ... tasks. A replay learns nothing (its versions
    are pinned)."""
    if ctx.replaying:
        return [], []
    source, form = RULES[rule]
    actions = sequence[0].action_names
    ensure_domain(
        ctx.client,
        domain,
        actions,
        pseudocount=ctx.pseudocount(actions),
        description=description or f"lifelong, {rule}",
    )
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


@dataclass(frozen=True)
class Sizes(RunSizes):
    """Store sizes the prior is frozen at (the last is the sequence's length), held-out
    mazes, runs per held-out maze, episodes per held-out run and per sequence task."""

    checkpoints: tuple[int, ...] = (0, 1, 2, 4, 8, 16)
    tasks: int = 8
    repeats: int = 2
    episodes: int = 300
    task_episodes: int = 200

    @classmethod
    def quick(cls) -> Self:
        return cls(checkpoints=(0, 1, 2), tasks=2, repeats=1, episodes=60, task_episodes=40)


@dataclass
class Evaluation:
    """What the held-out runs gave: one summary row per rule and checkpoint, the curves
    of the first and last checkpoint, each rule's sequence records and domain."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    series: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    sequence: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    domains: dict[str, str] = field(default_factory=dict)


def mazes(ctx: Context, n: int) -> list[NoiseMaze]:
    """``n`` open noise mazes, each with its own layout and goal from the run's seeds."""
    return [NoiseMaze(maze_seed=m, task_seed=g) for m, g in zip(ctx.seeds(n), ctx.seeds(n), strict=True)]


def _evaluate(ctx: Context, sizes: Sizes) -> Evaluation:
    """Each rule's sequence through the loop, then the held-out mazes at each checkpoint."""
    sequence = mazes(ctx, sizes.checkpoints[-1])
    test_tasks = mazes(ctx, sizes.tasks)
    optimal = [optimal_return(env) for env in test_tasks]
    run_seeds = [ctx.seeds(sizes.repeats) for _ in test_tasks]
    done = Evaluation()
    for rule, (source, form) in RULES.items():
        domain = ctx.domain(NAME, source, form)
        done.domains[rule] = domain
        done.sequence[rule], after = learn_sequence(ctx, rule, domain, sequence, sizes.task_episodes)
        for k in sizes.checkpoints:
            # The store's prior as it was after k tasks: as_of pins it, nothing is rebuilt.
            method = dataclasses.replace(qpap(domain), as_of=after[k] if after else None)
            returns = learn(ctx, method, test_tasks, sizes.episodes, run_seeds, ctx.learner)
            version = ctx.served[-1]["version"]
            done.rows.append(summarise(rule, returns, optimal, tasks_in_store=k, version=version))
            if k in (sizes.checkpoints[0], sizes.checkpoints[-1]):
                done.series[f"{rule}, {k} tasks"] = curve_stats(returns)
    return done


def _plots(ctx: Context, sizes: Sizes, done: Evaluation) -> list[Path]:
    """Each measure against the store's size, and the curves of the empty and full store."""
    by_rule = {rule: [r for r in done.rows if r["method"] == rule] for rule in RULES}
    files = plots.measure_lines(
        ctx.out,
        list(sizes.checkpoints),
        by_rule,
        title="held-out noise mazes",
        xlabel="tasks in the store",
        note=plots.run_note(ctx),
    )
    curves = plots.curves(
        ctx.out / "curves.png",
        _one_curve_per_store(done.series, sizes.checkpoints[0]),
        title="eps-QPAP on held-out mazes, empty vs full store",
        ylim_bottom=-1000,
        note=plots.run_note(ctx),
    )
    return [*files, curves]


def _one_curve_per_store(
    series: dict[str, tuple[np.ndarray, np.ndarray]], first: int
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The curves to draw: the rules' curves at the first checkpoint are one curve when they
    are the same (an empty store is the same prior under every rule), drawn and listed once."""
    at_first = {name: curve for name, curve in series.items() if name.endswith(f", {first} tasks")}
    curves = list(at_first.values())
    same = all(np.array_equal(c[0], curves[0][0]) and np.array_equal(c[1], curves[0][1]) for c in curves)
    if len(curves) < 2 or not same:
        return series
    return {f"every rule, {first} tasks": curves[0]} | {n: c for n, c in series.items() if n not in at_first}


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Sizes)
    done = _evaluate(ctx, sizes)
    pictures = _plots(ctx, sizes, done)
    for row in done.rows:
        row["rule"] = row.pop("method")
    written = ctx.write_results(NAME, done.rows, done.series, domains=done.domains, sequence=done.sequence)
    return Report(table(done.rows, COLUMNS), [*written, *pictures])


EXPERIMENT = Experiment(NAME, "new-task cost as the store accumulates 0, 1, 2, 4, 8, 16 tasks", run)
