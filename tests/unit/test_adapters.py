"""Environments the project did not write: FrozenLake's tile keys, and its tasks pass the env
checker and solve on any map. (The adapters' transfer runs against the store are in
tests/client/test_gym_envs_on_the_store.py.)"""

from gymnasium.utils.env_checker import check_env

from actionpriors.adapters.frozen_lake import LakeTilesEncoder, frozen_lake
from actionpriors.tasks import optimal_return


def test_lake_tile_keys_on_a_hand_drawn_map() -> None:
    desc = ["SFH", "FHF", "FFG"]
    four, eight = LakeTilesEncoder(desc, 4), LakeTilesEncoder(desc, 8)
    assert four.key(0) == "lake4.v1:#FF#"  # N E S W of the start: off, F, F, off
    assert four.key(4) == "lake4.v1:FFFF"  # the middle hole's neighbours
    assert eight.key(4) == "lake8.v1:FHFGFFFF"  # clockwise from N: F H F G F F F F (S counts as F)
    assert frozen_lake(desc).observation_keys(four)[5] == "lake4.v1:H#GH"


def test_frozen_lake_tasks_pass_the_env_checker_and_solve_on_any_map() -> None:
    for seed in range(3):
        task = frozen_lake(map_seed=seed, size=6)
        check_env(task.env.unwrapped)
        assert task.action_names == ("W", "S", "E", "N") and task.start_states == [0]
        assert optimal_return(task, 0.95) == 1.0  # non-slippery: the goal is always reachable
    slippery = frozen_lake(map_seed=0, is_slippery=True)
    assert not slippery.tabular_model().deterministic
    assert 0.0 < optimal_return(slippery, 0.99) < 1.0
