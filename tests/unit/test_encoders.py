"""Observation keys: what reaches the prior store from each cell."""

import numpy as np

from actionpriors.encoders import Occupancy8Encoder, StateEncoder, observation_rows
from actionpriors.envs.grid import GridWorld

# . # .
# . . #
# # . .
HAND_DRAWN = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=bool)


def _env() -> GridWorld:
    return GridWorld(HAND_DRAWN, goal=8)


def test_occupancy8_keys_on_a_hand_drawn_grid() -> None:
    env = _env()
    keys = Occupancy8Encoder().keys(env.all_observations())
    # Bits N NE E SE S SW W NW; outside the grid counts as blocked.
    assert keys[4] == "occ8.v1:10100100"  # centre
    assert keys[0] == "occ8.v1:11100111"  # top-left corner
    assert keys[8] == "occ8.v1:11111100"  # bottom-right corner (the goal)
    assert keys[3] == "occ8.v1:01001111"  # left edge, middle row


def test_single_and_batched_keys_agree_for_every_cell() -> None:
    env = GridWorld(np.zeros((4, 5), dtype=bool), goal=0)
    batch = env.all_observations()
    for encoder in (StateEncoder(), Occupancy8Encoder()):
        keys = encoder.keys(batch)
        for cell in range(20):
            obs = {"cell": cell, "surroundings": batch["surroundings"][cell]}
            assert encoder.key(obs) == keys[cell]


def test_state_keys_name_the_cell() -> None:
    env = _env()
    obs, _ = env.reset(seed=0, options={"start": 3})
    assert StateEncoder().key(obs) == "state.v1:3"


def test_encoder_names_keep_key_spaces_apart() -> None:
    batch = _env().all_observations()
    state, occ = StateEncoder(), Occupancy8Encoder()
    assert state.name != occ.name
    assert all(k.startswith(state.name + ":") for k in state.keys(batch))
    assert not set(state.keys(batch)) & set(occ.keys(batch))


def test_observation_rows_pair_each_submitted_cell_with_its_q_row() -> None:
    env = GridWorld(np.zeros((1, 4), dtype=bool), goal=3)
    q = np.arange(16.0).reshape(4, 4)
    keys, rows = observation_rows(Occupancy8Encoder(), env.all_observations(), q, env.start_cells)
    # Cells 1 and 2 of a corridor look alike: both rows are kept under one key.
    assert keys == ["occ8.v1:11011111", "occ8.v1:11011101", "occ8.v1:11011101"]
    assert np.array_equal(rows, q[:3])


def test_function_encoder_prefixes_its_name_and_the_base_batches_any_sequence() -> None:
    from actionpriors.encoders import FunctionEncoder

    parity = FunctionEncoder("parity.v1", lambda obs: int(obs) % 2)
    assert parity.key(7) == "parity.v1:1"
    assert parity.keys(range(4)) == ["parity.v1:0", "parity.v1:1", "parity.v1:0", "parity.v1:1"]
    # A Dict batch of stacked arrays goes row by row to key().
    summed = FunctionEncoder("sum.v1", lambda obs: int(obs["a"] + obs["b"]))
    assert summed.keys({"a": np.array([1, 2]), "b": np.array([10, 20])}) == ["sum.v1:11", "sum.v1:22"]


def test_encoder_names_must_be_usable_as_key_prefixes() -> None:
    import pytest

    from actionpriors.encoders import FunctionEncoder

    for bad in ("", "a:b", "x" * 129):
        with pytest.raises(ValueError):
            FunctionEncoder(bad, str)


def test_the_registry_knows_the_builtin_encoders_and_refuses_a_second_registration() -> None:
    import pytest

    from actionpriors.encoders import get_encoder, register_encoder, registered_encoders

    assert {"state.v1", "occ8.v1"} <= set(registered_encoders())
    assert isinstance(get_encoder("occ8.v1"), Occupancy8Encoder)
    with pytest.raises(ValueError):
        register_encoder("occ8.v1", Occupancy8Encoder)
    with pytest.raises(KeyError, match="no encoder named"):
        get_encoder("nope.v1")
