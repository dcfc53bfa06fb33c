"""`claims`: the paper's three claims, under each way a learner can use its prior.

1. eps-QSAP "immediately receives positive return" on the lattice;
2. priors accelerate convergence on noise mazes (both noise worlds, new layouts);
3. the benefit grows with the number of actions (4 to 32, in both noise worlds).

Every cell runs Q-learning and, for each prior use of ``QLearnerConfig.prior_use``, eps-QSAP
and eps-QPAP (the action-scaling cells: eps-QPAP only, plus the per-action pseudocount to
compare with the total one). Runs are paired: every learner of a cell gets the same tasks
and run seeds. Differences are against Q-learning, per task, with their standard error
across tasks; the ratio of episodes to 90% gets a paired bootstrap interval. The cost of a
mode is how often it cut a start cell off from the goal (a task where some start cell has
no path through the actions the prior keeps) and the share of start cells whose every
optimal action it excluded (prune) or started pessimistic (optimism).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Self

import numpy as np

from actionpriors.client.domains import ensure_domain
from actionpriors.encoders import Encoder, Occupancy8Encoder, StateEncoder
from actionpriors.envs.grid import GridWorld
from actionpriors.envs.mazes import LatticeMaze, LatticeNoiseMaze, NoiseMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import (
    EARLY,
    LEARNER,
    PSEUDOCOUNT_TOTAL,
    WINDOW,
    Context,
    Method,
    RunSizes,
    optimal_return,
    tasks_to_threshold,
)
from actionpriors.experiments.results import table, write_rows
from actionpriors.experiments.stats import paired_difference, ratio_interval
from actionpriors.experiments.workers import run_all
from actionpriors.learner import QLearner
from actionpriors.prior_use import PRIOR_USES, SHAPING_USES, PriorUse
from actionpriors.priors import ActionPrior, TablePrior, UniformPrior, pseudocount_from_total
from actionpriors.reachability import reachability
from actionpriors.solver import policy_return
from actionpriors.task_contributions import contribute
from actionpriors.tasks import optimal_q

NAME = "claims"
WORLDS = {"lattice": LatticeMaze, "open noise": NoiseMaze, "lattice noise": LatticeNoiseMaze}


@dataclass(frozen=True)
class Sizes(RunSizes):
    """How big a run is."""

    train: int = 10  # training tasks per domain
    tasks: int = 10  # held-out tasks per cell and seed
    repeats: int = 3  # runs per held-out task
    seeds: int = 2  # independent replications (new tasks, new priors)
    episodes: int = 300
    extras: tuple[int, ...] = (0, 4, 12, 28)  # no-ops added: 4, 8, 16, 32 actions
    workers: int = 2

    @classmethod
    def quick(cls) -> Self:
        return cls(train=2, tasks=2, repeats=1, seeds=1, episodes=30, extras=(0, 4), workers=1)


#: The per-action pseudocount the earlier experiments used, measured against the total.
PER_ACTION = 1.0
#: Each cell's domains by their key: the perception prior (pseudocount 1 in total, or
#: 1 per action in the scaling cells) and the state prior.
DOMAIN_ENCODERS: dict[str, Encoder] = {
    "occ8": Occupancy8Encoder(),
    "occ8-per-action": Occupancy8Encoder(),
    "state": StateEncoder(),
}


@dataclass(frozen=True)
class Learner:
    """One learner of a cell: its label, prior (None: uniform), encoder and prior use."""

    label: str
    domain: str | None
    encoder: Encoder
    prior_use: PriorUse = "explore"


@dataclass(frozen=True)
class Job:
    """Every run of one learner in one cell: picklable, so a worker process can take it."""

    learner: Learner
    prior: TablePrior | None
    tasks: list[GridWorld]
    seeds: list[list[int]]
    episodes: int


def _run_job(job: Job) -> tuple[np.ndarray, np.ndarray]:
    """[task, repeat, episode] returns and [task, repeat] greedy returns from all start cells."""
    n_actions = len(job.tasks[0].action_names)
    prior: ActionPrior = job.prior if job.prior is not None else UniformPrior(n_actions)
    config = replace(LEARNER, prior_use=job.learner.prior_use)
    returns = np.empty((len(job.tasks), len(job.seeds[0]), job.episodes))
    greedy = np.empty(returns.shape[:2])
    for t, task in enumerate(job.tasks):
        model = task.tabular_model()
        for r, seed in enumerate(job.seeds[t]):
            agent = QLearner(n_actions, prior, job.learner.encoder, config, np.random.default_rng(seed))
            returns[t, r] = agent.learn_tabular(task, job.episodes, seed=seed).returns
            q = agent.to_q_table(len(model.terminal))
            values = policy_return(*model, np.argmax(q, axis=1), task.max_episode_steps)
            greedy[t, r] = values[task.start_cells].mean()
    return returns, greedy


def _costs(
    prior: TablePrior, encoder: Encoder, tasks: Sequence[GridWorld], use: PriorUse
) -> dict[str, float]:
    """What a mode takes away: tasks with a start cell cut off from the goal (prune), and the
    share of start cells whose every optimal action is excluded or starts lower."""
    if use not in SHAPING_USES:
        return {"cut_off_tasks": 0.0, "optimal_excluded": 0.0}
    found = [reachability(t, prior, encoder, support=LEARNER.support, gamma=LEARNER.gamma) for t in tasks]
    return {
        "cut_off_tasks": float(np.mean([use == "prune" and bool(r.cut_off) for r in found])),
        "optimal_excluded": float(np.mean([r.optimal_unsupported for r in found])),
    }


def _learners(domains: dict[str, str], scaling: bool) -> list[Learner]:
    out = [Learner("Q-learning", None, StateEncoder())]
    kinds: list[tuple[str, str, Encoder]] = [("eps-QPAP", "occ8", Occupancy8Encoder())]
    if not scaling:
        kinds.insert(0, ("eps-QSAP", "state", StateEncoder()))
    for method, key, encoder in kinds:
        out += [Learner(f"{method} {use}", domains[key], encoder, use) for use in PRIOR_USES]
    if scaling:
        out += [
            Learner(f"eps-QPAP {use}, alpha0 1/action", domains["occ8-per-action"], Occupancy8Encoder(), use)
            for use in ("explore", "optimism")
        ]
    return out


def _train(ctx: Context, cell: str, tasks: list[GridWorld], scaling: bool) -> dict[str, str]:
    """The cell's domains, trained on ``tasks``' optimal Q-functions; returns their names.
    Their pseudocounts are the ones the claims compare. A replay trains nothing: the
    recorded run's domains are in the store."""
    total = pseudocount_from_total(PSEUDOCOUNT_TOTAL, len(tasks[0].action_names))
    specs = [("occ8", total), ("occ8-per-action", PER_ACTION) if scaling else ("state", total)]
    names = {}
    for key, pseudocount in specs:
        name = names[key] = ctx.domain(NAME, cell.replace(" ", "-"), key)
        encoder = DOMAIN_ENCODERS[key]
        if ctx.replaying:
            continue
        ensure_domain(ctx.client, name, tasks[0].action_names, pseudocount=pseudocount, encoder=encoder.name)
        for i, task in enumerate(tasks):
            q, tags = optimal_q(task, LEARNER.gamma), {"task": str(i), "run": ctx.run_id}
            contribute(ctx.client, name, task, encoder, q, label=f"train {i}", tags=tags)
    return names


def _tasks(ctx: Context, world: str, n: int, extra: int) -> list[GridWorld]:
    maker = WORLDS[world]
    if maker is LatticeMaze:
        return [LatticeMaze(task_seed=g, extra_actions=extra) for g in ctx.seeds(n)]
    return [
        maker(maze_seed=m, task_seed=g, extra_actions=extra)
        for m, g in zip(ctx.seeds(n), ctx.seeds(n), strict=True)
    ]


def _cells(sizes: Sizes) -> list[tuple[str, str, int]]:
    """(claim, world, extra actions) of every cell."""
    cells = [("immediate return", "lattice", 0)]
    cells += [("convergence", world, 0) for world in ("open noise", "lattice noise")]
    cells += [
        ("action scaling", world, extra)
        for world in ("open noise", "lattice noise")
        for extra in sizes.extras
        if extra
    ]
    return cells


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Sizes)
    cells = _cells(sizes)
    jobs: list[tuple[tuple[str, str, int, int], Learner, Job, list[float], dict[str, float]]] = []
    for replication in range(sizes.seeds):
        for claim, world, extra in cells:
            scaling = claim == "action scaling"
            train_tasks = _tasks(ctx, world, sizes.train, extra)
            test_tasks = _tasks(ctx, world, sizes.tasks, extra)
            seeds = [ctx.seeds(sizes.repeats) for _ in test_tasks]
            cell = f"{world} a{4 + extra} r{replication}"
            domains = _train(ctx, cell, train_tasks, scaling)
            priors = {d: ctx.remote_prior(Method(k, DOMAIN_ENCODERS[k], d)).table for k, d in domains.items()}
            optimal = [optimal_return(task) for task in test_tasks]
            for learner in _learners(domains, scaling):
                prior = priors[learner.domain] if learner.domain else None
                costs = (
                    _costs(prior, learner.encoder, test_tasks, learner.prior_use)
                    if prior
                    else {"cut_off_tasks": 0.0, "optimal_excluded": 0.0}
                )
                job = Job(learner, prior, test_tasks, seeds, sizes.episodes)
                jobs.append(((claim, world, 4 + extra, replication), learner, job, optimal, costs))
    results = run_all(_run_job, [j[2] for j in jobs], sizes.workers, "claims")
    return _report(ctx, sizes, jobs, results)


def _per_task(returns: np.ndarray, greedy: np.ndarray, optimal: Sequence[float]) -> dict[str, np.ndarray]:
    to_90, reached = tasks_to_threshold(returns, optimal)
    return {
        "early_return": returns[:, :, :EARLY].mean(axis=(1, 2)),
        "episodes_to_90": to_90,
        "reached": reached,
        "final_return": returns[:, :, -WINDOW:].mean(axis=(1, 2)),
        "greedy_return": greedy.mean(axis=1),
    }


def _report(
    ctx: Context, sizes: Sizes, jobs: list[Any], results: list[tuple[np.ndarray, np.ndarray]]
) -> Report:
    # Pool the replications: per cell and learner, per-task measures over every seed's tasks.
    pooled: dict[tuple[str, str, int, str], dict[str, list[np.ndarray]]] = {}
    costs: dict[tuple[str, str, int, str], list[dict[str, float]]] = {}
    curves: dict[tuple[str, str, int, str], list[np.ndarray]] = {}
    for (key, learner, _, optimal, cost), (returns, greedy) in zip(jobs, results, strict=True):
        claim, world, n_actions, _ = key
        cell = (claim, world, n_actions, learner.label)
        for name, values in _per_task(returns, greedy, optimal).items():
            pooled.setdefault(cell, {}).setdefault(name, []).append(values)
        costs.setdefault(cell, []).append(cost)
        curves.setdefault(cell, []).append(returns.mean(axis=1))
    rng = np.random.default_rng(ctx.seed)
    rows: list[dict[str, Any]] = []
    for cell, measures in pooled.items():
        claim, world, n_actions, label = cell
        m = {name: np.concatenate(v) for name, v in measures.items()}
        base = {
            name: np.concatenate(v) for name, v in pooled[(claim, world, n_actions, "Q-learning")].items()
        }
        early_d, early_se = paired_difference(m["early_return"], base["early_return"])
        to90_d, to90_se = paired_difference(m["episodes_to_90"], base["episodes_to_90"])
        low, high = ratio_interval(m["episodes_to_90"], base["episodes_to_90"], rng)
        rows.append(
            {
                "claim": claim,
                "world": world,
                "actions": n_actions,
                "method": label,
                "tasks": len(m["early_return"]),
                "early_return_mean": float(m["early_return"].mean()),
                "early_return_sd": float(m["early_return"].std()),
                "first10_return_mean": float(np.concatenate(curves[cell])[:, :10].mean()),
                "early_gain": early_d,
                "early_gain_se": early_se,
                "episodes_to_90_mean": float(m["episodes_to_90"].mean()),
                "episodes_to_90_sd": float(m["episodes_to_90"].std()),
                "episodes_to_90_diff": to90_d,
                "episodes_to_90_diff_se": to90_se,
                "ratio_to_90": float(m["episodes_to_90"].mean() / base["episodes_to_90"].mean()),
                "ratio_low": low,
                "ratio_high": high,
                "reached": float(m["reached"].mean()),
                "final_return_mean": float(m["final_return"].mean()),
                "greedy_return_mean": float(m["greedy_return"].mean()),
                "greedy_return_sd": float(m["greedy_return"].std()),
                "cut_off_tasks": float(np.mean([c["cut_off_tasks"] for c in costs[cell]])),
                "optimal_excluded": float(np.mean([c["optimal_excluded"] for c in costs[cell]])),
            }
        )
    series = {
        f"{label} ({world}, {n} actions)": v for (_, world, n, label), v in _series_by_cell(curves).items()
    }
    out = ctx.out
    files = [
        *ctx.write_results(NAME, rows, series, pseudocount_total=PSEUDOCOUNT_TOTAL, support=LEARNER.support),
        write_rows(out / "scaling.csv", [r for r in rows if r["world"] != "lattice"]),
    ]
    by_cell = _series_by_cell(curves)
    for claim, world in sorted({(r["claim"], r["world"]) for r in rows if r["actions"] == 4}):
        picked = {
            label: curve
            for (c, w, n, label), curve in by_cell.items()
            if (c, w, n) == (claim, world, 4) and ("QPAP" in label or label == "Q-learning")
        }
        files.append(
            plots.curves(
                out / f"curves_{world.replace(' ', '_')}.png",
                picked,
                title=f"{claim}, {world}: Q-learning and eps-QPAP by prior use",
                ylim_bottom=-1200,
                note=plots.run_note(ctx),
            )
        )
    files.append(_ratio_plot(out, rows, plots.run_note(ctx)))
    columns = (
        "world",
        "actions",
        "method",
        "first10_return_mean",
        "early_return_mean",
        "early_gain",
        "early_gain_se",
        "episodes_to_90_mean",
        "ratio_to_90",
        "ratio_low",
        "ratio_high",
        "reached",
        "greedy_return_mean",
        "cut_off_tasks",
        "optimal_excluded",
    )
    return Report(table(sorted(rows, key=lambda r: (r["world"], r["actions"])), columns), files)


def _series_by_cell(curves: dict[Any, list[np.ndarray]]) -> dict[Any, tuple[np.ndarray, np.ndarray]]:
    """Mean and sd across tasks (every replication's) of the per-task mean curve."""
    return {k: (np.concatenate(v).mean(axis=0), np.concatenate(v).std(axis=0)) for k, v in curves.items()}


def _ratio_plot(out: Path, rows: list[dict[str, Any]], note: str) -> Path:
    """Episodes-to-90% ratio (eps-QPAP / Q-learning) against |A|: one line per mode and world,
    with error bars of half the 95% paired bootstrap interval."""
    picked = [r for r in rows if r["world"] != "lattice" and r["method"].startswith("eps-QPAP")]
    actions = sorted({r["actions"] for r in picked})
    lines: dict[str, tuple[list[float], list[float]]] = {}
    for row in sorted(picked, key=lambda r: r["actions"]):
        ys, errs = lines.setdefault(f"{row['method']} ({row['world']})", ([], []))
        ys.append(row["ratio_to_90"])
        errs.append((row["ratio_high"] - row["ratio_low"]) / 2)
    complete = {name: line for name, line in lines.items() if len(line[0]) == len(actions)}
    return plots.lines(
        out / "ratio_to_90.png",
        actions,
        complete,
        title="episodes to 90%: eps-QPAP / Q-learning (95% paired bootstrap)",
        xlabel="actions",
        ylabel="ratio (below 1: the prior helps)",
        error="half the 95% paired bootstrap interval",
        note=note,
    )


#: Every prior use and both pseudocounts are what it compares, so it takes neither option.
EXPERIMENT = Experiment(
    NAME, "the paper's three claims under each prior use, with paired statistics", run, frozenset()
)
