"""`drift`: a lifelong store whose domain changes part-way, read with and without decay.

A sequence of open noise mazes goes through the lifelong loop, each task contributing its
optimal Q-function. After ``before`` tasks the moves turn a quarter clockwise (the action
named N now moves east, E south, S west, W north: a robot whose wiring changed), so the
moves the prior learned to prefer now walk into the walls they used to avoid. The sequence
goes on for the last checkpoint's number of turned tasks.

The ledger is the same for every reader, so each learner is one read of it (`as_of` the
checkpoint's version): without decay, with each of two half-lives, from an empty store
(alpha0 only) and from a new store started at the change (a second domain that only
received the turned tasks: what a user who noticed the change would do). Held-out mazes
are learned with each prior just before the change (plain moves: what decay costs while
nothing changes) and after 0, 1, 2, ... turned tasks (turned moves: how fast each
recovers). Runs are paired: every learner of a checkpoint gets the same tasks and run
seeds; differences are against no decay, per held-out task (pooled over the sequences),
with their standard error, and the ratio of episodes to 90% a paired bootstrap interval.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import gymnasium as gym
import numpy as np

from actionpriors.encoders import Encoder, Occupancy8Encoder
from actionpriors.envs.grid import MOVES, GridWorld
from actionpriors.envs.mazes import NoiseMaze
from actionpriors.experiments import plots
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.lifelong import learn_sequence, mazes
from actionpriors.experiments.protocol import (
    EARLY,
    SUMMARY_COLUMNS,
    Context,
    Method,
    RunSizes,
    curve_stats,
    learn,
    optimal_return,
    summarise,
    tasks_to_threshold,
)
from actionpriors.experiments.results import table
from actionpriors.experiments.stats import paired_difference, ratio_interval
from actionpriors.tabular import TabularModel
from actionpriors.tasks import Task, TaskEnv

NAME = "drift"
#: The change: where each named move goes afterwards (a quarter turn clockwise).
TURN = {"N": "E", "E": "S", "S": "W", "W": "N"}
RULE = "optimal Q"  # the lifelong rule: what a task contributes does not depend on its prior
NO_DECAY, EMPTY, NEW_STORE = "no decay", "empty store", "new store at the change"


class TurnedMoves:
    """A grid world task whose moves are turned by `TURN`: same maze, goal, starts and
    observation keys, same action names, but each action moves where another did."""

    def __init__(self, world: GridWorld) -> None:
        self.world = world
        self.turn = [MOVES.index(TURN[m]) for m in MOVES] + list(range(len(MOVES), len(world.action_names)))
        model = world.tabular_model()
        self._model = TabularModel(model.next_state[:, self.turn], model.reward[:, self.turn], model.terminal)
        self._env = TaskEnv(_TurnedActions(world, self.turn), self)

    @property
    def action_names(self) -> tuple[str, ...]:
        return self.world.action_names

    @property
    def start_states(self) -> list[int]:
        return self.world.start_states

    @property
    def env(self) -> gym.Env[Any, Any]:
        return self._env

    @property
    def live_states(self) -> list[int]:
        return self.world.live_states

    def state_of(self, obs: dict[str, Any], info: dict[str, Any]) -> int:
        return self.world.state_of(obs, info)

    def observation_keys(self, encoder: Encoder) -> list[str]:
        return self.world.observation_keys(encoder)

    def tabular_model(self) -> TabularModel:
        return self._model


class _TurnedActions(gym.ActionWrapper[Any, Any, Any]):
    """Steps the world with the action each turned action stands for."""

    def __init__(self, world: GridWorld, turn: list[int]) -> None:
        super().__init__(world)
        self.turn = turn

    def action(self, action: Any) -> int:
        return self.turn[int(action)]


@dataclass(frozen=True)
class Sizes(RunSizes):
    """Tasks before the change; checkpoints (turned tasks in the store; the last is how many
    the sequence has); the two half-lives, in versions; held-out mazes, runs per held-out
    maze, episodes per held-out run and per sequence task; independent sequences."""

    before: int = 16
    after: tuple[int, ...] = (0, 1, 2, 4, 8, 16)
    half_lives: tuple[int, ...] = (2, 8)
    tasks: int = 10
    repeats: int = 2
    episodes: int = 300
    task_episodes: int = 100
    sequences: int = 2

    @classmethod
    def quick(cls) -> Self:
        return cls(
            before=2,
            after=(0, 1, 2),
            half_lives=(1, 4),
            tasks=2,
            repeats=1,
            episodes=60,
            task_episodes=30,
            sequences=1,
        )


def _arms(sizes: Sizes) -> list[str]:
    return [NO_DECAY, *(_decayed(h) for h in sizes.half_lives), EMPTY, NEW_STORE]


def _decayed(half_life: int) -> str:
    return f"half-life {half_life}"


@dataclass
class Lifelong:
    """One lifelong sequence: its domain (every task) and the new store (the turned tasks
    only), each one's versions after 0, 1, ... of its tasks, and the tasks' records."""

    domain: str
    new_store: str
    versions: list[int]
    new_versions: list[int]
    records: dict[str, list[dict[str, Any]]]


def _lifelong(
    ctx: Context, sizes: Sizes, index: int, plain: list[NoiseMaze], turned: list[TurnedMoves]
) -> Lifelong:
    """The sequence through the loop: the plain mazes, then the turned ones; and the turned
    ones alone into the new store. A replay learns nothing: its versions are recorded."""
    domain = ctx.domain(NAME, f"seq{index}")
    new_store = ctx.domain(NAME, f"seq{index}", "new")
    records, versions = learn_sequence(ctx, RULE, domain, [*plain, *turned], sizes.task_episodes, "drift")
    new_records, new_versions = learn_sequence(
        ctx, RULE, new_store, turned, sizes.task_episodes, "drift, new"
    )
    if ctx.replay is not None:
        recorded = ctx.replay["lifelong"][index]
        versions, new_versions = recorded["versions"], recorded["new_versions"]
    return Lifelong(domain, new_store, versions, new_versions, {"all": records, "new store": new_records})


@dataclass(frozen=True)
class Draw:
    """One sequence's tasks and its held-out mazes with their run seeds, all drawn before
    any task is learned (learning draws from the run's generator too, and a replay learns
    nothing: drawn first, the tasks are the same in both)."""

    plain: list[NoiseMaze]
    turned: list[TurnedMoves]
    held_out: list[NoiseMaze]
    seeds: list[list[int]]


def _draw(ctx: Context, sizes: Sizes) -> Draw:
    return Draw(
        mazes(ctx, sizes.before),
        [TurnedMoves(maze) for maze in mazes(ctx, sizes.after[-1])],
        held_out := mazes(ctx, sizes.tasks),
        [ctx.seeds(sizes.repeats) for _ in held_out],
    )


def _method(arm: str, run: Lifelong, in_store: int, turned: int, half_lives: tuple[int, ...]) -> Method:
    """The arm's read of the store with ``in_store`` tasks, ``turned`` of them turned."""
    encoder = Occupancy8Encoder()
    if arm == EMPTY:
        return Method(arm, encoder, run.domain, as_of=run.versions[0])
    if arm == NEW_STORE:
        return Method(arm, encoder, run.new_store, as_of=run.new_versions[turned])
    half_life = next((h for h in half_lives if _decayed(h) == arm), None)
    return Method(arm, encoder, run.domain, as_of=run.versions[in_store], half_life=half_life)


def _task_weights(versions: list[int], read_at: int, half_life: float | None) -> np.ndarray:
    """Each task's weight in a read as of ``read_at``: task i, applied at ``versions[i + 1]``,
    weighs 2^-((read_at - v) / H), 1 without decay, and 0 when applied after ``read_at``."""
    age = read_at - np.asarray(versions[1:], dtype=float)
    decayed = np.exp2(-np.maximum(age, 0) / half_life) if half_life else np.ones(len(age))
    return np.where(age >= 0, decayed, 0.0)


@dataclass
class Cell:
    """One learner at one checkpoint, pooled over the sequences: its [task, repeat, episode]
    returns, each held-out task's optimal return, and the weight of each sequence task in its
    prior (plain tasks first)."""

    returns: list[np.ndarray] = field(default_factory=list)
    optimal: list[float] = field(default_factory=list)
    weights: list[np.ndarray] = field(default_factory=list)

    def pooled(self) -> np.ndarray:
        return np.concatenate(self.returns)


#: A checkpoint: the phase ("before" the change or "after") and the turned tasks in the store.
Checkpoint = tuple[str, int]


def _checkpoints(sizes: Sizes) -> list[Checkpoint]:
    return [("before", 0), *(("after", k) for k in sizes.after)]


def _evaluate(ctx: Context, sizes: Sizes) -> tuple[dict[tuple[str, int, str], Cell], list[Lifelong]]:
    """Each sequence, then its held-out mazes learned with every arm at every checkpoint:
    plain mazes before the change, the same mazes turned after it."""
    cells: dict[tuple[str, int, str], Cell] = {}
    runs = []
    for index, draw in enumerate([_draw(ctx, sizes) for _ in range(sizes.sequences)]):
        run = _lifelong(ctx, sizes, index, draw.plain, draw.turned)
        runs.append(run)
        worlds: dict[str, Sequence[Task]] = {
            "before": draw.held_out,
            "after": [TurnedMoves(maze) for maze in draw.held_out],
        }
        optimal = {phase: [optimal_return(t) for t in tasks] for phase, tasks in worlds.items()}
        for phase, turned in _checkpoints(sizes):
            for arm in _arms(sizes):
                if phase == "before" and arm == NEW_STORE:
                    continue  # no change yet: nothing to start anew
                method = _method(arm, run, sizes.before + turned, turned, sizes.half_lives)
                cell = cells.setdefault((phase, turned, arm), Cell())
                cell.returns.append(
                    learn(ctx, method, worlds[phase], sizes.episodes, draw.seeds, ctx.learner)
                )
                cell.optimal += optimal[phase]
                cell.weights.append(_weights(arm, run, sizes, turned, method.half_life))
    return cells, runs


def _weights(arm: str, run: Lifelong, sizes: Sizes, turned: int, half_life: float | None) -> np.ndarray:
    """The weight of each task of the sequence in the arm's prior."""
    n = sizes.before + sizes.after[-1]
    if arm == EMPTY:
        return np.zeros(n)
    if arm == NEW_STORE:
        task = np.arange(n)
        return ((task >= sizes.before) & (task < sizes.before + turned)).astype(float)
    return _task_weights(run.versions, run.versions[sizes.before + turned], half_life)


def _turned_share(weights: np.ndarray, before: int) -> float:
    total = weights.sum()
    return float(weights[before:].sum() / total) if total else 0.0


def _rows(ctx: Context, sizes: Sizes, cells: dict[tuple[str, int, str], Cell]) -> list[dict[str, Any]]:
    """One row per cell: `summarise`'s measures, and the paired differences against no decay
    at the same checkpoint (same held-out tasks and run seeds)."""
    rng = np.random.default_rng(ctx.seed)
    rows = []
    for (phase, turned, arm), cell in cells.items():
        returns, base = cell.pooled(), cells[(phase, turned, NO_DECAY)].pooled()
        early, base_early = returns[:, :, :EARLY].mean(axis=(1, 2)), base[:, :, :EARLY].mean(axis=(1, 2))
        to_90, base_to_90 = (
            tasks_to_threshold(returns, cell.optimal)[0],
            tasks_to_threshold(base, cell.optimal)[0],
        )
        gain, gain_se = paired_difference(early, base_early)
        saved, saved_se = paired_difference(base_to_90, to_90)
        low, high = ratio_interval(to_90, base_to_90, rng)
        row = summarise(arm, returns, cell.optimal, phase=phase, turned_tasks=turned)
        rows.append(
            row
            | {
                "effective_tasks": float(np.mean([w.sum() for w in cell.weights])),
                "turned_share": float(np.mean([_turned_share(w, sizes.before) for w in cell.weights])),
                "early_gain": gain,
                "early_gain_se": gain_se,
                "episodes_to_90_saved": saved,
                "episodes_to_90_saved_se": saved_se,
                "ratio_to_90": float(to_90.mean() / base_to_90.mean()),
                "ratio_low": low,
                "ratio_high": high,
            }
        )
    return rows


def _series(cells: dict[tuple[str, int, str], Cell]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {
        f"{arm}, {phase} the change, {turned} turned tasks": curve_stats(cell.pooled())
        for (phase, turned, arm), cell in cells.items()
    }


def _plots(ctx: Context, sizes: Sizes, rows: list[dict[str, Any]], cells: dict[Any, Cell]) -> list[Path]:
    """Each measure against the turned tasks in the store (one line per arm), the curves
    after two turned tasks, and early return before the change."""
    note = plots.run_note(ctx)
    after = {arm: [r for r in rows if r["phase"] == "after" and r["method"] == arm] for arm in _arms(sizes)}
    files = plots.measure_lines(
        ctx.out,
        list(sizes.after),
        after,
        title="after the moves turn",
        xlabel="turned tasks in the store",
        note=note,
    )
    shown = sizes.after[min(2, len(sizes.after) - 1)]  # the new counts are half the old under H=2
    files.append(
        plots.curves(
            ctx.out / "curves.png",
            {arm: curve_stats(cells[("after", shown, arm)].pooled()) for arm in _arms(sizes)},
            title=f"held-out turned mazes, after {shown} turned tasks went into the store",
            ylim_bottom=-2500,
            note=note,
        )
    )
    before = [r for r in rows if r["phase"] == "before"]
    files.append(
        plots.bars(
            ctx.out / "before.png",
            [r["method"] for r in before],
            [r["early_return_mean"] for r in before],
            [r["early_return_sd"] for r in before],
            title=f"before the change, {sizes.before} tasks in the store: early return",
            ylabel="return (mean, higher is better)",
            error=plots.SD_ACROSS_TASKS,
            note=note,
        )
    )
    return files


COLUMNS = (
    "phase",
    "turned_tasks",
    "method",
    "effective_tasks",
    "turned_share",
    *SUMMARY_COLUMNS,
    "early_gain",
    "early_gain_se",
    "episodes_to_90_saved",
    "episodes_to_90_saved_se",
    "ratio_to_90",
    "ratio_low",
    "ratio_high",
)


def _by_checkpoint(sizes: Sizes, rows: list[dict[str, Any]]) -> list[dict[str, str]]:
    """The README's view: per arm, early return (episodes to 90%) before the change and after
    each number of turned tasks; a dash where the arm has no such read."""
    by = {(r["phase"], r["turned_tasks"], r["method"]): r for r in rows}
    out = []
    for arm in _arms(sizes):
        line = {"method": arm}
        for phase, turned in _checkpoints(sizes):
            row = by.get((phase, turned, arm))
            name = "before" if phase == "before" else f"after {turned}"
            line[name] = (
                "-" if row is None else f"{row['early_return_mean']:.0f} ({row['episodes_to_90_mean']:.0f})"
            )
        out.append(line)
    return out


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Sizes)
    cells, runs = _evaluate(ctx, sizes)
    rows = _rows(ctx, sizes, cells)
    files = _plots(ctx, sizes, rows, cells)
    # What a half-life in versions is in tasks: 1 when each task is one contribution.
    per_task = np.mean([(r.versions[-1] - r.versions[0]) / (len(r.versions) - 1) for r in runs])
    lifelong = [vars(r) for r in runs]
    written = ctx.write_results(
        NAME, rows, _series(cells), lifelong=lifelong, versions_per_task=float(per_task), turn=TURN
    )
    pivot = _by_checkpoint(sizes, rows)
    return Report(table(rows, COLUMNS) + "\n\n" + table(pivot, list(pivot[0])), [*written, *files])


EXPERIMENT = Experiment(
    NAME,
    "a lifelong store whose moves turn part-way: no decay vs two half-lives vs an empty or new store",
    run,
)
