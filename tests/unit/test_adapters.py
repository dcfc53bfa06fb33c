"""Environments the project did not write: FrozenLake, CliffWalking, Taxi and MiniGrid.

Each adapter passes the env checker and a short transfer run against the real store:
priors from training maps or seeds help on held-out ones.
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from actionpriors.adapters.frozen_lake import LakeTilesEncoder, frozen_lake, lake_encoder
from actionpriors.adapters.toy_text import cliff_success, cliff_walking, taxi
from actionpriors.client import PriorClient
from actionpriors.client.domains import ensure_domain
from actionpriors.encoders import StateEncoder
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.priors import UniformPrior
from actionpriors.remote import RemotePrior
from actionpriors.task_contributions import contribute
from actionpriors.tasks import optimal_q, optimal_return

PRIOR_ALONE = QLearnerConfig(eps_start=1.0, eps_end=1.0)  # every action drawn from the prior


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


def test_frozen_lake_priors_from_training_maps_transfer_to_held_out_maps(store: PriorClient) -> None:
    ensure_domain(store, "lake", ["W", "S", "E", "N"], pseudocount=0.1, encoder="lake4.v1")
    for seed in range(20):
        task = frozen_lake(map_seed=seed)
        contribute(store, "lake", task, lake_encoder(task), optimal_q(task, 0.95))
    prior = RemotePrior(store, "lake")
    alone, uniform_alone, learned, uniform_learned = [], [], [], []
    for seed in range(100, 110):  # maps no training task used
        task = frozen_lake(map_seed=seed)
        encoder = lake_encoder(task)
        for out, p, config in (
            (alone, prior, PRIOR_ALONE),
            (uniform_alone, UniformPrior(4), PRIOR_ALONE),
            (learned, prior, QLearnerConfig(prior_use="tie_break")),
            (uniform_learned, UniformPrior(4), QLearnerConfig(prior_use="tie_break")),
        ):
            learner = QLearner(4, p, encoder, config, np.random.default_rng(seed))
            out.append(learner.learn_tabular(task, 50, seed=seed).success.mean())
    assert np.mean(alone) > 0.3 > 0.05 > np.mean(uniform_alone), (alone, uniform_alone)
    assert np.mean(learned) > np.mean(uniform_learned) + 0.3, (learned, uniform_learned)
    assert prior.coverage().share > 0.9


@pytest.mark.parametrize(
    ("make", "actions", "optimal"), [(cliff_walking, 4, -13.0), (taxi, 6, None)], ids=["cliff", "taxi"]
)
def test_toy_text_tasks_solve_and_a_state_prior_from_the_solved_task_speeds_relearning(
    make, actions: int, optimal: float | None, store: PriorClient
) -> None:
    task = make()
    check_env(task.env.unwrapped)
    assert len(task.action_names) == actions
    if optimal is not None:
        assert optimal_return(task, 0.95) == optimal
    success = cliff_success if make is cliff_walking else None
    ensure_domain(store, "toy", task.action_names, encoder="state.v1")
    contribute(store, "toy", task, StateEncoder(), optimal_q(task, 0.95))
    early = {}
    for name, prior in (("prior", RemotePrior(store, "toy")), ("uniform", UniformPrior(actions))):
        returns = []
        for seed in range(3):
            kwargs = {"success_fn": success} if success else {}
            learner = QLearner(
                actions,
                prior,
                StateEncoder(),
                QLearnerConfig(prior_use="tie_break"),
                np.random.default_rng(seed),
                **kwargs,
            )
            curve = learner.learn_tabular(make(), 20, seed=seed)
            returns.append(curve.returns.mean())
        early[name] = np.mean(returns)
    assert early["prior"] > early["uniform"] + 50, early


def test_minigrid_adapter_passes_the_checker_and_its_view_prior_transfers_to_new_seeds(
    store: PriorClient,
) -> None:
    pytest.importorskip("minigrid")
    from actionpriors.adapters.minigrid import ACTIONS, EgoViewEncoder, state_fn
    from actionpriors.recording import RecordKeys

    env_id = "MiniGrid-Empty-Random-6x6-v0"
    check_env(gym.make(env_id).unwrapped, skip_render_check=True)
    ensure_domain(store, "mg", ACTIONS, encoder="mgview3.v1")
    for seed in range(4):  # training seeds: learn each, submit its successful late episodes
        env = gym.make(env_id)
        encoder = EgoViewEncoder(3)
        recorder = RecordKeys(env, encoder)
        learner = QLearner(
            7, UniformPrior(7), encoder, QLearnerConfig(), np.random.default_rng(seed), state_fn=state_fn(env)
        )
        learner.learn(recorder, 60, reset_seed=seed)
        store.submit_trajectories("mg", recorder.trajectories(successful_only=True)[-20:])
    prior = RemotePrior(store, "mg")
    useless = [ACTIONS.index(a) for a in ("pickup", "drop", "toggle", "done")]
    mass = np.mean([prior.probs(k)[useless].sum() for k in prior.table.known_keys()])
    assert mass < 0.4 < 4 / 7, mass  # the prior learned that these four do nothing here
    steps = {}
    for name, p in (("prior", prior), ("uniform", UniformPrior(7))):
        per_seed = []
        for seed in range(100, 105):  # held-out seeds: new starts and goals
            env = gym.make(env_id)
            learner = QLearner(
                7,
                p,
                EgoViewEncoder(3),
                QLearnerConfig(prior_use="tie_break"),
                np.random.default_rng(seed),
                state_fn=state_fn(env),
            )
            per_seed.append(learner.learn(env, 10, reset_seed=seed).steps.mean())
        steps[name] = np.mean(per_seed)
    assert steps["prior"] < 0.6 * steps["uniform"], steps
