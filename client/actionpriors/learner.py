"""Tabular eps-greedy Q-learning that uses an action prior, on any Gymnasium env.

With a ``UniformPrior`` this is plain Q-learning; with a prior keyed by ``StateEncoder`` it
is eps-QSAP, and with a perception encoder such as ``Occupancy8Encoder`` it is eps-QPAP.
The Q-table is keyed by a ``state_fn(obs, info)``; the prior is looked up by the encoder's
observation key. How the prior is used is ``QLearnerConfig.prior_use`` (see `actionpriors.prior_use`).
"""

from __future__ import annotations

import random
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from actionpriors import fastloop
from actionpriors.encoders import Encoder
from actionpriors.prior_use import PRIOR_USES, Kept, PriorUsage, PriorUse
from actionpriors.priors import ActionPrior, Coverage, TablePrior
from actionpriors.schedules import epsilon, learning_rate, per_episode
from actionpriors.tabular import TabularModel
from actionpriors.tasks import Task, as_task, episode_limit, model_of

#: ``success_fn(last_reward, terminated, info)``: did the episode reach its goal?
SuccessFn = Callable[[float, bool, dict[str, Any]], bool]
StateFn = Callable[[Any, dict[str, Any]], Hashable]


@dataclass(frozen=True)
class QLearnerConfig:
    """Hyper-parameters. Schedules decay geometrically per episode from start to end."""

    gamma: float = 0.95  # discount, the same one the training policies were solved with
    lr_start: float = 0.5  # learning rate in episode 0
    lr_end: float = 0.5  # learning-rate floor (equal to lr_start: constant)
    lr_decay: float = 1.0  # per-episode factor towards lr_end
    eps_start: float = 0.5  # exploration probability in episode 0
    eps_end: float = 0.01  # exploration floor
    eps_decay: float = 0.95  # per-episode factor towards eps_end
    q_init: float = 0.0  # initial Q value (optimistic under step costs, neutral if sparse)
    max_steps: int | None = None  # per-episode cap on top of the env's own truncation
    prior_use: PriorUse = "guided"  # how the prior shapes learning (see actionpriors.prior_use)
    support: float = 0.2  # an action is unsupported when its prior mean < support / |A|
    #: The unsupported actions' start under guided and optimism; None: one cheapest step above
    #: the value of a loop, ``q_init - gamma * step_cost / (1 - gamma)``.
    q_unsupported: float | None = None
    #: The cheapest step's cost; None: from the task's model, or from the rewards seen so far.
    step_cost: float | None = None

    def __post_init__(self) -> None:
        if self.prior_use not in PRIOR_USES:
            raise ValueError(f"prior_use must be one of {PRIOR_USES}")
        if not 0.0 <= self.support <= 1.0:
            raise ValueError("support must be in [0, 1]: some action always has mean >= 1/|A|")
        if self.step_cost is not None and not 0.0 <= self.step_cost < float("inf"):
            raise ValueError("step_cost must be finite and >= 0")

    def unsupported_start(self, step_cost: float) -> float:
        """Where an unsupported action starts: one cheapest step above a loop's value."""
        if self.q_unsupported is not None:
            return self.q_unsupported
        return self.q_init - self.gamma * step_cost / (1.0 - self.gamma)


def step_cost_of(model: TabularModel, states: Sequence[int] | None = None) -> float:
    """The cheapest step's cost in a model, from ``states`` (a task's live ones; default
    all): ``-max`` reward over moves that do not end the episode, and 0 where some such move
    is free or pays (sparse rewards)."""
    rows = slice(None) if states is None else np.asarray(states, dtype=np.int64)
    next_state, reward = model.next_state[rows], model.reward[rows]
    enters_live = ~model.terminal[next_state]
    if model.prob is not None:
        enters_live &= model.prob[rows] > 0
    rewards = reward[enters_live]
    return max(0.0, -float(rewards.max())) if rewards.size else 0.0


def reached_goal(reward: float, terminated: bool, info: dict[str, Any]) -> bool:
    """The default success test: the episode terminated on a positive reward."""
    return terminated and reward > 0


class Episode(NamedTuple):
    total: float
    steps: int
    terminated: bool
    success: bool


class Curve(NamedTuple):
    """Per episode: undiscounted return, steps, and whether it terminated and succeeded."""

    returns: np.ndarray
    steps: np.ndarray
    terminated: np.ndarray
    success: np.ndarray


#: ``reset_seed``: one seed for every episode (a fixed task), or one per episode.
ResetSeed = int | Sequence[int] | None
ResetOptions = dict[str, Any] | Sequence[dict[str, Any]] | None


class QLearner:
    """eps-greedy Q-learning keyed by ``state_fn``, using ``prior`` by ``config.prior_use``.

    Greedy ties are broken uniformly at random (by the prior under ``guided`` and
    ``tie_break``). Targets
    bootstrap through truncation but not through termination. ``learn`` steps any
    Gymnasium env; ``learn_tabular`` runs the same algorithm, consuming the same random
    numbers, on a task's deterministic model, so given the same seeds both give identical
    Q-tables and curves.

    ``state_fn(obs, info)`` is the Q-table key; by default a task's ``state_of``, the
    observation itself for a ``Discrete`` space and the ``cell`` of the grid worlds' ``Dict``
    observation. ``coverage()`` is the share of this learner's steps whose observation key
    the prior knows. A prior
    that records its encoder (``prior.encoder``) must have been built with ``encoder``,
    and one that records action names must list the env's actions in the env's order.
    """

    def __init__(
        self,
        n_actions: int,
        prior: ActionPrior,
        encoder: Encoder,
        config: QLearnerConfig,
        rng: np.random.Generator,
        *,
        state_fn: StateFn | None = None,
        success_fn: SuccessFn = reached_goal,
    ) -> None:
        if prior.n_actions != n_actions:
            raise ValueError(f"prior has {prior.n_actions} actions, learner {n_actions}")
        built_with = getattr(prior, "encoder", None)
        if built_with is not None and built_with != encoder.name:
            raise ValueError(f"the prior was built with encoder {built_with!r}, not {encoder.name!r}")
        self.n_actions = n_actions
        self.prior = prior
        self.encoder = encoder
        self.config = config
        self.state_fn = state_fn
        self.success_fn = success_fn
        self.episodes_done = 0
        self._q: dict[Hashable, list[float]] = {}
        #: Per state with pruned actions: (cumulative prior mean over the kept, kept actions).
        self._kept: dict[Hashable, Kept] = {}
        self._usage = PriorUsage(prior, config.prior_use, config.support, config.q_init)
        # Per-step draws (explore or not, which tie, the prior's sample) come from a stdlib
        # generator seeded once from ``rng``: one C call, 8x cheaper than numpy's scalar draw.
        self._random = random.Random(int(rng.integers(2**63)))
        self._uniform = self._random.random
        #: The cheapest step's cost: the config's, a task model's, else the rewards seen.
        self._model_step_cost: float | None = None
        self._best_step_reward = -np.inf
        #: Steps taken per state, and each visited state's observation key (coverage).
        self._visits: dict[Hashable, int] = {}
        self._key_of: dict[Hashable, str] = {}

    @property
    def q_table(self) -> dict[Hashable, list[float]]:
        """Q values per visited state (pruned actions hold -inf)."""
        return self._q

    @property
    def step_cost(self) -> float:
        """The cheapest step's cost ``c`` that sets how far unsupported actions start below."""
        if self.config.step_cost is not None:
            return self.config.step_cost
        if self._model_step_cost is not None:
            return self._model_step_cost
        return max(0.0, -float(self._best_step_reward)) if self._best_step_reward > -np.inf else 0.0

    def initial_values(self, key: str | None) -> list[float]:
        """The Q row a state with observation ``key`` starts from."""
        unsupported = self.config.unsupported_start(self.step_cost) if self._usage.shaped else 0.0
        return self._usage.initial_row(key, unsupported)

    def greedy(self, state: Hashable, key: str | None = None) -> int:
        """The greedy action in ``state``, deterministic for evaluation: among ties, the
        prior's likeliest when this learner breaks ties by it and ``key`` is given, else
        the lowest index."""
        row = self._q.get(state)
        return self._usage.greedy(row if row is not None else self.initial_values(key), key)

    def coverage(self) -> Coverage:
        """This learner's steps whose observation key the prior knows (hits) or not."""
        table = getattr(self.prior, "table", self.prior)
        hits = misses = 0
        for state, visits in self._visits.items():
            key = self._key_of.get(state)
            if key is not None and isinstance(table, TablePrior) and key in table:
                hits += visits
            else:
                misses += visits
        return Coverage(hits, misses)

    def to_q_table(self, n_states: int | None = None, keys: Sequence[str] | None = None) -> np.ndarray:
        """Q[S, A] over integer states. A state not yet in the table holds its initial values:
        those of its observation key ``keys[s]`` when given, else ``q_init``. (The fast path
        creates every state's row up front; the generic one at the first visit.)"""
        if any(not isinstance(s, int | np.integer) for s in self._q):
            raise TypeError("to_q_table needs integer states; use q_table")
        n = max([n_states or 0, len(keys or ()), *(int(s) + 1 for s in self._q)])  # type: ignore[call-overload]
        rows = [
            self._q.get(s) or self.initial_values(keys[s] if keys is not None else None) for s in range(n)
        ]
        return np.array(rows, dtype=np.float64).reshape(n, -1)

    def learn(
        self,
        env: gym.Env[Any, Any] | Task,
        episodes: int,
        seed: int | None = None,
        *,
        reset_seed: ResetSeed = None,
        reset_options: ResetOptions = None,
    ) -> Curve:
        """Learn for ``episodes`` episodes by stepping ``env`` (a Gymnasium env, or a ``Task``,
        whose env is stepped and whose ``state_of`` keys the Q-table).

        ``seed`` seeds the first reset only (then the env's generator goes on). ``reset_seed``
        seeds every reset instead: one int holds the task fixed across episodes (MiniGrid
        draws a new layout at every unseeded reset), a sequence gives each episode its own.
        ``reset_options`` goes to every reset (or one dict per episode).
        """
        env = self._adopt(env)
        resets = _resets(episodes, seed, reset_seed, reset_options)
        return _curve([self.learn_episode(env, *resets[i]) for i in range(episodes)])

    def _adopt(self, env: gym.Env[Any, Any] | Task) -> gym.Env[Any, Any]:
        """The env to step, checked against the prior; a task's state keys and step cost."""
        task = _task_or_none(env)
        if task is not None:
            self.state_fn = self.state_fn or task.state_of
            model = task.tabular_model()
            if model is not None and self._model_step_cost is None:
                self._model_step_cost = step_cost_of(model, task.live_states)
        env = env if isinstance(env, gym.Env) else task.env  # type: ignore[union-attr]
        self._check_env(env, task.action_names if task is not None else None)
        return env

    def learn_episode(
        self, env: gym.Env[Any, Any], seed: int | None = None, options: dict[str, Any] | None = None
    ) -> Episode:
        """One episode through the Gymnasium API."""
        cfg = self.config
        eps, lr = epsilon(cfg, self.episodes_done), learning_rate(cfg, self.episodes_done)
        gamma, limit = cfg.gamma, cfg.max_steps or -1
        state_fn = self.state_fn or default_state_fn(env)
        obs, info = env.reset(seed=seed, options=options)
        s = state_fn(obs, info)
        qs = self._row(s, obs)
        visits, best_step = self._visits, self._best_step_reward
        act, key, kept, rng = self._usage.act, self.encoder.key, self._kept, self._random
        uniform = self._uniform
        total, steps = 0.0, 0
        while True:
            visits[s] = visits.get(s, 0) + 1
            a = act(qs, key(obs), kept.get(s), uniform(), eps, rng)
            obs, r, terminated, truncated, info = env.step(a)
            s2 = state_fn(obs, info)
            q2 = self._row(s2, obs)
            r = float(r)
            if not terminated and r > best_step:
                best_step = self._best_step_reward = r
            target = r if terminated else r + gamma * max(q2)
            qs[a] += lr * (target - qs[a])
            total += r
            steps += 1
            s, qs = s2, q2
            if terminated or truncated or steps == limit:
                break
        self.episodes_done += 1
        return Episode(total, steps, bool(terminated), self.success_fn(r, bool(terminated), info))

    def learn_tabular(
        self,
        env: Any,
        episodes: int,
        seed: int | None = None,
        *,
        reset_seed: ResetSeed = None,
        reset_options: ResetOptions = None,
        compiled: bool | None = None,
    ) -> Curve:
        """``learn`` without Gymnasium step overhead: the loop runs on the task's model.

        ``env`` is a ``Task`` or an env whose ``unwrapped`` is one (a ``gym.make`` grid
        world); its model must be deterministic. The env is only reset, for each start.
        The loop is compiled (``fastloop``, same curves) when numba is installed and the
        prior is one it knows; ``compiled=True`` insists on it, ``False`` runs Python.
        """
        task = as_task(env)
        model = model_of(task)
        if not model.deterministic:
            raise TypeError("learn_tabular needs a deterministic model; use learn for stochastic tasks")
        env = self._adopt(env)  # the task's state keys, which evaluate_greedy then keys by too
        keys = task.observation_keys(self.encoder)
        limit = min(x for x in (episode_limit(env), self.config.max_steps, 2**62) if x)
        resets = _resets(episodes, seed, reset_seed, reset_options)
        n_states = len(model.terminal)
        if fastloop.chosen(self.prior, compiled):
            starts: list[int] = [task.state_of(*env.reset(seed=r, options=o)) for r, o in resets]  # type: ignore[misc]
            return self._learn_compiled(model, keys, starts, limit)
        q = [self._row(s, None, keys[s]) for s in range(n_states)]
        kept = [self._kept.get(s) for s in range(n_states)]
        visits = [0] * n_states
        next_state, reward = model.next_state.tolist(), model.reward.tolist()
        terminal = model.terminal.tolist()
        act, rng, gamma, success_fn = self._usage.act, self._random, self.config.gamma, self.success_fn
        uniform = self._uniform
        stats = []
        for i in range(episodes):
            eps = epsilon(self.config, self.episodes_done)
            lr = learning_rate(self.config, self.episodes_done)
            obs, info = env.reset(seed=resets[i][0], options=resets[i][1])
            s: int = task.state_of(obs, info)  # type: ignore[assignment]
            total = 0.0
            for steps in range(1, limit + 1):  # noqa: B007 (steps is read after the loop)
                visits[s] += 1
                qs = q[s]
                a = act(qs, keys[s], kept[s], uniform(), eps, rng)
                s2 = next_state[s][a]
                r = reward[s][a]
                done = terminal[s2]
                target = r if done else r + gamma * max(q[s2])
                qs[a] += lr * (target - qs[a])
                total += r
                s = s2
                if done:
                    break
            self.episodes_done += 1
            stats.append(Episode(total, steps, done, success_fn(r, done, {})))
        self._count_visits(keys, np.array(visits))
        return _curve(stats)

    def _learn_compiled(
        self, model: TabularModel, keys: Sequence[str], starts: list[int], limit: int
    ) -> Curve:
        """``learn_tabular``'s loop in ``fastloop``: the same episodes, Q-table and draws."""
        values, kept = self._tabular_rows(keys)
        schedule = per_episode(self.config, self.episodes_done, len(starts))
        run = fastloop.learn(
            self._usage, values, kept, model, keys, starts, limit, schedule, self.config.gamma, self._random
        )
        self._q.update(enumerate(values.tolist()))
        self.episodes_done += len(starts)
        self._count_visits(keys, run.visits)
        done, last = run.terminated, run.last_reward
        if self.success_fn is reached_goal:
            success = done & (last > 0)
        else:
            success = np.array(
                [self.success_fn(r, d, {}) for r, d in zip(last.tolist(), done.tolist(), strict=True)],
                dtype=bool,
            )
        return Curve(run.returns, run.steps, done, success)

    def _tabular_rows(self, keys: Sequence[str]) -> tuple[np.ndarray, list[Kept | None]]:
        """Q[S, A] as the Python loop starts it, and the kept actions of each state (``prune``).

        Without prior-shaped values a new row is ``q_init`` throughout: filled in one go, where
        ``_row`` would build each of them in Python."""
        n_states = len(keys)
        if self._usage.shaped:
            rows = [self._row(s, None, keys[s]) for s in range(n_states)]
            values = np.array(rows, dtype=np.float64).reshape(n_states, self.n_actions)
            return values, [self._kept.get(s) for s in range(n_states)]
        values = np.full((n_states, self.n_actions), self.config.q_init)
        for s, row in self._q.items():
            if isinstance(s, int) and 0 <= s < n_states:
                values[s] = row
        return values, [None] * n_states

    def _count_visits(self, keys: Sequence[str], visits: np.ndarray) -> None:
        """Add a tabular run's steps per state index to the coverage counts."""
        for s in np.flatnonzero(visits).tolist():
            self._visits[s] = self._visits.get(s, 0) + int(visits[s])
            self._key_of[s] = keys[s]

    def _row(self, state: Hashable, obs: Any, key: str | None = None) -> list[float]:
        """The Q row of ``state``, shaped by the prior at its first visit."""
        row = self._q.get(state)
        if row is not None:
            return row
        if key is None and obs is not None:
            key = self._key_of[state] = self.encoder.key(obs)
        row = self._q[state] = self.initial_values(key)
        kept = self._usage.kept(key, row) if key is not None else None
        if kept is not None:
            self._kept[state] = kept
        return row

    def _check_env(self, env: gym.Env[Any, Any], names: Sequence[str] | None = None) -> None:
        """The env's action count, and its action names (its own or its task's) in order."""
        space = env.action_space
        if isinstance(space, spaces.Discrete) and int(space.n) != self.n_actions:
            raise ValueError(f"the env has {space.n} actions, the learner {self.n_actions}")
        if names is None:
            try:
                names = env.get_wrapper_attr("action_names")
            except AttributeError:
                names = None
        prior_names = getattr(self.prior, "actions", None)
        if names is not None and prior_names is not None and list(names) != list(prior_names):
            raise ValueError(f"the prior's actions {list(prior_names)} are not the env's {list(names)}")


def _task_or_none(env: Any) -> Task | None:
    try:
        return as_task(env)
    except TypeError:
        return None


def default_state_fn(env: gym.Env[Any, Any]) -> StateFn:
    """The observation itself for a Discrete space, the `cell` of a grid world's Dict."""
    space = env.observation_space
    if isinstance(space, spaces.Discrete):
        return lambda obs, info: int(obs)
    if isinstance(space, spaces.Dict) and isinstance(space.spaces.get("cell"), spaces.Discrete):
        return lambda obs, info: int(obs["cell"])
    raise TypeError("give QLearner a state_fn(obs, info): the observation space is not Discrete")


def _resets(
    episodes: int, seed: int | None, reset_seed: ResetSeed, reset_options: ResetOptions
) -> list[tuple[int | None, dict[str, Any] | None]]:
    """(seed, options) of each episode's reset."""
    if seed is not None and reset_seed is not None:
        raise ValueError("give seed (the first reset only) or reset_seed (every reset), not both")
    if reset_seed is None:
        seeds: list[int | None] = [seed] + [None] * max(episodes - 1, 0)
    elif isinstance(reset_seed, int):
        seeds = [reset_seed] * episodes
    else:
        seeds = list(reset_seed)
    options = (
        [reset_options] * episodes
        if reset_options is None or isinstance(reset_options, dict)
        else list(reset_options)
    )
    if len(seeds) < episodes or len(options) < episodes:
        raise ValueError("reset_seed and reset_options need one entry per episode")
    return list(zip(seeds, options, strict=False))


def _curve(stats: list[Episode]) -> Curve:
    columns = list(zip(*stats, strict=True)) if stats else [(), (), (), ()]
    return Curve(
        np.array(columns[0], dtype=np.float64),
        np.array(columns[1], dtype=np.int64),
        np.array(columns[2], dtype=bool),
        np.array(columns[3], dtype=bool),
    )
