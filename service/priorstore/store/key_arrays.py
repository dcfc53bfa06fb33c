"""Arrays of observation keys whose memory follows the keys' real size.

numpy's fixed-width strings give every key the width of the longest: one 512-character key
among 200,000 short ones made a 400 MB array where the keys hold 4 MB, and every copy a
read or a sort makes costs as much again. Fixed width is kept while its padding is small
(it sorts and compares fastest); past that, keys are Python strings in an object array.
Stored deltas follow the same rule: fixed-width `keys` as before, or, when that would be
mostly padding, the keys' UTF-8 bytes back to back (`keys_utf8`) with where each one ends
(`keys_end`).
"""

from collections.abc import Mapping, Sequence

import numpy as np

PADDING_SLACK = 1 << 20  # this many characters of padding is never worth an object array
UTF8, ENDS = "keys_utf8", "keys_end"
#: Fixed-width keys that are all ASCII, one byte a character (`stored_keys(narrow=True)`).
ASCII = "keys_ascii"


def padded(width: int, n: int, total: int) -> bool:
    """Whether fixed width (4 bytes a character, `width` each) costs more than twice the keys."""
    return width * n > 2 * total + PADDING_SLACK


def key_array(keys: Sequence[str]) -> np.ndarray:
    """Keys as an array: fixed-width, or objects when one long key would pad all the others."""
    if not keys:
        return np.array([], dtype=str)
    lengths = list(map(len, keys))
    width = max(lengths)
    if padded(width, len(lengths), sum(lengths)):
        array = np.empty(len(keys), dtype=object)
        array[:] = keys
        return array
    return np.asarray(keys, dtype=f"U{width}")  # the width given, numpy need not find it (2x faster)


def key_lengths(keys: np.ndarray) -> np.ndarray:
    """Each key's length in characters, for fixed-width and object arrays alike."""
    if keys.dtype.kind == "O":
        return np.fromiter(map(len, keys), dtype=np.int64, count=keys.size)
    return np.char.str_len(keys)


def stored_keys(keys: np.ndarray, name: str = "keys", narrow: bool = False) -> dict[str, np.ndarray]:
    """The npz members a delta's keys are stored as (and a prior query's npz answer sends its
    observations as): `name`, or `name`_utf8 and `name`_end. `narrow` (a checkpoint, which
    only this store reads): fixed-width ASCII keys as `name`_ascii, one byte a character
    instead of four, which inflates in a quarter of the time (1e6 keys: 33 against 122 ms)."""
    lengths = key_lengths(keys)
    if not keys.size or not padded(int(lengths.max()), keys.size, int(lengths.sum())):
        if narrow and keys.size and keys.dtype.kind == "U" and keys.dtype.itemsize:
            codes = np.ascontiguousarray(keys).view(np.uint32)
            if int(codes.max()) < 128:
                return {f"{name}_ascii": codes.astype(np.uint8).view(f"S{keys.dtype.itemsize // 4}")}
        return {name: keys.astype(str)}
    encoded = [key.encode() for key in keys]
    ends = np.cumsum([len(part) for part in encoded], dtype=np.int64)
    return {f"{name}_utf8": np.frombuffer(b"".join(encoded), dtype=np.uint8), f"{name}_end": ends}


def loaded_keys(members: Mapping[str, np.ndarray]) -> np.ndarray:
    """A stored delta's keys back as an array (a ValueError for bytes that are not UTF-8)."""
    if ASCII in members and "keys" not in members:
        narrowed = members[ASCII]
        if narrowed.dtype.kind != "S" or not narrowed.dtype.itemsize:
            raise ValueError("keys_ascii is not an array of byte strings")
        return narrowed.view(np.uint8).astype(np.uint32).view(f"<U{narrowed.dtype.itemsize}")
    if "keys" in members or UTF8 not in members:
        return members["keys"]
    raw, ends = members[UTF8].tobytes(), members[ENDS].astype(np.int64)
    if ends.size and (ends[-1] != len(raw) or (np.diff(ends, prepend=0) < 0).any()):
        raise ValueError("keys_end does not divide keys_utf8")
    starts = np.concatenate(([0], ends[:-1])).tolist()
    array = np.empty(ends.size, dtype=object)
    array[:] = [raw[start:end].decode() for start, end in zip(starts, ends.tolist(), strict=True)]
    return array
