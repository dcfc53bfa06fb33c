"""Structured keys and feature importance: which features of an observation a prior needs.

The hand-built table has one decisive feature (the goal's side fixes the action) and one
irrelevant one (every colour has the same counts): the entropies are computed by hand.
"""

import math

import numpy as np
import pytest

from actionpriors.encoders import FunctionEncoder, Occupancy8Encoder, StateEncoder
from actionpriors.envs.grid import GridWorld
from actionpriors.features import FeatureLayout, importance

SIDE_AND_COLOUR = FeatureLayout.of([("side", "LR"), ("colour", "rgb")], "")
ALPHA0 = [1.0, 1.0]


def binary_entropy(p: float) -> float:
    return -p * math.log2(p) - (1 - p) * math.log2(1 - p)


def side_decides_table() -> tuple[list[str], np.ndarray]:
    """Four visits per key; left goes action 0, right action 1, whatever the colour."""
    keys = [f"room.v1:{side}{colour}" for side in "LR" for colour in "rgb"]
    counts = np.array([[4.0, 0.0] if key[-2] == "L" else [0.0, 4.0] for key in keys])
    return keys, counts


def test_the_decisive_feature_matters_and_the_irrelevant_one_does_not() -> None:
    keys, counts = side_decides_table()
    found = importance(SIDE_AND_COLOUR, keys, counts, ALPHA0)
    # Every key: alpha (5, 1), mean (5/6, 1/6).
    assert found.entropy == pytest.approx(binary_entropy(1 / 6))
    side, colour = found.importance
    # Without the side each colour pools (4, 4): the mean is even, 1 bit.
    assert side == pytest.approx(1 - binary_entropy(1 / 6))
    # Without the colour each side pools (12, 0): alpha (13, 1); only alpha0's share shrinks.
    assert colour == pytest.approx(binary_entropy(1 / 14) - binary_entropy(1 / 6))
    assert colour < 0 < side
    assert found.ranking == ["side", "colour"]
    assert [s.kept for s in found.subsets] == [("side", "colour"), ("side",), ()]
    information = [s.information for s in found.subsets]
    assert information == pytest.approx([1 - binary_entropy(1 / 6), 1 - binary_entropy(1 / 14), 0.0])
    assert (found.n_keys, found.n_unparsed) == (6, 0)


def test_keys_of_another_layout_are_left_out_and_counted() -> None:
    keys, counts = side_decides_table()
    found = importance(
        SIDE_AND_COLOUR, [*keys, "room.v1:Lx", "room.v1:L"], np.vstack([counts, [[9, 0], [0, 9]]]), ALPHA0
    )
    assert found.importance == pytest.approx(importance(SIDE_AND_COLOUR, keys, counts, ALPHA0).importance)
    assert (found.n_keys, found.n_unparsed) == (6, 2)


def test_occ8_declares_its_eight_cells_and_its_keys_are_unchanged() -> None:
    env = GridWorld(np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=bool), goal=8)
    encoder = Occupancy8Encoder()
    key = encoder.keys(env.all_observations())[4]
    assert key == "occ8.v1:10100100"  # as before features existed
    layout = encoder.features
    assert layout is not None and layout.names == ["N", "NE", "E", "SE", "S", "SW", "W", "NW"]
    assert layout.parse(key) == (1, 0, 1, 0, 0, 1, 0, 0)
    assert StateEncoder().features is None  # opaque keys stay opaque


def test_a_function_encoder_with_features_joins_its_tuple() -> None:
    layout = FeatureLayout.of([("row", range(4)), ("col", range(12))])
    encoder = FunctionEncoder("lake.v1", lambda obs: divmod(int(obs), 12), features=layout)
    assert encoder.key(27) == "lake.v1:2.3"
    assert layout.parse(encoder.key(47)) == (3, 11)
    assert FunctionEncoder("lake.v1", lambda obs: divmod(int(obs), 12)).key(27) == "lake.v1:(2, 3)"


@pytest.mark.parametrize(
    ("features", "separator", "message"),
    [
        ([("a", "01"), ("a", "01")], ".", "distinct"),
        ([("a", ["0", "10"])], "", "one character"),
        ([("a", ["0.5", "1"])], ".", "separator"),
        ([("a", "00")], ".", "distinct values"),
        ([], ".", "1 to"),
    ],
)
def test_a_bad_layout_is_refused(features: list, separator: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FeatureLayout.of(features, separator)
