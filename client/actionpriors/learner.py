"""Tabular eps-greedy Q-learning that uses an action prior, on any Gymnasium env.

With a ``UniformPrior`` this is plain Q-learning; with a prior keyed by ``StateEncoder`` it
is eps-QSAP, and with a perception encoder such as ``Occupancy8Encoder`` it is eps-QPAP.
The Q-table is keyed by a ``state_fn(obs, info)``; the prior is looked up by the encoder's
observation key. How the prior is used is ``QLearnerConfig.prior_use`` (see ``PriorUse``).
"""

from __future__ import annotations

import random
from bisect import bisect_right
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, get_args

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from actionpriors import fastloop
from actionpriors.encoders import Encoder
from actionpriors.priors import ActionPrior
from actionpriors.tasks import as_task, episode_limit, model_of

#: How the learner uses the prior; an unseen observation gets alpha0, so with one pseudocount for
#: every action it behaves as under a uniform prior in all:
#:
#: - ``explore`` (Rosman & Ramamoorthy 2012, eps-QPAP): only the epsilon draws come from it;
#: - ``tie_break``: greedy ties are also broken by the prior's mean, not uniformly;
#: - ``optimism``: actions the prior does not support (mean below ``support / |A|``) start
#:   at ``q_unsupported``, the rest at ``q_init``; greedy steps and exploration still see
#:   every action (prior-shaped initial values). The default, ``-gamma / (1 - gamma)``, is
#:   one step's cost above ``-1 / (1 - gamma)``, the value a move that only loops at unit
#:   cost falls towards but never below: so a wrong supported move sinks under the
#:   unsupported ones and the greedy step tries them (started at the loop's value, it never
#:   does, and a confident but wrong prior traps the learner);
#: - ``prune`` (Rosman & Ramamoorthy 2015's context pruning; Abel et al. 2015 prune below
#:   0.2/|A|): unsupported actions are removed from the greedy argmax, from exploration and
#:   from the bootstrap max (their Q is -inf); never every action.
PriorUse = Literal["explore", "tie_break", "optimism", "prune"]
PRIOR_USES: tuple[PriorUse, ...] = get_args(PriorUse)
#: The uses that shape a state's initial Q row by the prior.
SHAPING_USES: frozenset[PriorUse] = frozenset({"optimism", "prune"})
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
    q_init: float = 0.0  # initial Q value (0 is optimistic here: every step costs >= 1)
    max_steps: int | None = None  # per-episode cap on top of the env's own truncation
    prior_use: PriorUse = "explore"  # how the prior shapes learning (see PriorUse)
    support: float = 0.2  # c: an action is unsupported when its prior mean < c / |A|
    q_unsupported: float | None = None  # optimism's start value; None: -gamma / (1 - gamma)

    def __post_init__(self) -> None:
        if self.prior_use not in PRIOR_USES:
            raise ValueError(f"prior_use must be one of {PRIOR_USES}")
        if not 0.0 <= self.support <= 1.0:
            raise ValueError("support must be in [0, 1]: some action always has mean >= 1/|A|")

    @property
    def pessimistic(self) -> float:
        return -self.gamma / (1.0 - self.gamma) if self.q_unsupported is None else self.q_unsupported


def decayed(start: float, end: float, decay: float, episode: int) -> float:
    """``end + (start - end) * decay**episode``: a geometric anneal from start to end."""
    return end + (start - end) * decay**episode


def epsilon(config: QLearnerConfig, episode: int) -> float:
    """Exploration probability in ``episode`` (counted from 0)."""
    return decayed(config.eps_start, config.eps_end, config.eps_decay, episode)


def learning_rate(config: QLearnerConfig, episode: int) -> float:
    """Learning rate in ``episode`` (counted from 0)."""
    return decayed(config.lr_start, config.lr_end, config.lr_decay, episode)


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

    Greedy ties are broken uniformly at random (by the prior under ``tie_break``). Targets
    bootstrap through truncation but not through termination. ``learn`` steps any
    Gymnasium env; ``learn_tabular`` runs the same algorithm, consuming the same random
    numbers, on a task's deterministic model, so given the same seeds both give identical
    Q-tables and curves.

    ``state_fn(obs, info)`` is the Q-table key; by default the observation itself for a
    ``Discrete`` space and the ``cell`` of the grid worlds' ``Dict`` observation. A prior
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
        self._kept: dict[Hashable, tuple[list[float], list[int]]] = {}
        # Per-step draws (explore or not, which tie, the prior's sample) come from a stdlib
        # generator seeded once from ``rng``: one C call, 8x cheaper than numpy's scalar draw.
        self._random = random.Random(int(rng.integers(2**63)))
        self._uniform = self._random.random
        self._shaped = config.prior_use in SHAPING_USES

    @property
    def q_table(self) -> dict[Hashable, list[float]]:
        """Q values per visited state (pruned actions hold -inf)."""
        return self._q

    def initial_values(self, key: str | None) -> list[float]:
        """The Q row a state with observation ``key`` starts from."""
        n, cfg = self.n_actions, self.config
        if not self._shaped or key is None:
            return [cfg.q_init] * n
        low = (self.prior.probs(key) < cfg.support / n).tolist()
        if all(low):
            return [cfg.q_init] * n
        bad = -np.inf if cfg.prior_use == "prune" else cfg.pessimistic
        return [bad if x else cfg.q_init for x in low]

    def greedy(self, state: Hashable) -> int:
        """The lowest-index greedy action in ``state``: a deterministic evaluation policy."""
        row = self._q.get(state)
        if row is None:
            return 0
        return row.index(max(row))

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
        env: gym.Env[Any, Any],
        episodes: int,
        seed: int | None = None,
        *,
        reset_seed: ResetSeed = None,
        reset_options: ResetOptions = None,
    ) -> Curve:
        """Learn for ``episodes`` episodes by stepping ``env``.

        ``seed`` seeds the first reset only (then the env's generator goes on). ``reset_seed``
        seeds every reset instead: one int holds the task fixed across episodes (MiniGrid
        draws a new layout at every unseeded reset), a sequence gives each episode its own.
        ``reset_options`` goes to every reset (or one dict per episode).
        """
        self._check_env(env)
        resets = _resets(episodes, seed, reset_seed, reset_options)
        return _curve([self.learn_episode(env, *resets[i]) for i in range(episodes)])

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
        total, steps = 0.0, 0
        while True:
            u = self._uniform()
            if u < eps:
                a = self._explore(s, self.encoder.key(obs))
            else:
                a = self._greedy(qs, obs, None, (u - eps) / (1.0 - eps))
            obs, r, terminated, truncated, info = env.step(a)
            s2 = state_fn(obs, info)
            q2 = self._row(s2, obs)
            r = float(r)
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
        env = env if isinstance(env, gym.Env) else task.env
        self._check_env(env, task.action_names)
        model = model_of(task)
        if not model.deterministic:
            raise TypeError("learn_tabular needs a deterministic model; use learn for stochastic tasks")
        keys = task.observation_keys(self.encoder)
        limit = min(x for x in (episode_limit(env), self.config.max_steps, 2**62) if x)
        resets = _resets(episodes, seed, reset_seed, reset_options)
        if fastloop.chosen(self.prior, compiled):
            starts: list[int] = [task.state_of(*env.reset(seed=r, options=o)) for r, o in resets]  # type: ignore[misc]
            return Curve(*fastloop.learn(self, model, keys, starts, limit))
        q = [self._row(s, None, keys[s]) for s in range(len(model.terminal))]
        kept = [self._kept.get(s) for s in range(len(model.terminal))]
        next_state, reward = model.next_state.tolist(), model.reward.tolist()
        terminal = model.terminal.tolist()
        sample, rng, gamma, success_fn = self.prior.sample, self._random, self.config.gamma, self.success_fn
        tie_break = self.config.prior_use == "tie_break"
        uniform = self._uniform
        stats = []
        for i in range(episodes):
            eps = epsilon(self.config, self.episodes_done)
            lr = learning_rate(self.config, self.episodes_done)
            obs, info = env.reset(seed=resets[i][0], options=resets[i][1])
            s: int = task.state_of(obs, info)  # type: ignore[assignment]
            total = 0.0
            for steps in range(1, limit + 1):  # noqa: B007 (steps is read after the loop)
                u = uniform()
                qs = q[s]
                if u < eps:
                    restricted = kept[s]
                    a = sample(keys[s], rng) if restricted is None else _draw_kept(restricted, rng)
                else:
                    m = max(qs)
                    a = qs.index(m)
                    if qs.count(m) > 1:
                        v = (u - eps) / (1.0 - eps)
                        a = self._greedy(qs, None, keys[s], v) if tie_break else _random_tie(qs, v)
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
        return _curve(stats)

    def _row(self, state: Hashable, obs: Any, key: str | None = None) -> list[float]:
        """The Q row of ``state``, shaped by the prior at its first visit."""
        row = self._q.get(state)
        if row is not None:
            return row
        if self._shaped and key is None:
            key = self.encoder.key(obs)
        row = self._q[state] = self.initial_values(key)
        if key is not None and -np.inf in row:
            kept = [a for a, v in enumerate(row) if v != -np.inf]
            weights = np.asarray(self.prior.probs(key))[kept]
            self._kept[state] = (np.cumsum(weights / weights.sum()).tolist(), kept)
        return row

    def _explore(self, state: Hashable, key: str) -> int:
        kept = self._kept.get(state)
        return self.prior.sample(key, self._random) if kept is None else _draw_kept(kept, self._random)

    def _greedy(self, row: list[float], obs: Any, key: str | None, u: float) -> int:
        """A greedy action chosen by ``u`` in [0, 1): uniform among ties, or by the prior."""
        m = max(row)
        ties = [a for a, v in enumerate(row) if v == m]
        if len(ties) == 1:
            return ties[0]
        if self.config.prior_use == "tie_break":
            probs = self.prior.probs(key if key is not None else self.encoder.key(obs))
            weights = [float(probs[a]) for a in ties]
            if max(weights) != min(weights):
                cdf = np.cumsum(weights) / sum(weights)
                return ties[min(bisect_right(cdf.tolist(), u), len(ties) - 1)]
        return ties[int(u * len(ties))]

    def _check_env(self, env: gym.Env[Any, Any], names: Sequence[str] | None = None) -> None:
        """The env's action count, and its action names (its own or its task's) in order."""
        space = env.action_space
        if isinstance(space, spaces.Discrete) and int(space.n) != self.n_actions:
            raise ValueError(f"the env has {space.n} actions, the learner {self.n_actions}")
        names = names if names is not None else getattr(env.unwrapped, "action_names", None)
        prior_names = getattr(self.prior, "actions", None)
        if names is not None and prior_names is not None and list(names) != list(prior_names):
            raise ValueError(f"the prior's actions {list(prior_names)} are not the env's {list(names)}")


def _random_tie(row: list[float], u: float) -> int:
    """A greedy action, uniform among ties, chosen by the uniform number ``u`` in [0, 1).

    Callers pass ``(u - eps) / (1 - eps)``: given ``u >= eps`` it is uniform on [0, 1), so the
    one draw per step that decided "not exploring" also breaks the tie.
    """
    m = max(row)
    ties = [a for a, v in enumerate(row) if v == m]
    return ties[int(u * len(ties))]


def _draw_kept(kept: tuple[list[float], list[int]], rng: random.Random) -> int:
    """An exploration action from the prior restricted to the actions ``prune`` kept."""
    cdf, actions = kept
    return actions[min(bisect_right(cdf, rng.random()), len(actions) - 1)]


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
