"""The protocol every experiment shares: learner settings, the threshold, seeding, methods.

Keeping it in one place is what lets the README state the protocol once. Priors always come
from the store: training tasks submit their optimal Q-functions through the client, and
learners explore with a `RemotePrior` downloaded from it. The context records which store,
domain, version and filters served each prior, and a replay of a run pins them again.
"""

from __future__ import annotations

import uuid
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Self, TypeVar
from urllib.parse import urlsplit, urlunsplit

import numpy as np
from tqdm import tqdm

from actionpriors import fastloop
from actionpriors.client import PriorClient
from actionpriors.client.domains import ensure_domain
from actionpriors.encoders import Encoder, Occupancy8Encoder, StateEncoder
from actionpriors.experiments.results import write_results
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.prior_use import PriorUse
from actionpriors.priors import ActionPrior, UniformPrior, pseudocount_from_total
from actionpriors.remote import RemotePrior
from actionpriors.task_contributions import contribute
from actionpriors.tasks import Task, as_task, optimal_q
from actionpriors.tasks import optimal_return as task_optimal_return

#: The learner's documented defaults: gamma 0.95, constant learning rate 0.5, epsilon
#: 0.5 -> 0.01 by a factor 0.95 per episode, Q initialised to 0 (optimistic: steps cost 1),
#: the prior used as ``guided``.
LEARNER = QLearnerConfig()
#: How the experiments' learners use their prior unless ``--prior-use`` says otherwise: the
#: learner's own default. ``explore`` is the 2012 algorithm (`claims` and `transfer`, README).
PRIOR_USE: PriorUse = QLearnerConfig().prior_use
#: The pseudocount of every experiment domain as a total over its actions (see
#: `actionpriors.priors`) unless ``--pseudocount-per-action`` says otherwise: a per-action
#: alpha0 of 1 gave the no-ops of 32 actions most of the prior's mass, and the benefit
#: shrank with |A| (`claims`).
PSEUDOCOUNT_TOTAL = 1.0
#: "Reached" means the trailing mean return over this many episodes is >= THRESHOLD x optimal.
THRESHOLD = 0.9
WINDOW = 20
#: Early return is the mean return over the first EARLY episodes of a new task.
EARLY = 50


class ReplayError(ValueError):
    """A replayed run asked for a prior its results.json does not record."""


class SizesError(ValueError):
    """The command line set a size the experiment does not have."""


@dataclass(frozen=True)
class RunSizes:
    """Base of each experiment's ``Sizes``: its defaults are the full run, ``quick()`` the
    seconds-long one; the command line overrides fields by name."""

    @classmethod
    def quick(cls) -> Self:
        raise NotImplementedError


@dataclass(frozen=True)
class Comparison(RunSizes):
    """The sizes of a train-then-compare run (``lattice``, ``noise``): training tasks,
    held-out tasks, runs per held-out task, episodes per run."""

    train: int = 10
    tasks: int = 10
    repeats: int = 5
    episodes: int = 400

    @classmethod
    def quick(cls) -> Self:
        return cls(train=3, tasks=3, repeats=1, episodes=60)


SizesT = TypeVar("SizesT", bound=RunSizes)


def public_url(url: str) -> str:
    """A store URL fit to write into results: no user, password, query or fragment."""
    parts = urlsplit(url)
    host = parts.hostname or ""
    netloc = f"[{host}]" if ":" in host else host
    return urlunsplit((parts.scheme, netloc + (f":{parts.port}" if parts.port else ""), parts.path, "", ""))


@dataclass(frozen=True)
class Method:
    """A learner: Q-learning when ``domain`` is None, else eps-Q*AP with that domain's prior,
    as of version ``as_of`` (default: the current one), without contributions tagged with
    one of ``exclude_tags`` (``key:value``), its counts decayed by ``half_life`` versions
    (default: the domain's own; ``math.inf``: none)."""

    name: str
    encoder: Encoder
    domain: str | None = None
    as_of: int | None = None
    exclude_tags: tuple[str, ...] = ()
    half_life: float | None = None


@dataclass
class Context:
    """One experiment run: where the store is, where results go, and its one seeded generator.

    ``replay`` is the results.json of an earlier run: its seed, run id and the priors it
    recorded are used again, training is skipped, and every prior is pinned to the version
    that served the original run, so the run reproduces it exactly.
    """

    client: PriorClient
    out: Path
    seed: int
    quick: bool
    #: None: the experiment sets its own (``claims`` runs every prior use; ``priors-map`` has no learner).
    prior_use: PriorUse | None = PRIOR_USE
    #: alpha0 of each action of the run's domains (the paper's is 1); None: `PSEUDOCOUNT_TOTAL`.
    pseudocount_per_action: float | None = None
    replay: Mapping[str, Any] | None = None
    #: Sizes the command line sets (``--episodes``, ``--tasks``, ``--repeats``).
    overrides: Mapping[str, int] = field(default_factory=dict)
    rng: np.random.Generator = field(init=False)
    run_id: str = field(init=False)
    #: One record per store prior used, in order: store URL, domain, version, filters.
    served: list[dict[str, Any]] = field(init=False, default_factory=list)
    domains: list[str] = field(init=False, default_factory=list)  # every name handed out, to clean up
    #: The sizes the run used, as results.json records them.
    recorded_sizes: dict[str, Any] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        # Names only, never results: keeps runs apart on a shared store.
        self.run_id = self.replay["run_id"] if self.replay else f"s{self.seed}-{uuid.uuid4().hex[:8]}"
        self.out.mkdir(parents=True, exist_ok=True)

    @property
    def replaying(self) -> bool:
        return self.replay is not None

    def sizes(self, cls: type[SizesT]) -> SizesT:
        """The run's sizes: a replay's recorded ones, else ``cls.quick()`` or ``cls()`` with
        the command line's overrides. Recorded in the header, so a replay takes them back."""
        names = {f.name for f in fields(cls)}
        if self.replay is not None and "sizes" in self.replay:
            recorded = self.replay["sizes"]
            chosen = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in recorded.items()})
        else:
            unknown = sorted(set(self.overrides) - names)
            if unknown:
                raise SizesError(f"this experiment has no {', '.join('--' + n for n in unknown)}")
            chosen = replace(cls.quick() if self.quick else cls(), **self.overrides)
        self.recorded_sizes = asdict(chosen)
        return chosen

    def seeds(self, n: int) -> list[int]:
        """``n`` fresh seeds from the run's generator (for mazes, goals, starts, learners)."""
        return self.rng.integers(2**31, size=n).tolist()

    def domain(self, experiment: str, *parts: str) -> str:
        name = ".".join((experiment, *parts, self.run_id))
        self.domains.append(name)
        return name

    def remote_prior(self, method: Method) -> RemotePrior:
        """The method's store prior, recorded; in a replay, pinned to the recorded version."""
        assert method.domain is not None
        as_of = method.as_of
        if self.replay is not None:
            recorded = list(self.replay.get("priors", []))
            wanted = {
                "domain": method.domain,
                "exclude_tags": list(method.exclude_tags),
                "half_life": method.half_life,
            }
            if len(self.served) >= len(recorded):
                raise ReplayError(f"the run asks for more priors than the {len(recorded)} recorded")
            used = recorded[len(self.served)]
            found = {
                "domain": used["domain"],
                "exclude_tags": used["filters"]["exclude_tags"],
                "half_life": used["filters"].get("half_life"),  # runs before decay recorded none
            }
            if found != wanted:
                raise ReplayError(f"prior {len(self.served)} was {used}, the replay asks for {wanted}")
            as_of = used["version"]
        if as_of is None:  # pinned even now: a replay then reads the same replayed counts
            as_of = self.client.get_domain(method.domain).version
        prior = RemotePrior(
            self.client,
            method.domain,
            as_of=as_of,
            exclude_tags=method.exclude_tags,
            half_life=method.half_life,
        )
        self.served.append(
            {
                "method": method.name,
                "store": public_url(self.client.base_url),
                "domain": method.domain,
                "version": prior.pinned(),
                "filters": {
                    "exclude_tags": list(method.exclude_tags),
                    "excluded": prior.excluded,
                    "half_life": method.half_life,
                    "half_life_used": prior.half_life_used,
                },
            }
        )
        return prior

    @property
    def learner(self) -> QLearnerConfig:
        """The protocol's learner, using its prior as this run says."""
        return replace(LEARNER, prior_use=self.prior_use or PRIOR_USE)

    def pseudocount(self, actions: Sequence[str]) -> float:
        """The per-action pseudocount of the run's domains with these actions."""
        if self.pseudocount_per_action is not None:
            return self.pseudocount_per_action
        return pseudocount_from_total(PSEUDOCOUNT_TOTAL, len(actions))

    def prior(self, method: Method, n_actions: int) -> ActionPrior:
        return UniformPrior(n_actions) if method.domain is None else self.remote_prior(method)

    def write_results(
        self,
        experiment: str,
        rows: Sequence[Mapping[str, Any]],
        series: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
        **details: Any,
    ) -> list[Path]:
        """The run's summary, curves and results.json (see `results.write_results`) in ``out``,
        the JSON headed by `header`."""
        return write_results(self.out, self.header(experiment), rows, series, **details)

    def header(self, experiment: str) -> dict[str, Any]:
        """What every results.json starts with: enough to rerun it with ``--replay``."""
        return {
            "experiment": experiment,
            "seed": self.seed,
            "quick": self.quick,
            "prior_use": self.prior_use,
            "pseudocount_per_action": self.pseudocount_per_action,
            "learner_loop": fastloop.loop_name(),  # numba's version, or python
            "run_id": self.run_id,
            "sizes": self.recorded_sizes,
            "priors": self.served,
        }


def q_learning() -> Method:
    return Method("Q-learning", StateEncoder())


def qsap(domain: str) -> Method:
    return Method("eps-QSAP", StateEncoder(), domain)


def qpap(domain: str) -> Method:
    return Method("eps-QPAP", Occupancy8Encoder(), domain)


def progress(total: int, desc: str) -> tqdm[Any]:
    return tqdm(total=total, desc=desc, unit="run", leave=False, dynamic_ncols=True)


def train(ctx: Context, domain: str, tasks: Sequence[Task], encoder: Encoder, *, desc: str) -> int:
    """Create ``domain`` and submit each training task's optimal Q-function, tagged ``task``
    (its index) and ``run``; returns the domain's version. A replay trains nothing: its
    priors are already in the store."""
    client = ctx.client
    if not ctx.replaying:
        actions = as_task(tasks[0]).action_names
        ensure_domain(
            client,
            domain,
            actions,
            pseudocount=ctx.pseudocount(actions),
            description=desc,
            encoder=encoder.name,
            features=encoder.features,  # structured keys: the store can rank them
        )
        with progress(len(tasks), f"train {desc}") as bar:
            for i, env in enumerate(tasks):
                q = optimal_q(env, LEARNER.gamma)
                tags = {"task": str(i), "run": ctx.run_id}
                contribute(client, domain, env, encoder, q, label=f"train {i}", tags=tags)
                bar.update()
    return client.get_domain(domain).version


def learn(
    ctx: Context,
    method: Method,
    tasks: Sequence[Task],
    episodes: int,
    seeds: Sequence[Sequence[int]],
    config: QLearnerConfig = LEARNER,
) -> np.ndarray:
    """Returns [task, repeat, episode] of ``method`` on ``tasks``.

    ``seeds[t][r]`` seeds repeat r of task t (its starts and its learner), and every method
    is given the same seeds: paired comparisons, so differences are the prior's.
    """
    n_actions = len(as_task(tasks[0]).action_names)
    prior = ctx.prior(method, n_actions)  # one download, shared by every run
    out = np.empty((len(tasks), len(seeds[0]), episodes))
    with progress(out.shape[0] * out.shape[1], method.name) as bar:
        for t, env in enumerate(tasks):
            for r, seed in enumerate(seeds[t]):
                learner = QLearner(n_actions, prior, method.encoder, config, np.random.default_rng(seed))
                out[t, r] = learner.learn_tabular(env, episodes, seed=seed).returns
                bar.update()
    return out


def optimal_return(task: Task) -> float:
    """The optimal policy's undiscounted return from a start state, averaged over start states."""
    return task_optimal_return(task, LEARNER.gamma)


def episodes_to_threshold(
    returns: np.ndarray, optimal: float, threshold: float = THRESHOLD, window: int = WINDOW
) -> int | None:
    """The first episode (1-based) whose trailing ``window``-episode mean return reaches
    ``threshold`` x ``optimal``; early episodes average what exists so far. None if never."""
    sums = np.concatenate([[0.0], np.cumsum(returns)])
    end = np.arange(1, len(returns) + 1)
    begin = np.maximum(0, end - window)
    trailing = (sums[end] - sums[begin]) / (end - begin)
    hits = np.flatnonzero(trailing >= threshold * optimal)
    return int(hits[0]) + 1 if hits.size else None


def tasks_to_threshold(returns: np.ndarray, optimal: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Per task of [task, repeat, episode] returns: the mean episodes to 90% (a miss counts
    as the budget) and the share of its runs that reached it: paired statistics' inputs."""
    budget = returns.shape[2]
    hits = [[episodes_to_threshold(run, optimal[t]) for run in task] for t, task in enumerate(returns)]
    to_90 = np.array([[budget if h is None else h for h in task] for task in hits], dtype=float)
    reached = np.array([[h is not None for h in task] for task in hits], dtype=float)
    return to_90.mean(axis=1), reached.mean(axis=1)


def summarise(
    label: str,
    returns: np.ndarray,
    optimal: Sequence[float],
    *,
    threshold: float = THRESHOLD,
    window: int = WINDOW,
    **extra: Any,
) -> dict[str, Any]:
    """One results row from [task, repeat, episode] returns.

    Per task the repeats are averaged first, so the spreads are across tasks. A run that
    never reaches the threshold counts as its episode budget: those means are lower bounds,
    and ``reached`` says how often that happened.
    """
    budget = returns.shape[2]
    hits = [
        [episodes_to_threshold(run, optimal[t], threshold, window) for run in task]
        for t, task in enumerate(returns)
    ]
    to_90 = np.array([[budget if h is None else h for h in task] for task in hits], dtype=float).mean(axis=1)
    early = returns[:, :, :EARLY].mean(axis=(1, 2))
    return {
        "method": label,
        **extra,
        "early_return_mean": float(early.mean()),
        "early_return_sd": float(early.std()),
        "episodes_to_90_mean": float(to_90.mean()),
        "episodes_to_90_sd": float(to_90.std()),
        "reached": float(np.mean([h is not None for task in hits for h in task])),
        "final_return_mean": float(returns[:, :, -window:].mean()),
        "optimal_return_mean": float(np.mean(optimal)),
    }


#: The columns of `summarise` a results table shows, after an experiment's own.
SUMMARY_COLUMNS = (
    "early_return_mean",
    "early_return_sd",
    "episodes_to_90_mean",
    "episodes_to_90_sd",
    "reached",
)


def compare(
    ctx: Context,
    methods: Sequence[Method],
    tasks: Sequence[Task],
    episodes: int,
    seeds: Sequence[Sequence[int]],
    series: str = "{method}",
    **extra: Any,
) -> tuple[list[dict[str, Any]], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Each method `learn`ed on the same tasks and seeds: its `summarise` row (with ``extra``)
    and its `curve_stats`, named ``series`` formatted with ``method`` (its name) and ``extra``."""
    optimal = [optimal_return(task) for task in tasks]
    rows, curves = [], {}
    for method in methods:
        returns = learn(ctx, method, tasks, episodes, seeds, ctx.learner)
        rows.append(summarise(method.name, returns, optimal, **extra))
        curves[series.format(method=method.name, **extra)] = curve_stats(returns)
    return rows, curves


def curve_stats(returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and sd across tasks of the per-task mean curve, per episode."""
    per_task = returns.mean(axis=1)
    return per_task.mean(axis=0), per_task.std(axis=0)
