"""`backoff`: does a richer observation transfer as well as a smaller one when the prior backs
off over its features?

Two worlds, each with a small and a richer structured encoder: MiniGrid Crossing S9N2 with the
3x3 and 5x5 ego views, and the open noise worlds with occ8 and the 5x5 occupancy around the
agent (`Occupancy24Encoder`). Each (world, encoder) trains one domain on the optimal
Q-functions of its training tasks; held-out tasks are then learned under the run's prior use
by Q-learning and, per encoder, with the store's prior as it is and with `backoff=True` (a
key read against the keys that agree on its most important features, a sparse key's counts
blended with theirs, an unseen key answered by them). Runs are paired:
every learner of a world gets the same tasks and run seeds. Measures as in `transfer`: early
success, episodes to 90% success (trailing 20), and per task the paired differences in early
success against Q-learning, against the same encoder without back-off, and against the small
encoder without back-off (the claim: with back-off the richer view is at least as good).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, ClassVar

import numpy as np

from actionpriors.client.domains import ensure_domain
from actionpriors.encoders import Encoder, Occupancy8Encoder
from actionpriors.envs.mazes import NoiseMaze
from actionpriors.experiments import plots, transfer
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import LEARNER, PRIOR_USE, Context, Method, progress
from actionpriors.experiments.results import table
from actionpriors.experiments.stats import paired_difference
from actionpriors.experiments.transfer import paired_success, success_measures
from actionpriors.experiments.workers import run_all
from actionpriors.features import FeatureLayout
from actionpriors.learner import QLearner
from actionpriors.priors import TablePrior, UniformPrior
from actionpriors.remote import RemotePrior
from actionpriors.task_contributions import contribute
from actionpriors.tasks import Task, optimal_q

NAME = "backoff"
CROSSING = "MiniGrid-SimpleCrossingS9N2-v0"


def _offset_name(dr: int, dc: int) -> str:
    """A cell's name by its offset from the agent: occ8's names on the inner ring (N, NE...)."""
    return ("N" * -dr if dr < 0 else "S" * dr) + ("W" * -dc if dc < 0 else "E" * dc)


class Occupancy24Encoder(Encoder):
    """The occupancy of the 5x5 cells around the agent (its own left out; outside the grid is
    blocked), row by row from the top-left: occ8's wider twin. It reads the layout it is made
    with, so it is made per task (``occupancy24``)."""

    name = "occ24.v1"
    OFFSETS: ClassVar[list[tuple[int, int]]] = [
        (dr, dc) for dr in range(-2, 3) for dc in range(-2, 3) if (dr, dc) != (0, 0)
    ]
    features = FeatureLayout.of([(_offset_name(dr, dc), "01") for dr, dc in OFFSETS], "")

    def __init__(self, blocked: np.ndarray) -> None:
        padded = np.pad(np.asarray(blocked, dtype=bool), 2, constant_values=True)
        height, width = np.shape(blocked)
        self._keys = [
            f"{self.name}:"
            + "".join("1" if padded[r + 2 + dr, c + 2 + dc] else "0" for dr, dc in self.OFFSETS)
            for r in range(height)
            for c in range(width)
        ]

    def key(self, obs: Any) -> str:
        return self._keys[int(obs["cell"])]

    def keys(self, batch: Mapping[str, Any] | Iterable[Any]) -> list[str]:
        if isinstance(batch, Mapping):
            return [self._keys[c] for c in np.asarray(batch["cell"]).tolist()]
        return super().keys(batch)


def crossing_task(seed: int) -> Task:
    from actionpriors.adapters.minigrid import minigrid_task

    return minigrid_task(CROSSING, seed=seed)


def ego_view(size: int, task: Task | None = None) -> Encoder:
    from actionpriors.adapters.minigrid import EgoViewEncoder

    return EgoViewEncoder(size)


def noise_task(seed: int) -> Task:
    return NoiseMaze(maze_seed=seed, task_seed=seed + 1)


def occupancy8(task: Task) -> Encoder:
    return Occupancy8Encoder()


def occupancy24(task: Task) -> Encoder:
    return Occupancy24Encoder(task.blocked)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class World:
    """A world, its two encoders (the small one first, each made per task) and its sizes."""

    name: str
    make: Callable[[int], Task]
    views: tuple[tuple[str, Callable[[Task], Encoder]], ...]
    train: int
    tasks: int
    episodes: int


def worlds(quick: bool) -> list[World]:
    full = [
        World(
            "Crossing S9N2",
            crossing_task,
            (("3x3 view", partial(ego_view, 3)), ("5x5 view", partial(ego_view, 5))),
            30,
            12,
            300,
        ),
        World("open noise", noise_task, (("occ8", occupancy8), ("occ24", occupancy24)), 10, 12, 300),
    ]
    return full if not quick else [replace(w, train=2, tasks=2, episodes=40) for w in full]


@dataclass(frozen=True)
class Sizes(transfer.Sizes):
    """`transfer`'s, with an early window of 50 episodes (of 300)."""

    early: int = 50


@dataclass(frozen=True)
class Job:
    """Every run of one learner on one world's held-out tasks (picklable, for a worker)."""

    world: World
    view: int | None  # the encoder's index in `world.views`; None: Q-learning
    backoff: bool
    prior: TablePrior | None
    prior_use: str
    task_seeds: list[int]
    run_seeds: list[list[int]]


def _run_job(job: Job) -> tuple[np.ndarray, tuple[int, ...]]:
    """[task, repeat, episode] success of the job's learner, and its prior's coverage."""
    world = job.world
    out = np.zeros((len(job.task_seeds), len(job.run_seeds[0]), world.episodes), dtype=bool)
    for t, task_seed in enumerate(job.task_seeds):
        task = world.make(task_seed)
        n_actions = len(task.action_names)
        prior = job.prior if job.prior is not None else UniformPrior(n_actions)
        encoder = world.views[job.view or 0][1](task)
        config = replace(LEARNER, prior_use=job.prior_use if job.prior is not None else "explore")  # type: ignore[arg-type]
        for r, seed in enumerate(job.run_seeds[t]):
            agent = QLearner(n_actions, prior, encoder, config, np.random.default_rng(seed))
            out[t, r] = agent.learn_tabular(task, world.episodes, seed=seed).success
    coverage = tuple(job.prior.coverage()) if job.prior is not None else ()
    return out, coverage


def _train(ctx: Context, world: World, view: int, seeds: Sequence[int]) -> tuple[TablePrior, TablePrior]:
    """The (world, encoder) domain trained on the tasks of ``seeds``: its prior as served,
    and the same counts with back-off."""
    label, make_encoder = world.views[view]
    first = world.make(seeds[0])
    encoder = make_encoder(first)
    domain = ctx.domain(NAME, world.name.lower().replace(" ", "-"), encoder.name.split(".")[0])
    if not ctx.replaying:
        actions = first.action_names
        ensure_domain(
            ctx.client,
            domain,
            actions,
            pseudocount=ctx.pseudocount_per_action,
            encoder=encoder.name,
            features=encoder.features,
        )
        with progress(len(seeds), f"train {world.name}, {label}") as bar:
            for i, seed in enumerate(seeds):
                task = first if i == 0 else world.make(seed)
                tags = {"task": str(i), "run": ctx.run_id}
                q = optimal_q(task, LEARNER.gamma)
                contribute(ctx.client, domain, task, make_encoder(task), q, label=f"train {i}", tags=tags)
                bar.update()
    served = ctx.remote_prior(Method(f"{world.name}, {label}", encoder, domain))
    backed = RemotePrior(ctx.client, domain, as_of=served.pinned(), backoff=True)
    return served.table, backed.table


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Sizes)
    use = ctx.prior_use or PRIOR_USE
    jobs: list[Job] = []
    for world in worlds(ctx.quick):
        train_seeds, task_seeds = ctx.seeds(world.train), ctx.seeds(world.tasks)
        run_seeds = [ctx.seeds(sizes.repeats) for _ in task_seeds]
        jobs.append(Job(world, None, False, None, use, task_seeds, run_seeds))
        for view in range(len(world.views)):
            served, backed = _train(ctx, world, view, train_seeds)
            jobs.append(Job(world, view, False, served, use, task_seeds, run_seeds))
            jobs.append(Job(world, view, True, backed, use, task_seeds, run_seeds))
    results = run_all(_run_job, jobs, sizes.workers, "learners")
    rows = _rows(ctx, jobs, results, sizes.early)
    files = ctx.write_results(NAME, rows, early=sizes.early)
    files.append(_plot(ctx, rows))
    columns = (
        "world",
        "method",
        "early_success",
        "to_90",
        "reached",
        "exact",
        "backed_off",
        "early_gain",
        "backoff_gain",
        "vs_small",
    )
    return Report(table(rows, columns), files)


def _method(job: Job) -> str:
    if job.view is None:
        return "Q-learning"
    return job.world.views[job.view][0] + (" + back-off" if job.backoff else "")


def _rows(
    ctx: Context, jobs: list[Job], results: list[tuple[np.ndarray, tuple[int, ...]]], early: int
) -> list[dict[str, Any]]:
    """One row per learner; its paired differences in early success (per held-out task):
    against Q-learning, the same encoder without back-off, the small encoder without it."""
    measures = {
        (job.world.name, job.view, job.backoff): success_measures(r[0], early)
        for job, r in zip(jobs, results, strict=True)
    }
    rows: list[dict[str, Any]] = []
    for job, (_, coverage) in zip(jobs, results, strict=True):
        m = measures[(job.world.name, job.view, job.backoff)]
        base = measures[(job.world.name, None, False)]
        plain = measures.get((job.world.name, job.view, False), base)
        small = measures.get((job.world.name, 0, False), base)
        backoff_gain, backoff_se = paired_difference(m["early"], plain["early"])
        vs_small, vs_small_se = paired_difference(m["early"], small["early"])
        hits, misses, backed = coverage or (0, 0, 0)
        lookups = max(hits + misses + backed, 1)
        rows.append(
            {
                "world": job.world.name,
                "method": _method(job),
                **paired_success(m, base, ctx.rng),
                "exact": hits / lookups if coverage else float("nan"),
                "backed_off": backed / lookups if coverage else float("nan"),
                "backoff_gain": backoff_gain,
                "backoff_gain_se": backoff_se,
                "vs_small": vs_small,
                "vs_small_se": vs_small_se,
                "episodes": job.world.episodes,
                "train_tasks": job.world.train,
                "held_out_tasks": job.world.tasks,
            }
        )
    return rows


def _plot(ctx: Context, rows: list[dict[str, Any]]) -> Any:
    quick = " (quick run)" if ctx.quick else ""
    return plots.bars(
        ctx.out / "early_success.png",
        [str(r["method"]) for r in rows],
        [r["early_success"] for r in rows],
        [r["early_success_sd"] for r in rows],
        groups=[str(r["world"]) for r in rows],
        title=f"early success on held-out tasks, with and without back-off{quick}",
        ylabel="mean success, first episodes (sd across tasks)",
        note=plots.run_note(ctx),
    )


EXPERIMENT = Experiment(
    NAME,
    "Small and rich structured views, with and without back-off, on held-out layouts",
    run,
    extras=("minigrid",),
)
