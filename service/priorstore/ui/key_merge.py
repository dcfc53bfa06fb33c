"""Where the keys of two sorted tables meet, for the diff of two reads.

Comparing two numpy strings loops over their characters, and keys of one encoder share a
prefix ("state.v1:") that every comparison walks again: merging 5e5 keys into 1e6 by a
stable sort of both end to end copied and compared 1.5e6 strings three times (about half
a second on a loaded machine; a binary search of one in the other, 0.8 s). When what
follows the prefix common to both tables is at most 8 characters below U+0100, each key is
instead one integer: those characters as bytes, big-endian, zero-padded as numpy pads a
string, so that integers order as their keys do and are equal only when the keys are. The
merge is then a binary search of integers (tens of milliseconds). Other keys are merged as
strings.
"""

from dataclasses import dataclass

import numpy as np

#: Characters after the common prefix that one 64-bit integer holds.
WORD = 8


@dataclass(frozen=True)
class Merged:
    """Two sorted arrays of distinct keys, merged: each key's place in their sorted union,
    and each key of the first's row in the second (-1 where the second lacks it)."""

    place_first: np.ndarray
    place_second: np.ndarray
    match: np.ndarray


def merged(first: np.ndarray, second: np.ndarray) -> Merged:
    """Two sorted arrays of distinct keys, or of their codes (`order_codes`), merged."""
    if first.dtype.kind != "u":
        return _merged_strings(first, second)
    below = np.searchsorted(second, first)  # how many of the second's sort before each first one
    inside = np.flatnonzero(below < second.shape[0])  # rows, not masks: a third of the time
    found = inside[second[below[inside]] == first[inside]]
    match = np.full(first.shape[0], -1, dtype=np.int64)
    match[found] = below[found]
    equal = np.zeros(first.shape[0], dtype=bool)
    equal[found] = True
    hit = np.zeros(second.shape[0], dtype=bool)
    hit[below[found]] = True
    # A key's place: the keys of either before it, less those of both (counted twice). The
    # first's keys up to the second's j-th are those with at most j of the second's below.
    place_first = np.arange(first.shape[0]) + below - _before(equal)
    up_to = np.cumsum(np.bincount(below, minlength=second.shape[0] + 1)[: second.shape[0]])
    place_second = np.arange(second.shape[0]) + up_to - hit - _before(hit)
    return Merged(place_first, place_second, match)


def _before(flags: np.ndarray) -> np.ndarray:
    """How many flags are set before each one."""
    counted = np.cumsum(flags)
    counted -= flags
    return counted


def order_codes(*arrays: np.ndarray) -> list[np.ndarray] | None:
    """Each key of every array (each sorted) as an integer in the keys' order (see above), or
    None when the keys after the prefix common to all of them do not fit one."""
    if any(a.dtype.kind != "U" for a in arrays) or not any(a.size for a in arrays):
        return None
    width = max(a.itemsize for a in arrays) // 4
    points = [_points(a, width) for a in arrays]
    # Every key of a sorted array lies between its first and last, so shares their prefix.
    ends = np.concatenate([p[[0, -1]] for p in points if p.shape[0]])
    differs = np.flatnonzero((ends != ends[0]).any(axis=0))
    prefix = int(differs[0]) if differs.size else width
    if width - prefix > WORD:
        return None
    tails = [p[:, prefix:] for p in points]
    if any(t.size and int(t.max()) > 0xFF for t in tails):
        return None
    return [_packed(t) for t in tails]


def _points(keys: np.ndarray, width: int) -> np.ndarray:
    """The keys' code points, one row each, zero-padded to `width` (a copy only if narrower)."""
    points = np.ascontiguousarray(keys).view(np.uint32).reshape(keys.shape[0], keys.itemsize // 4)
    if points.shape[1] == width:
        return points
    padded = np.zeros((keys.shape[0], width), dtype=np.uint32)
    padded[:, : points.shape[1]] = points
    return padded


def _packed(tail: np.ndarray) -> np.ndarray:
    """Rows of at most WORD code points below 256 as big-endian integers, zero-padded."""
    raw = np.zeros((tail.shape[0], WORD), dtype=np.uint8)
    raw[:, : tail.shape[1]] = tail
    return raw.view(">u8").ravel().astype(np.uint64)


def _merged_strings(first: np.ndarray, second: np.ndarray) -> Merged:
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
