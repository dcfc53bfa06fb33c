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

import random
from collections.abc import Sequence
from importlib.metadata import version
from typing import Any, NamedTuple

import numpy as np

from actionpriors.prior_use import Kept, PriorUsage
from actionpriors.priors import ActionPrior, TableBacked, TablePrior, UniformPrior, uncounted
from actionpriors.tabular import TabularModel

#: Whether the compiled loop can run here: numba (the ``fast`` extra) is installed.
try:
    from numba import njit

    AVAILABLE = True
except ImportError:
    AVAILABLE = False


class Run(NamedTuple):
    """Per episode: its return, steps, whether it terminated and its last reward; and the
    steps taken in each state."""

    returns: np.ndarray
    steps: np.ndarray
    terminated: np.ndarray
    last_reward: np.ndarray
    visits: np.ndarray


def loop_name() -> str:
    """What ``learn_tabular`` runs on here, for a result to record: numba's version or python."""
    return f"numba {version('numba')}" if AVAILABLE else "python"


def _fixed_table(prior: ActionPrior) -> TablePrior | None:
    """The plain `TablePrior` that answers the prior's calls, if one does (a subclass may
    change what ``sample`` does, so only the class itself is read as arrays)."""
    view = prior.table_view() if isinstance(prior, TableBacked) else None
    return view if type(view) is TablePrior else None


def supports(prior: ActionPrior) -> bool:
    """Whether the kernel knows ``prior.sample``: uniform, or a fixed table (a remote prior
    that does not refresh included)."""
    return type(prior) is UniformPrior or _fixed_table(prior) is not None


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
    usage: PriorUsage,
    values: np.ndarray,
    kept: Sequence[Kept | None],
    model: TabularModel,
    keys: Sequence[str],
    starts: list[int],
    limit: int,
    schedule: tuple[np.ndarray, np.ndarray],
    gamma: float,
    rng: random.Random,
) -> Run:
    """Run ``len(starts)`` episodes from these start states, as the learner's Python loop
    runs them with ``usage.act``.

    ``values`` is Q[S, A] (``keys[s]`` is state s's observation key, ``kept[s]`` its pruned
    row's actions) and is learned in place; ``schedule`` is epsilon and the learning rate per
    episode. ``rng`` and the prior's coverage counts move on as the Python loop moves them."""
    table = _fixed_table(usage.prior)
    prior = table if table is not None else usage.prior
    with uncounted(prior):  # the kernel's own look-ups are counted after it
        explore = _explore_arrays(prior, keys, kept)
        means = np.array(
            [prior.probs(k) for k in keys] if usage.ties_by_prior else np.zeros((0, prior.n_actions))
        )
    version_, words, gauss = rng.getstate()
    state = np.array(words, dtype=np.int64)
    returns, steps, done, last, explored, asked, visits = _kernel(
        values,
        model.next_state.astype(np.int64),
        model.reward.astype(np.float64),
        model.terminal.astype(np.bool_),
        np.array(starts, dtype=np.int64),
        *schedule,
        float(gamma),
        int(limit),
        *explore,
        usage.ties_by_prior,
        means,
        state,
    )
    rng.setstate((version_, tuple(state.tolist()), gauss))
    if table is not None:
        explored[[s for s, restricted in enumerate(kept) if restricted is not None]] = 0  # not sample()
        table.add_lookups(keys, explored + asked)
    return Run(returns, steps, done, last, visits)


def _explore_arrays(
    prior: ActionPrior, keys: Sequence[str], kept: Sequence[Kept | None]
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
    """``QLearner.learn_tabular``'s loop with ``PriorUsage.act``; see them for each line's meaning."""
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
