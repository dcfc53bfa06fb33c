"""`features`: which features of a structured observation key the store's counts depend on.

Each world trains a domain on its tasks' optimal Q-functions (as the other experiments do),
then reads `GET .../features`: each feature's importance, the rise (bits) in the
visit-weighted entropy of the prior's mean when that feature is marginalised out, and the
greedy ranking (most important first) with the information (bits) its top subsets keep.
Worlds: the lattice and the open noise worlds keyed by occ8 (8 neighbour cells), and MiniGrid
Crossing keyed by the 3x3 and 5x5 ego views (one feature per cell ahead of and beside the
agent).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Self

from actionpriors.encoders import Encoder, Occupancy8Encoder
from actionpriors.envs.mazes import LatticeMaze, NoiseMaze
from actionpriors.experiments.base import Experiment, Report
from actionpriors.experiments.protocol import Context, RunSizes, train
from actionpriors.experiments.results import table

NAME = "features"
COLUMNS = ("world", "encoder", "keys", "kept by top 1/2/4/all", "ranking (importance, bits)")
CROSSING = "MiniGrid-SimpleCrossingS9N2-v0"
SHOWN = 6  # features shown per world, most important first


@dataclass(frozen=True)
class Sizes(RunSizes):
    """Training tasks per world."""

    train: int = 20

    @classmethod
    def quick(cls) -> Self:
        return cls(train=2)


def _ego_view(size: int) -> Encoder:
    from actionpriors.adapters.minigrid import EgoViewEncoder

    return EgoViewEncoder(size)


def _crossing(seed: int) -> Any:
    from actionpriors.adapters.minigrid import minigrid_task

    return minigrid_task(CROSSING, seed=seed)


def worlds(ctx: Context, n: int) -> list[tuple[str, Callable[[], list[Any]], Encoder]]:
    seeds = [int(s) for s in ctx.seeds(n)]
    crossing = lambda: [_crossing(s) for s in seeds]  # noqa: E731  (built once per view, lazily)
    return [
        ("lattice", lambda: [LatticeMaze(task_seed=s) for s in seeds], Occupancy8Encoder()),
        ("open noise", lambda: [NoiseMaze(maze_seed=s, task_seed=s) for s in seeds], Occupancy8Encoder()),
        ("Crossing S9N2", crossing, _ego_view(3)),
        ("Crossing S9N2", crossing, _ego_view(5)),
    ]


def run(ctx: Context) -> Report:
    sizes = ctx.sizes(Sizes)
    rows: list[dict[str, Any]] = []
    for world, tasks, encoder in worlds(ctx, sizes.train):
        domain = ctx.domain(NAME, world.replace(" ", "-").lower(), encoder.name.split(".")[0])
        version = train(ctx, domain, tasks(), encoder, desc=f"{world}, {encoder.name} keys")
        found = ctx.client.features(domain, as_of=version)
        assert found is not None
        shown = ", ".join(f"{name} {found.importance[name]:.3f}" for name in found.ranking[:SHOWN])
        kept = {len(s.kept): s.information for s in found.subsets}  # bits each top-k subset keeps
        every = len(found.ranking)
        rows.append(
            {
                "world": world,
                "encoder": encoder.name,
                "keys": found.n_observations,
                "entropy": found.entropy,
                "kept by top 1/2/4/all": " / ".join(f"{kept[k]:.2f}" for k in (1, 2, 4, every)),
                "ranking (importance, bits)": shown + (", ..." if len(found.ranking) > SHOWN else ""),
                "domain": domain,
                "version": version,
                "ranking": found.ranking,
                "importance": found.importance,
                "information": [s.information for s in found.subsets],
            }
        )
    files = ctx.write_results(NAME, rows)
    return Report(table(rows, COLUMNS), files)


EXPERIMENT = Experiment(  # no learner: only the pseudocount applies
    NAME,
    "Which features of occ8 and MiniGrid ego-view keys the counts depend on",
    run,
    frozenset({"--pseudocount-per-action"}),
    extras=("minigrid",),
)
