"""A stored delta read for a few keys only: the same cells, in the same order, as the whole
delta restricted to those keys, whichever way its keys are stored."""

import io

import numpy as np
import pytest

from priorstore.counting.deltas import restricted
from priorstore.store.delta import Delta
from priorstore.store.key_arrays import key_array, stored_keys

SHORT = [f"k{i:05d}" for i in range(20_000)]
LONG = "é" * 512  # makes the stored keys UTF-8 bytes (`key_arrays`)


def _delta(keys: list[str]) -> Delta:
    rng = np.random.default_rng(0)
    key_array_ = key_array(sorted(keys))
    rows = np.repeat(np.arange(key_array_.size, dtype=np.int32), 2)
    action = np.tile(np.array([0, 2], dtype=np.int32), key_array_.size)
    return Delta(key_array_, rows, action, rng.normal(size=rows.size))


@pytest.mark.parametrize(("keys", "layout"), [(SHORT, {"keys"}), ([*SHORT, LONG], {"keys_utf8", "keys_end"})])
def test_the_cells_of_a_few_keys_are_the_restricted_delta(keys: list[str], layout: set[str]) -> None:
    delta = _delta(keys)
    assert set(stored_keys(delta.keys)) == layout
    blob = delta.to_bytes()
    wanted = key_array(sorted(["k00000", "k09999", "k19999", LONG, "absent", "k1"]))
    cells = Delta.cells_from_bytes(blob, wanted)
    expected = restricted(Delta.from_bytes(blob), wanted)
    assert cells.row_keys().tolist() == expected.row_keys().tolist()
    np.testing.assert_array_equal(cells.action, expected.action)
    np.testing.assert_array_equal(cells.count, expected.count)
    assert set(cells.keys.tolist()) == set(expected.row_keys().tolist())


def test_no_wanted_key_gives_no_cells() -> None:
    cells = Delta.cells_from_bytes(_delta([*SHORT, LONG]).to_bytes(), key_array(["absent"]))
    assert cells.n_cells == 0
    assert cells.keys.size == 0


def test_utf8_keys_that_do_not_divide_are_refused() -> None:
    keys = np.array(sorted([*SHORT, LONG]), dtype=object)
    members = stored_keys(keys)
    members["keys_end"] = members["keys_end"] + 1
    buffer = io.BytesIO()
    cells = np.arange(keys.size, dtype=np.int32), np.zeros(keys.size, np.int32), np.ones(keys.size)
    np.savez(buffer, **members, key_index=cells[0], action=cells[1], count=cells[2])
    with pytest.raises(ValueError, match="keys_end"):
        Delta.cells_from_bytes(buffer.getvalue(), key_array(["k00001"]))
