"""The counting rules of DESIGN.md, vectorised: submissions become sparse count deltas."""

import io
import zipfile
from dataclasses import dataclass
from typing import Literal

import numpy as np

from . import npz_fast
from .key_arrays import loaded_keys, stored_keys

#: How tied maxima of a Q row share its weight: split it, each gets it all, or the first only.
TiePolicy = Literal["split", "all", "first"]
#: How a trajectory counts: each distinct (observation, action) once, or every step.
TrajectoryMode = Literal["presence", "visits"]
TIE_RELATIVE_TOLERANCE = 1e-9
DENSE_CELLS_PER_ROW = 4  # use a dense bincount while the cell grid is at most this per row
DENSE_CELLS_FLOOR = 1 << 16
DELTA_COMPRESSLEVEL = 1
#: The name `obs_index` is stored under in delta npz blobs (ledger rows, checkpoints, exports).
STORED_INDEX = "key_index"


@dataclass(frozen=True)
class Delta:
    """Counts to add, one row per distinct (observation, action), sorted by key then action."""

    keys: np.ndarray  # str, distinct observation keys, sorted
    obs_index: np.ndarray  # int, row -> index into keys (stored as STORED_INDEX)
    action: np.ndarray  # int, row -> action index
    count: np.ndarray  # float, row -> amount added

    @property
    def n_cells(self) -> int:
        return int(self.count.shape[0])

    def row_observations(self) -> np.ndarray:
        return self.keys[self.obs_index]

    def negated(self) -> "Delta":
        return Delta(self.keys, self.obs_index, self.action, -self.count)

    def to_bytes(self) -> bytes:
        """An npz, deflated at level 1: numpy's default level took 7x as long (0.43 s for
        250k keys) to save 12% of the size."""
        buffer = io.BytesIO()
        arrays = {
            **stored_keys(self.keys),
            STORED_INDEX: self.obs_index,
            "action": self.action,
            "count": self.count,
        }
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=DELTA_COMPRESSLEVEL) as archive:
            for name, array in arrays.items():
                with archive.open(f"{name}.npy", "w", force_zip64=True) as entry:
                    np.lib.format.write_array(entry, np.asarray(array), allow_pickle=False)
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, blob: bytes) -> "Delta":
        data = npz_fast.load_1d(blob)
        return cls(loaded_keys(data), data[STORED_INDEX], data["action"], data["count"])


def _aggregate(
    keys: np.ndarray, obs_index: np.ndarray, action: np.ndarray, amount: np.ndarray, n_actions: int
) -> Delta:
    """Sum amounts per (key, action) cell, then drop unused keys.

    When the K x A grid of cells is not much larger than the rows, a dense bincount needs no
    sort at all; otherwise one sort of the integer cells does.
    """
    flat = obs_index.astype(np.int64) * n_actions + action.astype(np.int64)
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
        obs_index=compact_index.astype(np.int32),
        action=(cells % n_actions).astype(np.int32),
        count=sums.astype(np.float64),
    )


def tied_actions(q: np.ndarray) -> np.ndarray:
    """Boolean S x A mask of the actions within tolerance of each row's maximum."""
    row_max = q.max(axis=1, keepdims=True)
    tolerance = TIE_RELATIVE_TOLERANCE * np.maximum(1.0, np.abs(row_max))
    return q >= row_max - tolerance


def q_function_delta(
    keys: np.ndarray, obs_index: np.ndarray, q: np.ndarray, weight: float, tie_policy: str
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
    return _aggregate(keys, obs_index[rows], actions, amount, n_actions)


def trajectory_delta(
    keys: np.ndarray,
    trajectory_id: np.ndarray,
    obs_index: np.ndarray,
    action: np.ndarray,
    weight: float,
    mode: str,
    n_actions: int,
) -> Delta:
    """`presence` counts each distinct (o, a) once per trajectory; `visits` counts each step.

    Steps with action -1 (a final step with no action) count nothing.
    """
    acted = action >= 0
    trajectory_id, obs_index, action = trajectory_id[acted], obs_index[acted], action[acted]
    if mode == "presence":
        n_keys = max(int(keys.shape[0]), 1)
        step_cell = (
            trajectory_id.astype(np.int64) * n_keys + obs_index.astype(np.int64)
        ) * n_actions + action.astype(np.int64)
        _, first = np.unique(step_cell, return_index=True)
        obs_index, action = obs_index[first], action[first]
    amount = np.full(obs_index.shape[0], weight, dtype=np.float64)
    return _aggregate(keys, obs_index, action, amount, n_actions)


def sum_deltas(deltas: list[Delta], n_actions: int) -> Delta:
    """The total of many deltas (used to check the counts against the ledger)."""
    if not deltas:
        empty = np.array([], dtype=str)
        return Delta(empty, np.array([], np.int32), np.array([], np.int32), np.array([]))
    row_observations = np.concatenate([d.row_observations() for d in deltas])
    keys, obs_index = np.unique(row_observations, return_inverse=True)
    action = np.concatenate([d.action for d in deltas])
    amount = np.concatenate([d.count for d in deltas])
    return _aggregate(keys, obs_index, action, amount, n_actions)


# The Dirichlet side: what the counts mean as a prior.
def dirichlet_rows(alpha: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """theta ~ Dir(alpha) for every row at once, by normalised Gamma draws.

    `Generator.dirichlet` takes one alpha vector per call; normalising independent
    Gamma(alpha_a, 1) draws is the same distribution, for every row in one call. Rows whose
    draws all underflow (tiny alpha) fall back to `Generator.dirichlet`, which handles them.
    """
    gamma = rng.standard_gamma(alpha)
    total = gamma.sum(axis=1, keepdims=True)
    for row in np.flatnonzero(total[:, 0] <= 0):
        gamma[row] = rng.dirichlet(alpha[row])
        total[row] = 1.0
    return gamma / total


def transform(alpha: np.ndarray, mode: str, seed: int | None) -> np.ndarray:
    """What a prior read answers for alpha rows: alpha itself, the Dirichlet mean, or a draw."""
    if mode == "alpha":
        return alpha
    if mode == "mean":
        return alpha / alpha.sum(axis=1, keepdims=True)
    return dirichlet_rows(alpha, np.random.default_rng(seed))
