"""A change of counts as the store keeps it: sparse cells, and their npz bytes (ledger rows,
checkpoints and exports all hold a delta this way)."""

import io
import zipfile
from dataclasses import dataclass

import numpy as np

from . import npz_fast
from .key_arrays import loaded_keys, stored_keys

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

    def to_bytes(self) -> bytes:
        """An npz, deflated at level 1: numpy's default level took 7x as long (0.43 s for
        250k keys) to save 12% of the size."""
        buffer = io.BytesIO()
        arrays = {
            **stored_keys(self.keys),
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
