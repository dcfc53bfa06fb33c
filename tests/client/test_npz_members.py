"""The SDK's npz reader gives what `np.load` gives, and hands anything unusual to it."""

import io
import zipfile

import numpy as np
import pytest

from actionpriors.client import npz_members


def _npz(save=np.savez, **arrays: object) -> bytes:
    buffer = io.BytesIO()
    save(buffer, **arrays)
    return buffer.getvalue()


def _loaded(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


ANSWER = {
    "domain": np.asarray("grid", dtype=str),
    "version": np.int64(7),
    "mode": np.asarray("sample", dtype=str),
    "actions": np.asarray(["up", "down", "left", "right"], dtype=str),
    "observations": np.asarray(["k1", "k22", "ünï"], dtype=str),
    "priors": np.random.default_rng(0).random((3, 4)),
    "known": np.array([True, False, True]),
    "excluded": np.array([], dtype=np.int64),
    "half_life": np.float64(12.5),
    "observations_end": np.array([2, 5], dtype=np.int64),
    "observations_utf8": np.frombuffer(b"k1k22", dtype=np.uint8),
}


@pytest.mark.parametrize("save", [np.savez, np.savez_compressed])
def test_members_are_np_load_s_to_the_bit(save):
    blob = _npz(save, **ANSWER)
    ours, numpys = npz_members.load(blob), _loaded(blob)
    assert ours.keys() == numpys.keys()
    for name, array in numpys.items():
        assert ours[name].dtype == array.dtype and ours[name].shape == array.shape
        assert np.array_equal(ours[name], array)
        assert ours[name].flags.writeable


def test_a_damaged_member_is_refused_as_np_load_refuses_it():
    blob = bytearray(_npz(priors=np.arange(8.0)))
    blob[200] ^= 0xFF  # inside the member's data: its CRC no longer matches
    with pytest.raises(zipfile.BadZipFile):
        npz_members.load(bytes(blob))


def test_an_object_array_is_never_unpickled():
    blob = _npz(keys=np.array(["a", None], dtype=object))
    with pytest.raises(ValueError, match="allow_pickle"):
        npz_members.load(blob)
