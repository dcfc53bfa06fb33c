"""Exact optimal Q-functions of known tasks: the training policies that feed the prior store."""

from __future__ import annotations

import numpy as np


def value_iteration(
    next_state: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    prob: np.ndarray | None = None,
    gamma: float = 0.95,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> np.ndarray:
    """Optimal Q[S, A] of a deterministic or stochastic MDP, by vectorised Bellman backups.

    Deterministic (``prob`` None, ``[S, A]`` arrays): ``Q(s, a) = r(s, a) + gamma V(s')``.
    Stochastic (``[S, A, K]`` arrays and ``prob``): ``Q(s, a) = sum_k p_k (r_k + gamma V(s'_k))``.
    ``V = 0`` on terminal states: entering one ends the episode, so nothing is bootstrapped
    beyond it. ``value_iteration(*model)`` takes a ``TabularModel`` of either kind. Iterates
    until the largest change is below ``tol``.
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError("gamma must be in [0, 1)")
    next_state = np.asarray(next_state)
    reward = np.asarray(reward, dtype=np.float64)
    alive = ~np.asarray(terminal, dtype=bool)
    p = None if prob is None else np.asarray(prob, dtype=np.float64)

    def backup(v: np.ndarray) -> np.ndarray:
        q = reward + gamma * v[next_state]
        return q if p is None else (p * q).sum(axis=-1)

    v = np.zeros(len(alive))
    for _ in range(max_iter):
        v_new = np.where(alive, backup(v).max(axis=1), 0.0)
        if np.max(np.abs(v_new - v)) < tol:
            return backup(v_new)
        v = v_new
    raise RuntimeError(f"value iteration did not converge in {max_iter} iterations")


def policy_return(
    next_state: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    prob: np.ndarray | None,
    policy: np.ndarray,
    horizon: int,
) -> np.ndarray:
    """Expected undiscounted return per start state of a deterministic ``policy[S]`` within
    ``horizon`` steps (the episode limit), by ``horizon`` backups of its value."""
    states = np.arange(len(policy))
    ns, rw = np.asarray(next_state)[states, policy], np.asarray(reward, dtype=np.float64)[states, policy]
    alive = ~np.asarray(terminal, dtype=bool)
    p = None if prob is None else np.asarray(prob, dtype=np.float64)[states, policy]
    v = np.zeros(len(policy))
    for _ in range(horizon):
        q = rw + np.where(alive[ns], v[ns], 0.0)
        v = q if p is None else (p * q).sum(axis=-1)
    return v
