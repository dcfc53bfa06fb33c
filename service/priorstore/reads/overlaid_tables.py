"""A counts table moved forward by the writes since it was read, without copying it.

The keys those writes touched are kept apart with their counts now, and a look-up searches
them after the table: one write's move costs its own cells, not the table's size (inserting
a new key into a sorted table of 1e5 keys copies the table). The counts are added one write
at a time, in the order the writes came, as the counts table adds them, so a look-up answers
what the database would, to the bit.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..store.counts import ZERO_TOLERANCE
from ..store.delta import Delta
from ..store.key_arrays import key_array
from .history import CountsTable, positions


@dataclass(frozen=True)
class OverlaidTable:
    """`base` as read at some version, and every key a write has touched since (`changed`):
    its counts now, all zero when the writes took every cell of it away."""

    base: CountsTable
    changed: CountsTable

    @classmethod
    def of(cls, base: CountsTable) -> "OverlaidTable":
        return cls(base, CountsTable.empty(base.counts.shape[1]))

    @property
    def n_changed(self) -> int:
        return int(self.changed.keys.shape[0])

    def lookup(self, keys: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Counts (len(keys) x A) and which keys have any, as `counts_for_keys`."""
        wanted = key_array(keys)
        counts, known = self.base.lookup_array(wanted)
        if self.n_changed:
            at, changed = positions(self.changed.keys, wanted)
            rows = self.changed.counts[at[changed]]
            counts[changed] = rows
            known[changed] = rows.any(axis=1)
        return counts, known

    def moved(self, steps: Sequence[tuple[Delta, int]]) -> "OverlaidTable":
        """This table after each (delta, sign) in turn: a sign of -1 takes the delta away, and
        then drops its keys' cells left within tolerance of zero (`counts.remove_delta`)."""
        if not steps:
            return self
        touched = np.unique(np.concatenate([delta.keys for delta, _ in steps]))
        at, known = positions(self.changed.keys, touched)
        fresh = touched[~known]  # keys no write touched before: their counts come from the base
        fresh_counts, _ = self.base.lookup_array(fresh)
        dtype = np.result_type(self.changed.keys.dtype, fresh.dtype)  # a wider key is not cut
        keys = np.insert(self.changed.keys.astype(dtype), at[~known], fresh)
        counts = np.insert(self.changed.counts, at[~known], fresh_counts, axis=0)  # a copy: others read it
        for delta, sign in steps:
            rows = np.searchsorted(keys, delta.keys)
            np.add.at(
                counts, (rows[delta.key_index], delta.action), delta.count if sign > 0 else -delta.count
            )
            if sign < 0:
                block = counts[rows]
                block[np.abs(block) < ZERO_TOLERANCE] = 0.0
                counts[rows] = block
        return OverlaidTable(self.base, CountsTable(keys, counts))
