"""Read a small npz (a stored delta) in ~1/5 of `np.load`'s time.

`np.load` spends ~300 us on a four-member delta, mostly in `zipfile` objects and in
`ast.literal_eval` of each .npy header; an import of 200,000 contributions decodes as many.
This reader walks the zip's local headers with `struct`, inflates with `zlib`, checks each
CRC, and reads the .npy header (the dict numpy writes) with a regular expression. Anything it
does not recognise (a data descriptor, encryption, another header layout) goes to `np.load`,
so it is never less strict than numpy: it only answers the common case faster.
"""

import io
import re
import struct
import zlib

import numpy as np

LOCAL_HEADER = struct.Struct("<4sHHHHHIIIHH")
LOCAL_SIGNATURE = b"PK\x03\x04"
ZIP64_EXTRA = 0x0001
DATA_DESCRIPTOR_FLAG = 0x08
ENCRYPTED_FLAG = 0x01
NPY_MAGIC = b"\x93NUMPY\x01\x00"
NPY_HEADER = re.compile(
    rb"\{'descr': '([<>|=][A-Za-z]\d*)', 'fortran_order': False, 'shape': \((\d*),?\), \} *\n"
)


class _Unusual(Exception):
    """The archive is not in the layout this reader knows: np.load decides."""


def _zip64_sizes(extra: bytes) -> tuple[int, int]:
    position = 0
    while position + 4 <= len(extra):
        tag, size = struct.unpack_from("<HH", extra, position)
        if tag == ZIP64_EXTRA and size >= 16:
            uncompressed, compressed = struct.unpack_from("<QQ", extra, position + 4)
            return compressed, uncompressed
        position += 4 + size
    raise _Unusual


def _members(blob: bytes) -> dict[str, bytes]:
    members: dict[str, bytes] = {}
    position = 0
    while blob.startswith(LOCAL_SIGNATURE, position):
        _, _, flags, method, _, _, crc, compressed, uncompressed, name_length, extra_length = (
            LOCAL_HEADER.unpack_from(blob, position)
        )
        if flags & (DATA_DESCRIPTOR_FLAG | ENCRYPTED_FLAG) or method not in (0, 8):
            raise _Unusual
        start = position + LOCAL_HEADER.size
        name = blob[start : start + name_length].decode("ascii")
        extra = blob[start + name_length : start + name_length + extra_length]
        if 0xFFFFFFFF in (compressed, uncompressed):
            compressed, uncompressed = _zip64_sizes(extra)
        data_start = start + name_length + extra_length
        data = blob[data_start : data_start + compressed]
        if len(data) != compressed:
            raise _Unusual
        if method == 8:
            inflater = zlib.decompressobj(-15)
            data = inflater.decompress(data, uncompressed + 1)
        if len(data) != uncompressed or zlib.crc32(data) != crc or name in members:
            raise _Unusual
        members[name] = data
        position = data_start + compressed
    if not members:
        raise _Unusual
    return members


def _array(data: bytes) -> np.ndarray:
    if not data.startswith(NPY_MAGIC):
        raise _Unusual
    (header_length,) = struct.unpack_from("<H", data, 8)
    match = NPY_HEADER.fullmatch(data, 10, 10 + header_length)
    if match is None:
        raise _Unusual
    dtype = np.dtype(match.group(1).decode())
    if dtype.hasobject:
        raise _Unusual
    count = int(match.group(2)) if match.group(2) else None
    if count is None:
        raise _Unusual  # 0-d arrays: not a delta member
    offset = 10 + header_length
    if len(data) - offset != count * dtype.itemsize:
        raise _Unusual
    return np.frombuffer(data, dtype=dtype, offset=offset).copy()


def load_1d(blob: bytes) -> dict[str, np.ndarray]:
    """Every member of an npz of 1-D arrays, by name without `.npy`, no pickle."""
    try:
        members = _members(blob)
        if not all(name.endswith(".npy") for name in members):
            raise _Unusual
        return {name[:-4]: _array(data) for name, data in members.items()}
    except (_Unusual, UnicodeDecodeError, struct.error, zlib.error):
        with np.load(io.BytesIO(blob), allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
