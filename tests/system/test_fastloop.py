"""The compiled learner loop (actionpriors.fastloop) gives the Python loop's results bit for bit."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from typer.testing import CliRunner

import actionpriors.envs  # noqa: F401  (registers the ids)
from actionpriors import fastloop
from actionpriors.cli import app
from actionpriors.client import PriorClient
from actionpriors.embedded import embedded_store
from actionpriors.encoders import Occupancy8Encoder
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.prior_use import PRIOR_USES
from actionpriors.priors import TablePrior, UniformPrior
from actionpriors.remote import RemotePrior

GRID_WORLDS = [
    ("actionpriors/LatticeMaze-v0", {"height": 11, "width": 11, "task_seed": 2}),
    ("actionpriors/NoiseMaze-v1", {"height": 11, "width": 11, "task_seed": 3}),
]


def skewed_prior(keys: list[str], seed: int) -> TablePrior:
    """Uneven means per key, with actions below 0.2/|A| to prune and unseen keys (misses)."""
    rng = np.random.default_rng(seed)
    known = keys[: len(keys) * 3 // 4]
    return TablePrior.from_counts(known, rng.dirichlet(np.full(4, 0.4), len(known)) * 20, 0.1)


def run(env_id: str, kwargs: dict, prior_use: str, seed: int, compiled: bool, uniform: bool = False):  # type: ignore[no-untyped-def]
    env = gym.make(env_id, **kwargs)
    encoder = Occupancy8Encoder()
    keys = encoder.keys(env.unwrapped.all_observations())
    prior = UniformPrior(4) if uniform else skewed_prior(keys, seed)
    config = QLearnerConfig(prior_use=prior_use, eps_decay=0.9)  # type: ignore[arg-type]
    learner = QLearner(4, prior, encoder, config, np.random.default_rng(seed))
    curves = [
        learner.learn(env, 3, seed=seed + 100),  # rows for some states before the tabular loop starts
        learner.learn_tabular(env, 40, seed=seed, compiled=compiled),
        learner.learn_tabular(env, 10, reset_seed=list(range(10)), compiled=compiled),  # goes on
    ]
    coverage = prior.coverage() if isinstance(prior, TablePrior) else None
    return curves, learner.to_q_table(len(keys), keys), coverage, learner._random.random()


def assert_same(python, compiled) -> None:  # type: ignore[no-untyped-def]
    (py_curves, py_q, py_coverage, py_next), (c_curves, c_q, c_coverage, c_next) = python, compiled
    for a, b in zip(py_curves, c_curves, strict=True):
        for field in a._fields:
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    np.testing.assert_array_equal(py_q, c_q)
    assert py_coverage == c_coverage
    assert py_next == c_next, "the learner's generator must be left where the Python loop leaves it"


@pytest.mark.parametrize("env_id,kwargs", GRID_WORLDS, ids=["lattice", "noise"])
@pytest.mark.parametrize("prior_use", PRIOR_USES)
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_compiled_and_python_loops_give_identical_curves(
    env_id: str, kwargs: dict, prior_use: str, seed: int
) -> None:
    python = run(env_id, kwargs, prior_use, seed, compiled=False)
    assert python[0][1].steps.sum() > 500, "too short a run to compare"
    assert_same(python, run(env_id, kwargs, prior_use, seed, compiled=True))


@pytest.mark.parametrize("prior_use", PRIOR_USES)
def test_uniform_prior_curves_are_identical(prior_use: str) -> None:
    env_id, kwargs = GRID_WORLDS[0]
    python = run(env_id, kwargs, prior_use, 4, compiled=False, uniform=True)
    assert_same(python, run(env_id, kwargs, prior_use, 4, compiled=True, uniform=True))


@pytest.mark.parametrize("prior_use", ["explore", "prune"])
def test_a_remote_prior_gives_the_same_curves_compiled(store: PriorClient, prior_use: str) -> None:
    env = gym.make("actionpriors/LatticeMaze-v0", height=11, width=11, task_seed=2)
    keys = Occupancy8Encoder().keys(env.unwrapped.all_observations())
    store.create_domain("maze", list(env.unwrapped.action_names), encoder=Occupancy8Encoder().name)
    store.submit_q_function("maze", np.random.default_rng(3).normal(size=(len(keys), 4)), keys)
    results = []
    for compiled in (False, True):
        prior = RemotePrior(store, "maze")
        config = QLearnerConfig(prior_use=prior_use)  # type: ignore[arg-type]
        learner = QLearner(4, prior, Occupancy8Encoder(), config, np.random.default_rng(9))
        curves = [learner.learn_tabular(env, 30, seed=4, compiled=compiled)]
        q = learner.to_q_table(len(keys), keys)
        results.append((curves, q, prior.coverage(), learner._random.random()))
    assert_same(*results)
    assert not fastloop.supports(RemotePrior(store, "maze", refresh_every=60.0)), "it may refresh mid-run"


class CountingPrior(UniformPrior):
    """A prior whose sample the kernel cannot know: it must run in Python."""

    def __init__(self) -> None:
        super().__init__(4)
        self.calls = 0

    def sample(self, key: str, rng) -> int:  # type: ignore[no-untyped-def]
        self.calls += 1
        return super().sample(key, rng)


def test_an_unknown_prior_runs_the_python_loop_unless_compiled_is_insisted_on() -> None:
    env = gym.make("actionpriors/LatticeMaze-v0", height=9, width=9, task_seed=1)
    prior = CountingPrior()
    learner = QLearner(4, prior, Occupancy8Encoder(), QLearnerConfig(), np.random.default_rng(0))
    learner.learn_tabular(env, 5, seed=0)
    assert prior.calls > 0
    with pytest.raises(TypeError, match="CountingPrior"):
        learner.learn_tabular(env, 5, compiled=True)


def test_the_experiments_record_the_compiled_loop(tmp_path: Path) -> None:
    with embedded_store(tmp_path / "store") as url:
        result = CliRunner().invoke(
            app, ["experiment", "lattice", "--quick", "--store-url", url, "--out", str(tmp_path / "out")]
        )
    assert result.exit_code == 0, result.output
    recorded = json.loads((tmp_path / "out" / "results.json").read_text())["learner_loop"]
    assert recorded == fastloop.loop_name() and recorded.startswith("numba ")


WITHOUT_NUMBA = """
import sys
sys.modules["numba"] = None  # as if the fast extra were not installed
import json, gymnasium as gym, numpy as np
import actionpriors.envs
from actionpriors import fastloop
from actionpriors.encoders import Occupancy8Encoder
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.priors import UniformPrior
env = gym.make("actionpriors/LatticeMaze-v0", height=9, width=9, task_seed=1)
learner = QLearner(4, UniformPrior(4), Occupancy8Encoder(), QLearnerConfig(), np.random.default_rng(5))
returns = learner.learn_tabular(env, 20, seed=0).returns.tolist()
try:
    learner.learn_tabular(env, 1, compiled=True)
    refused = ""
except RuntimeError as error:
    refused = str(error)
print(json.dumps({"loop": fastloop.loop_name(), "returns": returns, "refused": refused}))
"""


def test_without_numba_the_python_loop_runs_and_says_so() -> None:
    done = subprocess.run([sys.executable, "-c", WITHOUT_NUMBA], capture_output=True, text=True, check=True)
    answer = json.loads(done.stdout)
    assert answer["loop"] == "python"
    assert "action-priors[fast]" in answer["refused"]
    env = gym.make("actionpriors/LatticeMaze-v0", height=9, width=9, task_seed=1)
    learner = QLearner(4, UniformPrior(4), Occupancy8Encoder(), QLearnerConfig(), np.random.default_rng(5))
    assert learner.learn_tabular(env, 20, seed=0, compiled=True).returns.tolist() == answer["returns"]
