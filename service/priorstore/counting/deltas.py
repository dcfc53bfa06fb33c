"""The counting rules (docs/design.md, "The math"), vectorised: contributions become sparse count
deltas."""

from typing import Literal

import numpy as np

from ..store.delta import Delta

#: How tied maxima of a Q row share its weight: split it, each gets it all, or the first only.
TiePolicy = Literal["split", "all", "first"]
#: How a trajectory counts: each distinct (observation, action) once, or every step.
TrajectoryMode = Literal["presence", "visits"]
#: Weights and pseudocounts: positive, finite, and small enough that sums stay finite.
MAX_AMOUNT = 1e12
TIE_RELATIVE_TOLERANCE = 1e-9
DENSE_CELLS_PER_ROW = 4  # use a dense bincount while the cell grid is at most this per row
DENSE_CELLS_FLOOR = 1 << 16


def _aggregate(
    keys: np.ndarray, key_index: np.ndarray, action: np.ndarray, amount: np.ndarray, n_actions: int
) -> Delta:
    """Sum amounts per (key, action) cell, then drop unused keys.

    When the K x A grid of cells is not much larger than the rows, a dense bincount needs no
    sort at all; otherwise one sort of the integer cells does.
    """
    flat = key_index.astype(np.int64) * n_actions + action.astype(np.int64)
    n_cells = int(keys.shape[0]) * n_actions
    if n_cells <= DENSE_CELLS_PER_ROW * flat.shape[0] + DENSE_CELLS_FLOOR:
        dense = np.bincount(flat, weights=amount, minlength=n_cells)
        cells = np.flatnonzero(np.bincount(flat, minlength=n_cells))
        sums = dense[cells]
    else:
        cells, inverse = np.unique(flat, return_inverse=True)
        sums = np.bincount(inverse, weights=amount, minlength=cells.shape[0])
    used, compact_index = np.unique(cells // n_actions, return_inverse=True)
    return Delta(
        keys=keys[used],
        key_index=compact_index.astype(np.int32),
        action=(cells % n_actions).astype(np.int32),
        count=sums.astype(np.float64),
    )


def tied_actions(q: np.ndarray) -> np.ndarray:
    """Boolean S x A mask of the actions within tolerance of each row's maximum."""
    row_max = q.max(axis=1, keepdims=True)
    tolerance = TIE_RELATIVE_TOLERANCE * np.maximum(1.0, np.abs(row_max))
    return q >= row_max - tolerance


def q_function_delta(
    keys: np.ndarray, key_index: np.ndarray, q: np.ndarray, weight: float, tie_policy: str
) -> Delta:
    """The argmax action of each row gets `weight`; ties follow the domain's tie policy."""
    n_actions = q.shape[1]
    tied = tied_actions(q)
    if tie_policy == "first":
        rows = np.arange(q.shape[0])
        actions = tied.argmax(axis=1)
        amount = np.full(rows.shape[0], weight, dtype=np.float64)
    else:
        rows, actions = np.nonzero(tied)
        if tie_policy == "split":
            amount = weight / tied.sum(axis=1)[rows]
        else:
            amount = np.full(rows.shape[0], weight, dtype=np.float64)
    return _aggregate(keys, key_index[rows], actions, amount, n_actions)


def trajectory_delta(
    keys: np.ndarray,
    trajectory_id: np.ndarray,
    key_index: np.ndarray,
    action: np.ndarray,
    weight: float,
    mode: str,
    n_actions: int,
) -> Delta:
    """`presence` counts each distinct (o, a) once per trajectory; `visits` counts each step.

    Steps with action -1 (a final step with no action) count nothing.
    """
    acted = action >= 0
    trajectory_id, key_index, action = trajectory_id[acted], key_index[acted], action[acted]
    if mode == "presence":
        n_keys = max(int(keys.shape[0]), 1)
        step_cell = (
            trajectory_id.astype(np.int64) * n_keys + key_index.astype(np.int64)
        ) * n_actions + action.astype(np.int64)
        _, first = np.unique(step_cell, return_index=True)
        key_index, action = key_index[first], action[first]
    amount = np.full(key_index.shape[0], weight, dtype=np.float64)
    return _aggregate(keys, key_index, action, amount, n_actions)


def sum_deltas(deltas: list[Delta], n_actions: int) -> Delta:
    """The total of many deltas (used to check the counts against the ledger)."""
    if not deltas:
        empty = np.array([], dtype=str)
        return Delta(empty, np.array([], np.int32), np.array([], np.int32), np.array([]))
    row_keys = np.concatenate([d.row_keys() for d in deltas])
    keys, key_index = np.unique(row_keys, return_inverse=True)
    action = np.concatenate([d.action for d in deltas])
    amount = np.concatenate([d.count for d in deltas])
    return _aggregate(keys, key_index, action, amount, n_actions)


def restricted(delta: Delta, wanted: np.ndarray) -> Delta:
    """The cells of `delta` whose key is one of `wanted` (sorted, distinct)."""
    position = np.searchsorted(wanted, delta.keys)
    inside = position < wanted.shape[0]
    inside[inside] = wanted[position[inside]] == delta.keys[inside]
    rows = inside[delta.key_index]
    return Delta(delta.keys, delta.key_index[rows], delta.action[rows], delta.count[rows])
