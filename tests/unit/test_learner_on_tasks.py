"""A learner given a Task (not only an env): its state keys, action guard, greedy evaluation
and coverage agree whichever loop ran."""

import gymnasium as gym
import numpy as np
import pytest

from actionpriors.adapters.frozen_lake import frozen_lake, lake_encoder
from actionpriors.encoders import StateEncoder
from actionpriors.envs.grid import GridWorld
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.priors import TablePrior, UniformPrior
from actionpriors.reachability import reachability
from actionpriors.recording import evaluate_greedy
from actionpriors.tasks import ToyTextTask

LAKE_E = [0.04, 0.04, 0.88, 0.04]  # FrozenLake's order is W, S, E, N: E supported


def lake_row() -> ToyTextTask:
    return ToyTextTask(gym.make("FrozenLake-v1", desc=["SFFFG"], is_slippery=False))


def state_prior(n_states: int, means: dict[int, list[float]]) -> TablePrior:
    keys = StateEncoder().keys(range(n_states))
    return TablePrior({keys[s]: np.asarray(m) * 1000 for s, m in means.items()}, 1.0, encoder="state.v1")


def agent(prior, seed: int = 0, **config) -> QLearner:
    return QLearner(4, prior, StateEncoder(), QLearnerConfig(**config), np.random.default_rng(seed))


def test_learn_takes_a_task_and_keys_its_q_table_by_the_task() -> None:
    task = frozen_lake(["SFFF", "FHFH", "FFFH", "HFFG"])
    learner = agent(UniformPrior(4))
    curve = learner.learn(task, 5, seed=0)  # was: 'ToyTextTask' object has no attribute 'action_space'
    assert len(curve.returns) == 5
    assert learner.state_fn == task.state_of
    assert all(isinstance(s, int) for s in learner.q_table)


def test_learn_on_a_tasks_env_checks_the_priors_action_order() -> None:
    task = frozen_lake(["SFFF", "FHFH", "FFFH", "HFFG"])
    prior = TablePrior({}, [1.0] * 4)
    prior.actions = ["N", "E", "S", "W"]  # FrozenLake's order is W, S, E, N
    for env_or_task in (task.env, task):
        with pytest.raises(ValueError, match="not the env's"):
            QLearner(4, prior, lake_encoder(task), QLearnerConfig(), np.random.default_rng(0)).learn(
                env_or_task, 1
            )
    prior.actions = list(task.action_names)
    QLearner(4, prior, lake_encoder(task), QLearnerConfig(), np.random.default_rng(0)).learn(task.env, 1)


def test_greedy_evaluation_after_the_tabular_loop_keys_states_as_it_did_and_ties_by_the_prior() -> None:
    task = lake_row()
    prior = state_prior(5, {s: LAKE_E for s in range(4)})
    learner = agent(prior, prior_use="guided")
    learner.learn_tabular(task, 0)  # nothing learned: every Q ties at 0
    # Ties go to the prior's likeliest action (E), not the lowest index (W, into the edge).
    assert evaluate_greedy(learner, task).success_rate == 1.0
    assert evaluate_greedy(agent(prior, prior_use="explore"), task).success_rate == 0.0


def test_coverage_counts_the_learners_steps_the_same_in_every_loop() -> None:
    task = frozen_lake(["SFFF", "FHFH", "FFFH", "HFFG"])
    runs, lookups = [], []
    for loop in ("generic", "python", "compiled"):
        prior = state_prior(16, {s: [0.25] * 4 for s in (0, 1, 2, 4)})  # knows 4 of the 16 tiles
        learner = agent(prior, 7, prior_use="guided")
        if loop == "generic":
            curve = learner.learn(task.env, 40, seed=3)
        else:
            curve = learner.learn_tabular(task, 40, seed=3, compiled=None if loop == "compiled" else False)
        coverage = learner.coverage()
        assert coverage.hits + coverage.misses == curve.steps.sum()  # visited steps, not look-ups
        runs.append(coverage)
        lookups.append(prior.coverage())  # the prior's own look-ups (unvisited states none)
    assert runs[0] == runs[1] == runs[2]
    assert lookups[0] == lookups[1] == lookups[2]
    assert 0 < runs[0].share < 1
    # A second learner on the same prior starts its own count.
    fresh = agent(prior, 8)
    fresh.learn_tabular(task, 1, seed=3)
    assert sum(fresh.coverage()) < sum(runs[0])


def test_reachability_finds_the_starts_a_prior_cuts_off() -> None:
    corridor = GridWorld(np.zeros((1, 4), dtype=bool), goal=3)  # 0 1 2 [3]; E is optimal
    good = state_prior(4, {c: [0.04, 0.04, 0.88, 0.04] for c in range(3)})
    assert reachability(corridor, good, StateEncoder()) == ([], 0.0)
    back = state_prior(4, {1: [0.04, 0.04, 0.04, 0.88]})  # cell 1 supports only W
    found = reachability(corridor, back, StateEncoder())
    assert found.cut_off == [0, 1]  # from 0 and 1 the kept moves never pass cell 1
    assert found.optimal_unsupported == pytest.approx(1 / 3)  # cell 1 of starts 0, 1, 2
    slippery = frozen_lake(["SFFF", "FHFH", "FFFH", "HFFG"], is_slippery=True)  # a stochastic model
    assert reachability(slippery, UniformPrior(4), StateEncoder()).cut_off == []
