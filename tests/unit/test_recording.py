"""RecordKeys: what an agent did, as trajectories that end with the last observation. (The store
counts them exactly: tests/client/test_gym_envs_on_the_store.py.)"""

import numpy as np
import pytest

from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.grid import GridWorld
from actionpriors.recording import RecordKeys


def test_a_trajectory_ends_with_the_last_observation_and_no_action() -> None:
    grid = GridWorld(np.zeros((1, 3), dtype=bool), goal=2)
    recorder = RecordKeys(grid, Occupancy8Encoder())
    recorder.reset(options={"start": 0})
    recorder.step(2)
    recorder.step(2)
    [trajectory] = recorder.trajectories()
    keys = Occupancy8Encoder().keys(grid.all_observations())
    assert trajectory == [(keys[0], 2), (keys[1], 2), (keys[2], None)]
    assert recorder.trajectories(successful_only=True) == [trajectory]
    with pytest.raises(RuntimeError):
        recorder.step(2)  # the episode is over: reset first
