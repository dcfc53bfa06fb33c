"""A change of counts as the store keeps it: sparse cells, and their npz bytes (ledger rows,
checkpoints and exports all hold a delta this way)."""

import bisect
import io
import zipfile
from dataclasses import dataclass

import numpy as np

from . import npz_fast
from .key_arrays import ASCII, ENDS, UTF8, loaded_keys, stored_keys

DELTA_COMPRESSLEVEL = 1


#: The npz member the key index is stored under (ledger rows, checkpoints, exports).
STORED_INDEX = "key_index"


@dataclass(frozen=True)
class Delta:
    """Counts to add, one row per distinct (observation, action), sorted by key then action."""

    keys: np.ndarray  # str, distinct observation keys, sorted
    key_index: np.ndarray  # int, row -> index into keys
    action: np.ndarray  # int, row -> action index
    count: np.ndarray  # float, row -> amount added

    @property
    def n_cells(self) -> int:
        return int(self.count.shape[0])

    def row_keys(self) -> np.ndarray:
        return self.keys[self.key_index]

    def negated(self) -> "Delta":
        return Delta(self.keys, self.key_index, self.action, -self.count)

    def to_bytes(self, narrow_keys: bool = False) -> bytes:
        """An npz, deflated at level 1: numpy's default level took 7x as long (0.43 s for
        250k keys) to save 12% of the size. `narrow_keys`: ASCII keys one byte a character
        (`stored_keys`; checkpoints only: ledger rows and exports keep the format others read)."""
        buffer = io.BytesIO()
        arrays = {
            **stored_keys(self.keys, narrow=narrow_keys),
            STORED_INDEX: self.key_index,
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

    @classmethod
    def cells_from_bytes(cls, blob: bytes, wanted: np.ndarray) -> "Delta":
        """Only the cells of the `wanted` keys (sorted, distinct), in the delta's order: what a
        look-up of a few keys needs of a large delta, without building its every key."""
        data = npz_fast.load_1d(blob)
        found, keys = _wanted_positions(data, wanted)
        index = np.full(_n_keys(data), -1, dtype=np.int64)
        index[found] = np.arange(found.shape[0])
        rows = index[data[STORED_INDEX]]
        inside = rows >= 0
        return cls(keys, rows[inside].astype(np.int32), data["action"][inside], data["count"][inside])


def _n_keys(data: dict[str, np.ndarray]) -> int:
    if "keys" in data:
        return int(data["keys"].shape[0])
    return int(data[ENDS].shape[0]) if UTF8 in data else int(data[ASCII].shape[0])


def _wanted_positions(data: dict[str, np.ndarray], wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the `wanted` keys the delta holds are among its keys, and those keys. UTF-8 keys
    are searched as bytes (their order is the keys' code point order), so only the few found
    are decoded."""
    if "keys" in data or UTF8 not in data:
        stored = loaded_keys(data)
        position = np.searchsorted(stored, wanted)
        known = position < stored.shape[0]
        known[known] = stored[position[known]] == wanted[known]
        return position[known], wanted[known]
    raw, ends = data[UTF8].tobytes(), data[ENDS].astype(np.int64)
    if ends.size and (ends[-1] != len(raw) or (np.diff(ends, prepend=0) < 0).any()):
        raise ValueError("keys_end does not divide keys_utf8")
    starts = np.concatenate(([0], ends[:-1]))

    def stored_key(i: int) -> bytes:
        return raw[int(starts[i]) : int(ends[i])]

    found: list[int] = []
    for key in wanted.tolist():
        encoded = key.encode()
        i = bisect.bisect_left(range(ends.size), encoded, key=stored_key)
        if i < ends.size and stored_key(i) == encoded:
            found.append(i)
    keys = np.empty(len(found), dtype=object)
    keys[:] = [stored_key(i).decode() for i in found]
    return np.array(found, dtype=np.int64), keys
