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


def test_a_checkpoint_stores_ascii_keys_a_byte_each_and_reads_back_the_same_array() -> None:
    short = key_array(sorted([*SHORT, ""]))
    cells = (np.arange(short.size, dtype=np.int32), np.zeros(short.size, np.int32), np.ones(short.size))
    assert set(stored_keys(short, narrow=True)) == {"keys_ascii"}
    narrow, wide = Delta(short, *cells).to_bytes(narrow_keys=True), Delta(short, *cells).to_bytes()
    assert len(narrow) < len(wide)
    back = Delta.from_bytes(narrow).keys
    assert back.dtype == short.dtype and back.tolist() == short.tolist()
    wanted = key_array(sorted(["", "k000007", "k099999", "absent"]))
    assert Delta.cells_from_bytes(narrow, wanted).keys.tolist() == ["", "k000007", "k099999"]


@pytest.mark.parametrize("keys", [["k1", "né"], ["k1", LONG], []])
def test_keys_that_are_not_all_ascii_are_stored_as_before_even_narrowed(keys: list[str]) -> None:
    array = key_array(sorted(keys))
    assert set(stored_keys(array, narrow=True)) == set(stored_keys(array))
    cells = (np.arange(array.size, dtype=np.int32), np.zeros(array.size, np.int32), np.ones(array.size))
    assert Delta.from_bytes(Delta(array, *cells).to_bytes(narrow_keys=True)).keys.tolist() == sorted(keys)


@pytest.mark.parametrize(
    "members",
    [
        {"keys_ascii": np.array([1, 2])},  # not byte strings
        {"keys_utf8": np.frombuffer(b"ab\xff", np.uint8), "keys_end": np.array([2, 3])},  # not UTF-8
        {"keys_utf8": np.frombuffer(b"abc", np.uint8), "keys_end": np.array([2, 5])},  # past the end
        {"keys_utf8": np.frombuffer(b"abc", np.uint8), "keys_end": np.array([2, 1, 3])},  # backwards
    ],
)
def test_stored_keys_that_do_not_decode_are_refused(members: dict) -> None:
    with pytest.raises(ValueError):
        loaded_keys(members)
