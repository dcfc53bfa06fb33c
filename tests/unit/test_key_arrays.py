"""Key arrays and stored deltas whose size follows the keys, not the longest key."""

import numpy as np
import pytest

from priorstore.store.delta import Delta
from priorstore.store.key_arrays import key_array, loaded_keys, stored_keys

SHORT = [f"k{i:06d}" for i in range(100_000)]
LONG = "é" * 512


def test_short_keys_stay_fixed_width_and_one_long_key_makes_objects() -> None:
    assert key_array(SHORT).dtype == np.dtype("<U7")
    mixed = key_array([*SHORT, LONG])
    assert mixed.dtype == object
    assert mixed.nbytes < 1_000_000  # pointers; fixed width would take 100,001 x 512 x 4 bytes
    assert mixed.tolist() == [*SHORT, LONG]


def test_a_delta_with_one_long_key_is_stored_as_utf8_and_read_back_the_same() -> None:
    keys = np.array(sorted([*SHORT, LONG]), dtype=object)
    delta = Delta(
        keys, np.arange(keys.size, dtype=np.int32), np.zeros(keys.size, np.int32), np.ones(keys.size)
    )
    assert set(stored_keys(keys)) == {"keys_utf8", "keys_end"}
    blob = delta.to_bytes()
    assert len(blob) < 2_000_000
    back = Delta.from_bytes(blob)
    assert back.keys.tolist() == keys.tolist()


def test_short_keys_are_stored_fixed_width_as_before() -> None:
    short = key_array(SHORT)
    cells = (np.arange(short.size, dtype=np.int32), np.zeros(short.size, np.int32), np.ones(short.size))
    assert set(stored_keys(short)) == {"keys"}
    assert Delta.from_bytes(Delta(short, *cells).to_bytes()).keys.tolist() == SHORT


@pytest.mark.parametrize(
    "members",
    [
        {"keys_utf8": np.frombuffer(b"ab\xff", np.uint8), "keys_end": np.array([2, 3])},  # not UTF-8
        {"keys_utf8": np.frombuffer(b"abc", np.uint8), "keys_end": np.array([2, 5])},  # past the end
        {"keys_utf8": np.frombuffer(b"abc", np.uint8), "keys_end": np.array([2, 1, 3])},  # backwards
    ],
)
def test_stored_keys_that_do_not_decode_are_refused(members: dict) -> None:
    with pytest.raises(ValueError):
        loaded_keys(members)
