"""Read an npz answer's members in a fraction of `np.load`'s time.

A 10,000-key query's npz answer took the SDK ~1.2 ms to unpack, most of it not the data:
`zipfile` objects per member, and `ast.literal_eval` (a `compile`) of each .npy header. This
walks the zip's local headers with `struct`, checks each member's CRC, and reads the .npy
header numpy writes with a regular expression. Anything else (compression, a data descriptor,
encryption, another header layout, object arrays) goes to `np.load`, so it is never less
strict than numpy: it only reads the common case faster.
"""

from __future__ import annotations

import io
import re
import struct
import zlib

import numpy as np

LOCAL_HEADER = struct.Struct("<4sHHHHHIIIHH")
LOCAL_SIGNATURE = b"PK\x03\x04"
ZIP64_EXTRA = 0x0001
STORED = 0
FLAGS_UNREAD = 0x08 | 0x01  # a data descriptor, encryption
NPY_MAGIC = b"\x93NUMPY\x01\x00"
NPY_HEADER = re.compile(
    rb"\{'descr': '([<>|=][A-Za-z]\d*)', 'fortran_order': False, 'shape': \(((?:\d+, ?)*\d*)\), \} *\n"
)


class _Unusual(Exception):
    """Not the layout `np.savez` writes: `np.load` decides."""


def load(content: bytes) -> dict[str, np.ndarray]:
    """Every member of an npz, by name without `.npy`, as writable arrays; no pickle."""
    try:
        return {name: _array(data) for name, data in _members(content).items()}
    except (_Unusual, UnicodeDecodeError, ValueError, TypeError, struct.error):
        with np.load(io.BytesIO(content), allow_pickle=False) as data:
            return {name: data[name] for name in data.files}


def _zip64_sizes(extra: bytes) -> tuple[int, int]:
    position = 0
    while position + 4 <= len(extra):
        tag, size = struct.unpack_from("<HH", extra, position)
        if tag == ZIP64_EXTRA and size >= 16:
            uncompressed, compressed = struct.unpack_from("<QQ", extra, position + 4)
            return compressed, uncompressed
        position += 4 + size
    raise _Unusual


def _members(blob: bytes) -> dict[str, memoryview]:
    view = memoryview(blob)
    members: dict[str, memoryview] = {}
    position = 0
    while blob.startswith(LOCAL_SIGNATURE, position):
        _, _, flags, method, _, _, crc, compressed, uncompressed, name_length, extra_length = (
            LOCAL_HEADER.unpack_from(blob, position)
        )
        if flags & FLAGS_UNREAD or method != STORED:
            raise _Unusual
        start = position + LOCAL_HEADER.size
        name = blob[start : start + name_length].decode("ascii")
        extra = blob[start + name_length : start + name_length + extra_length]
        if 0xFFFFFFFF in (compressed, uncompressed):
            compressed, uncompressed = _zip64_sizes(extra)
        data_start = start + name_length + extra_length
        data = view[data_start : data_start + compressed]
        if len(data) != compressed or compressed != uncompressed or zlib.crc32(data) != crc:
            raise _Unusual
        if not name.endswith(".npy") or name[:-4] in members:
            raise _Unusual
        members[name[:-4]] = data
        position = data_start + compressed
    if not members:
        raise _Unusual
    return members


def _array(data: memoryview) -> np.ndarray:
    if bytes(data[: len(NPY_MAGIC)]) != NPY_MAGIC:
        raise _Unusual
    (header_length,) = struct.unpack_from("<H", data, 8)
    offset = 10 + header_length
    match = NPY_HEADER.fullmatch(bytes(data[10:offset]))
    if match is None:
        raise _Unusual
    dtype = np.dtype(match.group(1).decode())
    if dtype.hasobject:
        raise _Unusual
    shape = tuple(int(size) for size in match.group(2).split(b",") if size.strip())
    count = int(np.prod(shape, dtype=np.int64))
    if len(data) - offset != count * dtype.itemsize:
        raise _Unusual
    return np.frombuffer(data, dtype=dtype, count=count, offset=offset).reshape(shape).copy()
