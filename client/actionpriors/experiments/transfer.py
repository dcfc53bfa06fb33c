"""`transfer`: does a prior from earlier tasks help a new one, on environments this project
did not write, under every prior use?

Each world trains one domain on the optimal Q-functions of its training tasks (FrozenLake
maps, MiniGrid layouts, noise mazes), then learns held-out tasks (maps or layouts no
training task had) with Q-learning and with the prior under each ``prior_use``. Runs are
paired: every learner gets the same tasks and run seeds. Measures are about success, the
one thing every world shares: early success (the mean over the first ``early`` episodes),
episodes until the trailing-20 success rate reaches 90% (the budget when it never does:
then ``reached`` < 1), and, against Q-learning per task, the difference in early success
with its standard error and the ratio of episodes to 90% with a paired bootstrap interval.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, Self

import numpy as np

from actionpriors.adapters.frozen_lake import frozen_lake, lake_encoder
from actionpriors.adapters.toy_text import TaxiTargetEncoder, taxi, taxi_pairs
from actionpriors.client.domains import ensure_domain
from actionpriors.encoders import Encoder, Occupancy8Encoder
from actionpriors.envs.mazes import LatticeMaze, NoiseMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import LEARNER, Context, Method, RunSizes, progress
from actionpriors.experiments.results import table
from actionpriors.experiments.stats import paired_difference, ratio_interval
from actionpriors.experiments.workers import run_all
from actionpriors.learner import QLearner
from actionpriors.prior_use import PRIOR_USES, PriorUse
from actionpriors.priors import TablePrior, UniformPrior
from actionpriors.task_contributions import contribute
from actionpriors.tasks import Task, optimal_q

NAME = "transfer"
TRAILING = 20
TARGET = 0.9


@dataclass(frozen=True)
class World:
    """One row of the table: how to make a task from a seed and its encoder, and the sizes."""

    name: str
    make: Callable[[int], Task]
    encoder: Callable[[Task], Encoder]
    train: int
    tasks: int
    episodes: int
    #: Stochastic worlds step the Gymnasium env (``learn``); the rest run on the model.
    stochastic: bool = False
    #: A world with few tasks: its seeds are ``range(pool)``, training and held-out apart.
    pool: int | None = None
    #: The world's name under its bars.
    label: str = ""


def _lake8(seed: int) -> Task:
    return frozen_lake(size=8, map_seed=seed)


def _lake4_slippery(seed: int) -> Task:
    return frozen_lake(size=4, map_seed=seed, is_slippery=True)


def _open_noise_32(seed: int) -> Task:
    return NoiseMaze(maze_seed=seed, task_seed=seed + 1, extra_actions=28)


def _lattice(seed: int) -> Task:
    return LatticeMaze(task_seed=seed)


def _lake4(task: Task) -> Encoder:
    return lake_encoder(task)  # type: ignore[arg-type]


def _occ8(task: Task) -> Encoder:
    return Occupancy8Encoder()


def _taxi(seed: int) -> Task:
    return taxi(*taxi_pairs()[seed])


def _taxi_target(task: Task) -> Encoder:
    return TaxiTargetEncoder()


def _minigrid_task(env_id: str, seed: int) -> Task:
    from actionpriors.adapters.minigrid import minigrid_task

    return minigrid_task(env_id, seed=seed)


def _ego_view(task: Task) -> Encoder:
    from actionpriors.adapters.minigrid import EgoViewEncoder

    return EgoViewEncoder(3)


def worlds(quick: bool) -> list[World]:
    """Every world, at full size or (``quick``) a seconds-long one."""
    crossing = partial(_minigrid_task, "MiniGrid-SimpleCrossingS9N2-v0")
    doorkey = partial(_minigrid_task, "MiniGrid-DoorKey-6x6-v0")
    full = [
        World("FrozenLake 8x8", _lake8, _lake4, 30, 10, 1000, label="lake 8x8"),
        World("FrozenLake 4x4 slippery", _lake4_slippery, _lake4, 30, 10, 600, True, label="lake slippery"),
        World("MiniGrid Crossing S9N2", crossing, _ego_view, 30, 20, 300, label="Crossing"),
        World("MiniGrid DoorKey 6x6", doorkey, _ego_view, 30, 10, 400, label="DoorKey"),
        World("Taxi, new pairs", _taxi, _taxi_target, 8, 4, 300, pool=len(taxi_pairs()), label="Taxi"),
        World("open noise, 32 actions", _open_noise_32, _occ8, 10, 10, 300, label="noise, 32 A"),
        World("lattice", _lattice, _occ8, 10, 10, 200, label="lattice"),
    ]
    if not quick:
        return full
    return [replace(w, train=min(w.train, 2), tasks=2, episodes=40) for w in full]


@dataclass(frozen=True)
class Sizes(RunSizes):
    """Runs per held-out task, the early window, worker processes; worlds set the rest."""

    repeats: int = 3
    early: int = 100
    workers: int = 2

    @classmethod
    def quick(cls) -> Self:
        return cls(repeats=1, early=20, workers=1)


@dataclass(frozen=True)
class Job:
    """Every run of one learner on one world's held-out tasks (picklable, for a worker)."""

    world: World
    use: PriorUse | None  # None: Q-learning
    prior: TablePrior | None
    task_seeds: list[int]
    run_seeds: list[list[int]]


def _run_job(job: Job) -> np.ndarray:
    """[task, repeat, episode] success of the job's learner."""
    world = job.world
    config = replace(LEARNER, prior_use=job.use or "explore")
    out = np.zeros((len(job.task_seeds), len(job.run_seeds[0]), world.episodes), dtype=bool)
    for t, task_seed in enumerate(job.task_seeds):
        task = world.make(task_seed)
        n_actions = len(task.action_names)
        for r, seed in enumerate(job.run_seeds[t]):
            prior = job.prior if job.prior is not None else UniformPrior(n_actions)
            agent = QLearner(n_actions, prior, world.encoder(task), config, np.random.default_rng(seed))
            learn = agent.learn if world.stochastic else agent.learn_tabular
            out[t, r] = learn(task, world.episodes, seed=seed).success
    return out


def _train(ctx: Context, world: World, seeds: Sequence[int]) -> TablePrior:
    """The world's domain, trained on the optimal Q-functions of the tasks of ``seeds``."""
    domain = ctx.domain(NAME, world.name.lower().replace(" ", "-").replace(",", ""))
    first = world.make(seeds[0])
    encoder = world.encoder(first)
    if not ctx.replaying:
        actions = first.action_names
        # No pseudocount unless the run gives one: the store's default, as a user gets it.
        pseudocount = ctx.pseudocount_per_action
        ensure_domain(ctx.client, domain, actions, pseudocount=pseudocount, encoder=encoder.name)
        with progress(len(seeds), f"train {world.name}") as bar:
            for i, seed in enumerate(seeds):
                task = first if i == 0 else world.make(seed)
                tags = {"task": str(i), "run": ctx.run_id}
                q = optimal_q(task, LEARNER.gamma)
                contribute(ctx.client, domain, task, world.encoder(task), q, label=f"train {i}", tags=tags)
                bar.update()
    return ctx.remote_prior(Method(world.name, encoder, domain)).table


def episodes_to_target(success: np.ndarray, budget: int) -> int | None:
    """The first episode (1-based) whose trailing-20 success rate is >= 90%; None if never."""
    sums = np.concatenate([[0], np.cumsum(success)])
    end = np.arange(1, len(success) + 1)
    begin = np.maximum(0, end - TRAILING)
    hits = np.flatnonzero((sums[end] - sums[begin]) >= TARGET * TRAILING)
    return int(hits[0]) + 1 if hits.size else None


def success_measures(success: np.ndarray, early: int) -> dict[str, np.ndarray]:
    """Per held-out task (repeats averaged): early success, episodes to 90%, reached share."""
    budget = success.shape[2]
    hits = [[episodes_to_target(run, budget) for run in task] for task in success]
    return {
        "early": success[:, :, :early].mean(axis=(1, 2)),
        "to_90": np.array([[budget if h is None else h for h in task] for task in hits], float).mean(axis=1),
        "reached": np.array([np.mean([h is not None for h in task]) for task in hits]),
    }


def paired_success(
    m: dict[str, np.ndarray], base: dict[str, np.ndarray], rng: np.random.Generator
) -> dict[str, float]:
    """A learner's success columns, paired against the baseline's on the same held-out tasks."""
    gain, gain_se = paired_difference(m["early"], base["early"])
    low, high = ratio_interval(m["to_90"], base["to_90"], rng)
    return {
        "early_success": float(m["early"].mean()),
        "early_success_sd": float(m["early"].std()),
        "to_90": float(m["to_90"].mean()),
        "to_90_sd": float(m["to_90"].std()),
        "reached": float(m["reached"].mean()),
        "early_gain": gain,
        "early_gain_se": gain_se,
        "to_90_ratio": float(m["to_90"].mean() / base["to_90"].mean()),
        "to_90_ratio_low": low,
        "to_90_ratio_high": high,
    }


def _seeds(ctx: Context, world: World) -> tuple[list[int], list[int]]:
    """The world's training and held-out task seeds: fresh ones, or apart from its pool."""
    if world.pool is None:
        return ctx.seeds(world.train), ctx.seeds(world.tasks)
    order = ctx.rng.permutation(world.pool).tolist()
    return order[: world.train], order[world.train : world.train + world.tasks]


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Sizes)
    jobs: list[Job] = []
    for world in worlds(ctx.quick):
        train_seeds, task_seeds = _seeds(ctx, world)
        run_seeds = [ctx.seeds(sizes.repeats) for _ in task_seeds]
        prior = _train(ctx, world, train_seeds)
        jobs.append(Job(world, None, None, task_seeds, run_seeds))
        jobs += [Job(world, use, prior, task_seeds, run_seeds) for use in PRIOR_USES]
    results = run_all(_run_job, jobs, sizes.workers, "learners")
    rows = _rows(ctx, jobs, results, sizes.early)
    files = ctx.write_results(NAME, rows, early=sizes.early)
    files += _plots(ctx, rows)
    columns = ("world", "method", "early_success", "to_90", "reached", "early_gain", "to_90_ratio")
    return Report(table(rows, columns), files)


def _rows(ctx: Context, jobs: list[Job], results: list[np.ndarray], early: int) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    baseline: dict[str, dict[str, np.ndarray]] = {}
    for job, success in zip(jobs, results, strict=True):
        m = success_measures(success, early)
        if job.use is None:
            baseline[job.world.name] = m
        rows.append(
            {
                "world": job.world.name,
                "label": job.world.label,
                "method": "Q-learning" if job.use is None else job.use,
                **paired_success(m, baseline[job.world.name], ctx.rng),
                "episodes": job.world.episodes,
                "train_tasks": job.world.train,
                "held_out_tasks": job.world.tasks,
            }
        )
    return rows


def _plots(ctx: Context, rows: list[dict[str, Any]]) -> list[Any]:
    methods = [str(r["method"]) for r in rows]
    groups = [str(r["label"]) for r in rows]
    quick = " (quick run)" if ctx.quick else ""
    charts = (
        (
            "early_success",
            f"early success on held-out tasks, by prior use{quick}",
            "mean success, first episodes",
        ),
        ("to_90", f"episodes to 90% success (trailing 20), by prior use{quick}", "episodes"),
    )
    return [
        plots.bars(
            ctx.out / ("episodes_to_90.png" if column == "to_90" else f"{column}.png"),
            methods,
            [r[column] for r in rows],
            [r[f"{column}_sd"] for r in rows],
            groups=groups,
            reached=[r["reached"] for r in rows] if column == "to_90" else None,
            title=title,
            ylabel=f"{ylabel} (sd across tasks)",
        )
        for column, title, ylabel in charts
    ]


EXPERIMENT = Experiment(
    NAME,
    "Every prior use on FrozenLake, MiniGrid and the project's worlds, held-out layouts",
    run,
    frozenset({"--pseudocount-per-action"}),
    extras=("minigrid",),
)
