"""The compiled inner loop of ``QLearner.learn_tabular`` (numba, the ``fast`` extra).

It runs the Python loop's algorithm step for step and consumes the same random numbers in
the same order, so curves and Q-tables match the Python path bit for bit: the learner's
stdlib Mersenne Twister goes into the kernel as its 624-word state (and comes back after),
and the prior comes in as arrays per state (its exploration CDF or the ``prune`` CDF of the
kept actions, and its mean where ties are broken by it), built by the same numpy calls as the Python
path's. Only priors whose ``sample`` is known are compiled (``supports``); any other
falls back to the Python loop, as does everything when numba is not installed.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from importlib.metadata import version
from typing import TYPE_CHECKING, Any

import numpy as np

from actionpriors.priors import ActionPrior, TablePrior, UniformPrior, uncounted
from actionpriors.remote import RemotePrior

if TYPE_CHECKING:
    from actionpriors.learner import QLearner, QLearnerConfig
    from actionpriors.tabular import TabularModel

#: Whether the compiled loop can run here: numba (the ``fast`` extra) is installed.
try:
    from numba import njit

    AVAILABLE = True
except ImportError:
    AVAILABLE = False


def loop_name() -> str:
    """What ``learn_tabular`` runs on here, for a result to record: numba's version or python."""
    return f"numba {version('numba')}" if AVAILABLE else "python"


def supports(prior: ActionPrior) -> bool:
    """Whether the kernel knows ``prior.sample``: uniform, a table, a remote table not refreshing."""
    if type(prior) is RemotePrior:
        return prior.refresh_every is None
    return type(prior) in (UniformPrior, TablePrior)


def chosen(prior: ActionPrior, compiled: bool | None) -> bool:
    """Whether ``learn_tabular(compiled=...)`` runs here; ``True`` refuses to fall back."""
    if compiled is False:
        return False
    if compiled and not AVAILABLE:
        raise RuntimeError("the compiled learner needs numba: pip install 'action-priors[fast]'")
    if compiled and not supports(prior):
        raise TypeError(f"the compiled learner does not know {type(prior).__name__}.sample")
    return AVAILABLE and supports(prior)


def learn(
    learner: QLearner,
    model: TabularModel,
    keys: Sequence[str],
    starts: list[int],
    limit: int,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """Run ``len(starts)`` episodes of ``learner`` from these start states; per episode its
    return, steps, whether it terminated and whether it succeeded, and the steps taken in
    each state. The learner's Q-table
    gets a row for each of the states 0..S-1 (``keys[s]`` is a state's observation key), and
    its generator, episode count and the prior's coverage counts move on as the Python loop
    would move them."""
    from actionpriors.learner import TIE_BREAKING_USES, reached_goal

    prior, config = learner.prior, learner.config
    table = prior.table if type(prior) is RemotePrior else prior
    eps, lr = _schedules(config, learner.episodes_done, len(starts))
    tie_break = config.prior_use in TIE_BREAKING_USES
    values, kept = _initial_rows(learner, keys)
    with uncounted(table):  # the kernel's own look-ups are counted after it
        explore = _explore_arrays(table, keys, kept)
        means = np.array([table.probs(k) for k in keys] if tie_break else np.zeros((0, learner.n_actions)))
    version_, words, gauss = learner._random.getstate()
    state = np.array(words, dtype=np.int64)
    returns, steps, done, last, explored, asked, visits = _kernel(
        values,
        model.next_state.astype(np.int64),
        model.reward.astype(np.float64),
        model.terminal.astype(np.bool_),
        np.array(starts, dtype=np.int64),
        eps,
        lr,
        float(config.gamma),
        int(limit),
        *explore,
        tie_break,
        means,
        state,
    )
    learner._random.setstate((version_, tuple(state.tolist()), gauss))
    learner.q_table.update(enumerate(values.tolist()))
    learner.episodes_done += len(starts)
    if isinstance(table, TablePrior):
        explored[[s for s, restricted in enumerate(kept) if restricted is not None]] = 0  # not sample()
        _count_lookups(table, keys, explored + asked)
    success_fn = learner.success_fn
    if success_fn is reached_goal:
        success = done & (last > 0)
    else:
        success = np.array(
            [success_fn(r, d, {}) for r, d in zip(last.tolist(), done.tolist(), strict=True)], dtype=bool
        )
    return (returns, steps, done, success), visits


def _initial_rows(
    learner: QLearner, keys: Sequence[str]
) -> tuple[np.ndarray, list[tuple[list[float], list[int]] | None]]:
    """Q[S, A] as the Python loop starts it, and the kept actions of each state (``prune``).

    Without prior-shaped values a new row is ``q_init`` throughout: filled in one go, where
    ``learner._row`` would build each of them in Python."""
    n_states = len(keys)
    if learner._shaped:
        rows = [learner._row(s, None, keys[s]) for s in range(n_states)]
        values = np.array(rows, dtype=np.float64).reshape(n_states, learner.n_actions)
        return values, [learner._kept.get(s) for s in range(n_states)]
    values = np.full((n_states, learner.n_actions), learner.config.q_init)
    for s, row in learner.q_table.items():
        if isinstance(s, int) and 0 <= s < n_states:
            values[s] = row
    return values, [None] * n_states


@lru_cache(maxsize=64)
def _schedules(config: QLearnerConfig, first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Epsilon and the learning rate of episodes first..first+count-1 (runs share them)."""
    from actionpriors.learner import epsilon, learning_rate

    episodes = range(first, first + count)
    eps = np.array([epsilon(config, e) for e in episodes], dtype=np.float64)
    lr = np.array([learning_rate(config, e) for e in episodes], dtype=np.float64)
    eps.setflags(write=False)
    lr.setflags(write=False)
    return eps, lr


def _explore_arrays(
    prior: ActionPrior, keys: Sequence[str], kept: list[tuple[list[float], list[int]] | None]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per state: draw ``int(u * A)`` (a uniform prior) or bisect a CDF; the CDF, its length
    and the action of each of its entries (the kept actions under ``prune``)."""
    n_states, n_actions = len(keys), prior.n_actions
    uniform = isinstance(prior, UniformPrior)
    by_index = np.full(n_states, uniform, dtype=np.bool_)
    if uniform or n_states == 0:
        cdf = np.ones((n_states, n_actions))
    else:  # the same sums as TablePrior.update's, over the same mean rows
        cdf = np.cumsum(np.array([prior.probs(k) for k in keys], dtype=np.float64), axis=1)
    actions = np.tile(np.arange(n_actions, dtype=np.int64), (n_states, 1))
    length = np.full(n_states, n_actions, dtype=np.int64)
    for s, restricted in enumerate(kept):
        if restricted is not None:
            by_index[s], length[s] = False, len(restricted[1])
            cdf[s, : length[s]] = restricted[0]
            actions[s, : length[s]] = restricted[1]
    return by_index, cdf, actions, length


def _count_lookups(table: TablePrior, keys: Sequence[str], calls: np.ndarray) -> None:
    """Add the kernel's ``sample``/``probs`` calls per state to the table's coverage."""
    known = np.fromiter(map(table.__contains__, keys), dtype=np.bool_, count=len(keys))
    table.hits += int(calls[known].sum())
    table.misses += int(calls[~known].sum())


def _compiled(function: Any) -> Any:
    """numba, with the helpers inlined into the kernel at numba's level: its loop runs 1.5x faster."""
    return njit(cache=True, nogil=True, inline="always")(function) if AVAILABLE else function


@_compiled
def _next_word(state: np.ndarray) -> int:
    """CPython's ``genrand_uint32``: the next 32-bit word of the Mersenne Twister.

    ``state`` is ``random.Random.getstate()[1]``: 624 words, then the position in them."""
    i = state[624]
    if i >= 624:
        for k in range(624):
            y = (state[k] & 0x80000000) | (state[(k + 1) % 624] & 0x7FFFFFFF)
            word = state[(k + 397) % 624] ^ (y >> 1)
            if y & 1:
                word ^= 0x9908B0DF
            state[k] = word
        i = 0
    y = state[i]
    state[624] = i + 1
    y ^= y >> 11
    y ^= (y << 7) & 0x9D2C5680
    y ^= (y << 15) & 0xEFC60000
    y ^= y >> 18
    return y


@_compiled
def _uniform(state: np.ndarray) -> float:
    """CPython's ``random.random()``: 53 bits from two words."""
    a = _next_word(state) >> 5
    b = _next_word(state) >> 6
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0)


@_compiled
def _bisect_right(cdf: np.ndarray, length: int, u: float) -> int:
    i = 0
    while i < length and cdf[i] <= u:
        i += 1
    return min(i, length - 1)


@_compiled
def _kernel(
    q: np.ndarray,
    next_state: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    starts: np.ndarray,
    eps_by_episode: np.ndarray,
    lr_by_episode: np.ndarray,
    gamma: float,
    limit: int,
    by_index: np.ndarray,
    cdf: np.ndarray,
    actions: np.ndarray,
    length: np.ndarray,
    tie_break: bool,
    means: np.ndarray,
    state: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``QLearner.learn_tabular``'s loop; see its Python twin for each line's meaning."""
    n_episodes, n_actions = len(starts), q.shape[1]
    returns = np.zeros(n_episodes)
    steps_taken = np.zeros(n_episodes, dtype=np.int64)
    terminated = np.zeros(n_episodes, dtype=np.bool_)
    last_reward = np.zeros(n_episodes)
    explored = np.zeros(q.shape[0], dtype=np.int64)  # exploration draws per state
    asked = np.zeros(q.shape[0], dtype=np.int64)  # prior.probs calls per state (tie-breaking)
    visits = np.zeros(q.shape[0], dtype=np.int64)  # steps taken per state (coverage)
    ties = np.zeros(n_actions, dtype=np.int64)
    weights = np.zeros(n_actions)
    for episode in range(n_episodes):
        eps, lr = eps_by_episode[episode], lr_by_episode[episode]
        s = starts[episode]
        total, r, done, steps = 0.0, 0.0, False, 0
        while steps < limit:
            steps += 1
            visits[s] += 1
            u = _uniform(state)
            if u < eps:
                explored[s] += 1
                if by_index[s]:
                    a = min(int(_uniform(state) * n_actions), n_actions - 1)
                else:
                    a = actions[s, _bisect_right(cdf[s], length[s], _uniform(state))]
            else:
                best, k = q[s, 0], 1  # max(), the first index of it and its count, in one pass
                ties[0] = 0
                for b in range(1, n_actions):
                    if q[s, b] > best:
                        best, k = q[s, b], 1
                        ties[0] = b
                    elif q[s, b] == best:
                        ties[k] = b
                        k += 1
                a = ties[0]
                if k > 1:
                    v = (u - eps) / (1.0 - eps)
                    pick = int(v * k)
                    if tie_break:
                        asked[s] += 1
                        low, high, total_weight = np.inf, -np.inf, 0.0
                        for j in range(k):
                            weights[j] = means[s, ties[j]]
                            low, high = min(low, weights[j]), max(high, weights[j])
                            total_weight += weights[j]
                        if high != low:
                            running, pick = 0.0, k
                            for j in range(k):
                                running += weights[j]
                                if running / total_weight > v:
                                    pick = j
                                    break
                            pick = min(pick, k - 1)
                    a = ties[pick]
            s2 = next_state[s, a]
            r = reward[s, a]
            done = terminal[s2]
            if done:
                target = r
            else:
                nxt = q[s2, 0]
                for b in range(1, n_actions):
                    nxt = max(nxt, q[s2, b])
                target = r + gamma * nxt
            q[s, a] += lr * (target - q[s, a])
            total += r
            s = s2
            if done:
                break
        returns[episode], steps_taken[episode] = total, steps
        terminated[episode], last_reward[episode] = done, r
    return returns, steps_taken, terminated, last_reward, explored, asked, visits
