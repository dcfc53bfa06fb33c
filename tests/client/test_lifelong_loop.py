"""The lifelong loop against the real store: each task feeds the prior the next one uses."""

import numpy as np
import pytest

from actionpriors.adapters.minigrid import ACTIONS, EgoViewEncoder, minigrid_tasks
from actionpriors.client import PriorClient
from actionpriors.client.domains import ensure_domain
from actionpriors.encoders import Occupancy8Encoder, StateEncoder
from actionpriors.envs.grid import GridWorld
from actionpriors.envs.mazes import LatticeMaze
from actionpriors.learner import QLearnerConfig
from actionpriors.lifelong_loop import LifelongConfig, run_lifelong
from actionpriors.task_contributions import contribute, greedy_trajectories
from actionpriors.tasks import episode_limit, optimal_q

MOVES = ["N", "S", "E", "W"]
CROSSING = "MiniGrid-SimpleCrossingS9N2-v0"


def corridor() -> GridWorld:
    """One row of five free cells, goal at the east end: every optimal move is E."""
    return GridWorld(np.zeros((1, 5), dtype=bool), goal=4)


def test_later_tasks_start_with_a_grown_prior_and_collect_more_early_return(store: PriorClient) -> None:
    ensure_domain(store, "lattice", MOVES)
    tasks = [LatticeMaze(task_seed=seed) for seed in range(8)]
    config = LifelongConfig(episodes=30, source="optimal")
    results = run_lifelong(store, "lattice", tasks, Occupancy8Encoder(), config, np.random.default_rng(7))

    versions = [r.prior_version for r in results]
    assert versions == sorted(set(versions)), "each task must see a newer prior than the last"
    assert versions[0] == 0 and store.get_domain("lattice").version == versions[-1] + 1
    early = [float(r.curve.returns[:10].mean()) for r in results]
    assert np.mean(early[4:]) > early[0] + 100, early


def test_learned_trajectories_feed_the_store_too(store: PriorClient) -> None:
    ensure_domain(store, "corridor", MOVES)
    config = LifelongConfig(episodes=40, source="learned", form="trajectories")
    results = run_lifelong(
        store, "corridor", [corridor(), corridor()], StateEncoder(), config, np.random.default_rng(0)
    )

    assert [r.prior_version for r in results] == [0, 1]
    assert all(c.kind == "trajectories" for r in results for c in r.contributions)
    east = store.priors("corridor", ["state.v1:0", "state.v1:3"], mode="mean")
    assert np.all(east.priors.argmax(axis=1) == MOVES.index("E"))


def test_a_task_s_trajectories_share_its_weight(store: PriorClient) -> None:
    """However many start cells a task has, its greedy paths weigh one task in total."""
    ensure_domain(store, "corridor", MOVES, pseudocount=1.0)
    task = corridor()
    q = optimal_q(task, 0.95)
    n_paths = len(greedy_trajectories(task, StateEncoder(), q))
    assert n_paths > 1
    (contribution,) = contribute(store, "corridor", task, StateEncoder(), q, form="trajectories", weight=2.0)
    assert contribution.weight == pytest.approx(2.0 / n_paths)
    alpha = store.priors("corridor", ["state.v1:3"], mode="alpha").priors[0]  # beside the goal: on every path
    assert alpha[MOVES.index("E")] - 1.0 == pytest.approx(2.0)


def test_greedy_trajectories_follow_the_optimal_path_to_the_goal() -> None:
    env = corridor()
    trajectories = greedy_trajectories(env, StateEncoder(), optimal_q(env, 0.95))

    assert len(trajectories) == len(env.start_cells)
    from_start = trajectories[0]
    assert from_start == [(f"state.v1:{c}", 2) for c in range(4)] + [("state.v1:4", None)]


def test_a_looping_greedy_policy_contributes_no_trajectory() -> None:
    env = corridor()
    q = np.zeros((5, 4))
    q[:, 3] = 1.0  # always west: never reaches the goal in the east
    assert greedy_trajectories(env, StateEncoder(), q) == []


def test_learned_q_submits_only_the_rows_the_learner_touched(store: PriorClient) -> None:
    ensure_domain(store, "corridor", MOVES)
    q = np.full((5, 4), QLearnerConfig().q_init)
    q[1, 2] = 5.0
    touched = np.any(q != 0.0, axis=1)
    (contribution,) = contribute(store, "corridor", corridor(), StateEncoder(), q, rows=touched)

    assert contribution.n_rows == 1
    assert store.snapshot("corridor", format="json")["observations"] == ["state.v1:1"]


def test_ensure_domain_reuses_a_matching_domain_and_refuses_other_actions(store: PriorClient) -> None:
    first = ensure_domain(store, "shared", MOVES)
    assert ensure_domain(store, "shared", MOVES).created_at == first.created_at
    with pytest.raises(ValueError, match="exists with actions"):
        ensure_domain(store, "shared", [*MOVES, "NOOP0"])


def test_ensure_domain_refuses_a_domain_with_another_pseudocount(store: PriorClient) -> None:
    first = ensure_domain(store, "sparse", MOVES, pseudocount_total=0.01)
    assert first.pseudocount == pytest.approx([0.0025] * 4)
    assert ensure_domain(store, "sparse", MOVES, pseudocount=0.0025).created_at == first.created_at
    assert ensure_domain(store, "sparse", MOVES).created_at == first.created_at  # none asked: any
    store.create_domain("paper", MOVES, pseudocount=1.0)
    with pytest.raises(ValueError, match="exists with pseudocount"):
        ensure_domain(store, "paper", MOVES, pseudocount_total=0.01)
    assert store.create_domain("default", MOVES).pseudocount == [0.25] * 4  # a total of 1 by default


def test_the_loop_runs_on_third_party_tasks_with_an_encoder_per_map(store: PriorClient) -> None:
    from actionpriors.adapters.frozen_lake import frozen_lake, lake_encoder

    ensure_domain(store, "lakes", ["W", "S", "E", "N"], pseudocount=0.1, encoder="lake4.v1")
    tasks = [frozen_lake(map_seed=seed) for seed in range(10)]
    config = LifelongConfig(episodes=30, source="optimal", learner=QLearnerConfig(prior_use="tie_break"))
    results = run_lifelong(store, "lakes", tasks, lake_encoder, config, np.random.default_rng(0))

    assert [r.prior_version for r in results] == list(range(10))
    assert all(len(r.contributions) == 1 for r in results)
    success = [float(r.curve.success.mean()) for r in results]
    assert np.mean(success[5:]) > success[0] + 0.3, success
    slippery = [frozen_lake(map_seed=seed, is_slippery=True) for seed in range(20, 22)]
    learned = LifelongConfig(episodes=20, source="learned")
    assert len(run_lifelong(store, "lakes", slippery, lake_encoder, learned, np.random.default_rng(1))) == 2


@pytest.mark.parametrize(
    ("env_id", "form"), [(CROSSING, "q_function"), ("MiniGrid-DoorKey-5x5-v0", "trajectories")]
)
def test_run_lifelong_learns_minigrid_layouts_one_after_another(
    store: PriorClient, env_id: str, form: str
) -> None:
    """It said `OrderEnforcing is not a Task`; now each layout feeds the prior of the next."""
    ensure_domain(store, "mg", ACTIONS, encoder="mgview3.v1")
    tasks = minigrid_tasks(env_id, range(3))
    learner = QLearnerConfig(prior_use="tie_break")
    config = LifelongConfig(episodes=15, source="optimal", form=form, learner=learner)  # type: ignore[arg-type]
    results = run_lifelong(store, "mg", tasks, EgoViewEncoder(3), config, np.random.default_rng(0))
    assert [r.prior_version for r in results] == [0, 1, 2]
    assert all(len(r.contributions) == 1 for r in results)
    assert all(r.curve.steps.max() <= episode_limit(t.env) for r, t in zip(results, tasks, strict=True))  # type: ignore[operator]
    if "DoorKey" in env_id:  # wherever the agent faced a key with empty hands, it picked it up
        seen = store.snapshot("mg", format="json")["observations"]
        cells = {k: k.split(":")[1].split(".") for k in seen}  # row by row; the agent is cell 7
        key_ahead = [k for k, view in cells.items() if view[4] == "5" and view[7] == "1"]
        assert key_ahead
        means = store.priors("mg", key_ahead, mode="mean").priors
        assert np.all(np.argmax(means, axis=1) == ACTIONS.index("pickup"))
