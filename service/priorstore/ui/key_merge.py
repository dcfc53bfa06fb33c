"""Where the keys of two sorted tables meet, for the diff of two reads.

Comparing two numpy strings loops over their characters, and keys of one encoder share a
prefix ("state.v1:") that every comparison walks again: merging 5e5 keys into 1e6 by a
stable sort of both end to end copied and compared 1.5e6 strings three times (about half
a second on a loaded machine; a binary search of one in the other, 0.8 s). When what
follows the prefix common to both tables is at most 8 characters below U+0100, each key is
instead one integer: those characters as bytes, big-endian, zero-padded as numpy pads a
string, so that integers order as their keys do and are equal only when the keys are. The
two tables then meet by a binary search of integers, row by row of each (live rows of
`main`, and `side`), without first putting either's rows in one key order, and the codes
order the keys for the diff's ties as their places in the union would. Other keys are
merged as strings.

A big table's keys are encoded once (15-30 ms for a million) and their codes kept while the
table is (`_KeptCodes`): the live table shares its keys between versions, and a past read
those of the checkpoint it was moved from.
"""

import weakref
from collections import OrderedDict
from dataclasses import dataclass
from threading import RLock

import numpy as np

from .split_tables import SplitTable

#: Characters after the common prefix that one 64-bit integer holds.
WORD = 8
#: Keys from which an array's codes are kept (fewer encode in well under a millisecond).
KEPT_FROM = 65_536
#: The most bytes of codes kept (8 a key: the live table's and a few checkpoints').
KEPT_CODES_BYTES = 64 * 1024 * 1024


@dataclass(frozen=True)
class Merged:
    """Two sorted arrays of distinct keys, merged: each key's place in their sorted union,
    and each key of the first's row in the second (-1 where the second lacks it)."""

    place_first: np.ndarray
    place_second: np.ndarray
    match: np.ndarray


@dataclass(frozen=True)
class Meeting:
    """Where the live rows of two split tables meet. Rows are numbered as `key_at` numbers
    them (main's, then side's after n_main), in `first` and `second`: the tables given, or,
    for keys merged as strings, each merged into one sorted table. An order is a number per
    row that orders as the rows' keys do among the keys of both (its code, or its place)."""

    first: SplitTable
    second: SplitTable
    rows_first: np.ndarray  # every live row of the first
    order_first: np.ndarray
    match: np.ndarray  # per rows_first: the second's row of that key, or -1
    only_second: np.ndarray  # the second's live rows whose keys the first lacks
    order_only_second: np.ndarray


def meeting(first: SplitTable, second: SplitTable) -> Meeting:
    """Where two split tables' live rows meet (see `Meeting`)."""
    codes = order_codes(first.main.keys, first.side.keys, second.main.keys, second.side.keys)
    if codes is None:
        return _meeting_as_strings(SplitTable.of(first.merged()), SplitTable.of(second.merged()))
    first_main, first_side, second_main, second_side = codes
    main_rows = np.flatnonzero(~first.dead) if first.n_dead else np.arange(first.n_main)
    rows_first = np.concatenate([main_rows, first.n_main + np.arange(first_side.shape[0])])
    order_first = np.concatenate([first_main[main_rows] if first.n_dead else first_main, first_side])
    match = _found(order_first, second_main, second, second_side)
    alive = np.ones(second.n_main + second_side.shape[0], dtype=bool)
    if second.n_dead:
        alive[: second.n_main] = ~second.dead
    alive[match[match >= 0]] = False
    only_second = np.flatnonzero(alive)
    return Meeting(
        first,
        second,
        rows_first,
        order_first,
        match,
        only_second,
        _at_rows(second_main, second_side, only_second),
    )


def _found(codes: np.ndarray, main: np.ndarray, table: SplitTable, side: np.ndarray) -> np.ndarray:
    """Each code's live row in `table` (whose main and side keys have codes `main`, `side`),
    or -1. A key is in main or side, never both (side holds only keys main lacks)."""
    if main.shape[0]:
        match = np.searchsorted(main, codes)
        np.minimum(match, main.shape[0] - 1, out=match)
        found = main[match] == codes
        if table.n_dead:
            found &= ~table.dead[match]
        rest = np.flatnonzero(~found)
        match[rest] = -1
    else:
        match, rest = np.full(codes.shape[0], -1, dtype=np.int64), np.arange(codes.shape[0])
    if side.shape[0] and rest.shape[0]:
        at = np.minimum(np.searchsorted(side, codes[rest]), side.shape[0] - 1)
        found = side[at] == codes[rest]
        match[rest[found]] = main.shape[0] + at[found]
    return match


def _at_rows(main: np.ndarray, side: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Values per row numbered over main's rows, then side's."""
    if not side.shape[0]:
        return main[rows]
    values = np.take(main, np.minimum(rows, main.shape[0] - 1)) if main.shape[0] else side[rows]
    in_side = np.flatnonzero(rows >= main.shape[0])
    values[in_side] = side[rows[in_side] - main.shape[0]]
    return values


def _meeting_as_strings(first: SplitTable, second: SplitTable) -> Meeting:
    """Two tables of one sorted main each (no dead rows, no side), merged as strings."""
    found = merged(first.main.keys, second.main.keys)
    hit = np.zeros(second.n_main, dtype=bool)
    hit[found.match[found.match >= 0]] = True
    only_second = np.flatnonzero(~hit)
    return Meeting(
        first,
        second,
        np.arange(first.n_main),
        found.place_first,
        found.match,
        only_second,
        found.place_second[only_second],
    )


def order_codes(*arrays: np.ndarray) -> list[np.ndarray] | None:
    """Each key of every array (each sorted) as an integer in the keys' order (see above), or
    None when the keys after the prefix common to all of them do not fit one."""
    if any(a.dtype.kind != "U" for a in arrays) or not any(a.size for a in arrays):
        return None
    width = max(a.itemsize for a in arrays) // 4
    # Every key of a sorted array lies between its first and last, so shares their prefix.
    ends = np.concatenate([_points(a[[0, -1]], width) for a in arrays if a.shape[0]])
    differs = np.flatnonzero((ends != ends[0]).any(axis=0))
    prefix = int(differs[0]) if differs.size else width
    if width - prefix > WORD:
        return None
    codes = [_kept_codes.of(a, prefix) for a in arrays]
    return None if any(c is None for c in codes) else codes  # type: ignore[return-value]


def _points(keys: np.ndarray, width: int) -> np.ndarray:
    """The keys' code points, one row each, zero-padded to `width`."""
    points = np.zeros((keys.shape[0], width), dtype=np.uint32)
    points[:, : keys.itemsize // 4] = np.ascontiguousarray(keys).view(np.uint32).reshape(keys.shape[0], -1)
    return points


def _codes(keys: np.ndarray, prefix: int) -> np.ndarray | None:
    """The keys' characters after `prefix` (at most WORD of them: the caller checks) as
    big-endian integers, zero-padded; None if one is past U+00FF."""
    points = np.ascontiguousarray(keys).view(np.uint32).reshape(keys.shape[0], keys.itemsize // 4)
    tail = points[:, prefix : prefix + WORD]
    if tail.size and int(tail.max()) > 0xFF:
        return None
    raw = np.zeros((keys.shape[0], WORD), dtype=np.uint8)
    raw[:, : tail.shape[1]] = tail
    return raw.view(">u8").ravel().astype(np.uint64)


class _KeptCodes:
    """The codes of big key arrays, by the array (while it lives) and the prefix they are
    after, least recently used out first past KEPT_CODES_BYTES. Key arrays are never written
    in place (a change makes a new table), so an array's codes never go stale."""

    def __init__(self) -> None:
        self._kept: OrderedDict[tuple[int, int], tuple[weakref.ref[np.ndarray], np.ndarray | None]] = (
            OrderedDict()
        )
        self._bytes = 0
        # Reentrant: a key array freed while the lock is held (a collection) calls `_forget`.
        self._lock = RLock()

    def of(self, keys: np.ndarray, prefix: int) -> np.ndarray | None:
        if keys.shape[0] < KEPT_FROM:
            return _codes(keys, prefix)
        name = (id(keys), prefix)
        with self._lock:
            found = self._kept.get(name)
            if found is not None and found[0]() is keys:
                self._kept.move_to_end(name)
                return found[1]
        codes = _codes(keys, prefix)
        with self._lock:
            self._drop(name)
            self._kept[name] = (weakref.ref(keys, lambda _: self._forget(name)), codes)
            self._bytes += _nbytes(codes)
            while self._bytes > KEPT_CODES_BYTES:
                self._drop(next(iter(self._kept)))
        return codes

    def _forget(self, name: tuple[int, int]) -> None:
        with self._lock:
            found = self._kept.get(name)
            if found is not None and found[0]() is None:  # not a newer array of the same id
                self._drop(name)

    def _drop(self, name: tuple[int, int]) -> None:
        found = self._kept.pop(name, None)
        if found is not None:
            self._bytes -= _nbytes(found[1])


def _nbytes(codes: np.ndarray | None) -> int:
    return 0 if codes is None else int(codes.nbytes)


_kept_codes = _KeptCodes()


def merged(first: np.ndarray, second: np.ndarray) -> Merged:
    """Two sorted arrays of distinct keys merged as strings."""
    _, place_first, place_second = sorted_union(first, second)
    second_at = np.full(first.shape[0] + second.shape[0], -1, dtype=np.int64)
    second_at[place_second] = np.arange(second.shape[0])
    return Merged(place_first, place_second, second_at[place_first])


def sorted_union(first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sorted union of two sorted arrays of distinct keys, as where each of its keys is in
    `first` then `second` end to end (the union itself is that array taken at these), and
    where each array's keys sit in it. A stable sort of the two end to end merges two runs in
    linear time (60 ms for 1.5e6 keys on a quiet machine), where a binary search of one in the
    other compared strings 20 times a key (0.9 s)."""
    both = np.concatenate([first, second])
    order = np.argsort(both, kind="stable")  # a key in both: the first's copy just before
    ordered = both[order]
    starts = np.ones(both.shape[0], dtype=bool)
    np.not_equal(ordered[1:], ordered[:-1], out=starts[1:])
    rows = np.empty(both.shape[0], dtype=np.int64)
    rows[order] = np.cumsum(starts) - 1
    return order[starts], rows[: first.shape[0]], rows[first.shape[0] :]
