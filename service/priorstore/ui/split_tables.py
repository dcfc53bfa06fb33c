"""A counts table a write changes without copying a million keys.

`CountsTable.changed` merges a write's keys into one sorted table, which copies every key
(80 ms for a million) on each write. A `SplitTable` keeps that big sorted table (`main`) and
shares its keys between versions: a write adds to a copy of its counts (8 ms), leaves a row
that fell to zero in place as dead, and keeps the keys `main` lacks in a small sorted `side`
table. `compacted` merges the two into a new `main` once the side or the dead rows pass
SIDE_ROWS, thousands of writes apart. Its rows hold what `CountsTable.changed` would: the
same change, summed once, added to the same cells.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..counting.deltas import sum_deltas
from ..reads.history import CountsTable, positions
from ..store.counts import ZERO_TOLERANCE
from ..store.delta import Delta
from ..store.key_arrays import key_array

#: The side rows (or dead main rows) past which a live table is merged into one again.
SIDE_ROWS = 65_536


@dataclass(frozen=True)
class SplitTable:
    """Every observation with a non-zero count: the live rows of `main` and all of `side`."""

    main: CountsTable  # sorted; its dead rows are all zero
    dead: np.ndarray  # bool per main row
    n_dead: int
    side: CountsTable  # sorted, keys main lacks, each with a non-zero count

    @classmethod
    def of(cls, table: CountsTable) -> "SplitTable":
        n_actions = table.counts.shape[1]
        return cls(table, np.zeros(table.keys.shape[0], dtype=bool), 0, CountsTable.empty(n_actions))

    @property
    def n_main(self) -> int:
        return int(self.main.keys.shape[0])

    @property
    def n_observations(self) -> int:
        return self.n_main - self.n_dead + int(self.side.keys.shape[0])

    @property
    def nbytes(self) -> int:
        arrays = (self.main.keys, self.main.counts, self.dead, self.side.keys, self.side.counts)
        return sum(int(a.nbytes) for a in arrays)

    @property
    def needs_compaction(self) -> bool:
        return max(self.n_dead, int(self.side.keys.shape[0])) > SIDE_ROWS

    def key_at(self, row: int) -> str:
        """The key of a row numbered over main's rows, then side's (as `LiveSummary` numbers them)."""
        return str(self.main.keys[row] if row < self.n_main else self.side.keys[row - self.n_main])

    def aligned(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Counts (len(keys) x A, zeros where none) and which keys have any."""
        counts = np.zeros((keys.shape[0], self.main.counts.shape[1]))
        main_rows, in_main = positions(self.main.keys, keys)
        in_main[in_main] = ~self.dead[main_rows[in_main]]
        counts[in_main] = self.main.counts[main_rows[in_main]]
        side_rows, in_side = positions(self.side.keys, keys)
        counts[in_side] = self.side.counts[side_rows[in_side]]
        return counts, in_main | in_side

    def lookup(self, keys: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """As `CountsTable.lookup`."""
        return self.aligned(key_array(keys))

    def changed(self, added: Sequence[Delta], removed: Sequence[Delta]) -> "SplitTable":
        """This table plus `added` minus `removed`, cells back within tolerance of zero dropped."""
        if not added and not removed:
            return self
        change = sum_deltas([*added, *(d.negated() for d in removed)], self.main.counts.shape[1])
        position, found = positions(self.main.keys, change.keys)
        in_main = found[change.key_index]
        counts, dead, n_dead = self.main.counts, self.dead, self.n_dead
        if in_main.any():
            counts, dead = counts.copy(), dead.copy()
            rows = position[change.key_index[in_main]]
            np.add.at(counts, (rows, change.action[in_main]), change.count[in_main])
            touched = np.unique(rows)
            block = counts[touched]
            block[np.abs(block) < ZERO_TOLERANCE] = 0.0
            counts[touched] = block
            now_dead = ~block.any(axis=1)
            n_dead += int(now_dead.sum()) - int(dead[touched].sum())
            dead[touched] = now_dead
        side = self.side
        if not in_main.all():
            new_index = np.cumsum(~found) - 1
            outside = ~in_main
            side = side.changed(
                [
                    Delta(
                        change.keys[~found],
                        new_index[change.key_index[outside]].astype(np.int32),
                        change.action[outside],
                        change.count[outside],
                    )
                ],
                [],
            )
        return SplitTable(CountsTable(self.main.keys, counts), dead, n_dead, side)

    def merged_rows(self, main_values: np.ndarray, side_values: np.ndarray) -> np.ndarray:
        """Values per row (main's, side's) in the order of the one sorted table of `merged`."""
        if self.n_dead:
            main_values = main_values[~self.dead]
        if not side_values.shape[0]:
            return main_values
        live_keys = self.main.keys[~self.dead] if self.n_dead else self.main.keys
        position = np.searchsorted(live_keys, self.side.keys)
        dtype = np.result_type(main_values.dtype, side_values.dtype)
        return np.insert(main_values.astype(dtype, copy=False), position, side_values, axis=0)

    def merged(self) -> CountsTable:
        """The one sorted table: what `CountsTable.changed` would have made."""
        return CountsTable(
            self.merged_rows(self.main.keys, self.side.keys),
            self.merged_rows(self.main.counts, self.side.counts),
        )

    def compacted(self) -> "SplitTable":
        return SplitTable.of(self.merged())
