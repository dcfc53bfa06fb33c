"""RemotePrior: the store's priors in a training loop with a bounded number of HTTP requests."""

import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from actionpriors.adapters.frozen_lake import frozen_lake, lake_encoder
from actionpriors.client import PriorClient
from actionpriors.encoders import FunctionEncoder, StateEncoder
from actionpriors.errors import DomainMismatchError, NotFoundError
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.priors import ActionPrior, TablePrior
from actionpriors.remote import RemotePrior
from actionpriors.task_contributions import contribute
from actionpriors.tasks import optimal_q
from priorstore.app import create_app
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]
MAP = ["SFFF", "FHFH", "FFFH", "HFFG"]


class Clock:
    """A clock the test advances, so 'every N seconds' does not depend on machine speed."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def http(tmp_path) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}"))) as app:
        yield app


@pytest.fixture
def responses(http: TestClient) -> list[httpx.Response]:
    """Every HTTP answer the app gives, counted where the client cannot hide any."""
    seen: list[httpx.Response] = []
    http.event_hooks["response"].append(seen.append)
    return seen


def seeded(http: httpx.Client) -> PriorClient:
    client = PriorClient(http_client=http)
    client.create_domain("maze", ACTIONS, pseudocount=1.0)
    client.submit_q_function("maze", np.array([[0, 0, 0, 1.0], [1.0, 0, 0, 0]]), ["a", "b"])
    return client


def test_matches_the_snapshot_and_falls_back_to_alpha0(client: TestClient) -> None:
    store = seeded(client)
    prior: ActionPrior = RemotePrior(store, "maze")
    assert isinstance(prior, RemotePrior) and prior.version == 1 and prior.n_actions == 4
    snapshot = store.snapshot("maze")
    assert snapshot is not None
    local = TablePrior.from_snapshot(snapshot)
    for key in ("a", "b", "never-seen"):
        np.testing.assert_array_equal(prior.probs(key), local.probs(key))
    np.testing.assert_allclose(prior.probs("never-seen"), 0.25)
    rng = np.random.default_rng(0)
    draws = np.bincount([prior.sample("a", rng) for _ in range(4000)], minlength=4) / 4000
    np.testing.assert_allclose(draws, [0.2, 0.2, 0.2, 0.4], atol=0.03)


def test_a_long_loop_makes_a_handful_of_requests(http: TestClient, responses: list[httpx.Response]) -> None:
    store = seeded(http)
    clock = Clock()
    prior = RemotePrior(store, "maze", refresh_every=0.3, clock=clock)
    before = len(responses)
    rng = np.random.default_rng(1)
    keys = ["a", "b", "c"]
    for step in range(100_000):
        clock.now += 1e-5  # 100k steps = 1 simulated second
        key = keys[step % 3]
        prior.probs(key)
        prior.sample(key, rng)
    assert len(responses) - before == 3 == prior.requests - 1  # at t = 0.3, 0.6 and 0.9
    assert all(r.status_code == 304 for r in responses[before:])


def test_without_refresh_every_there_is_no_request_after_construction(
    http: TestClient, responses: list[httpx.Response]
) -> None:
    prior = RemotePrior(seeded(http), "maze")
    before = len(responses)
    rng = np.random.default_rng(2)
    start = time.perf_counter()
    for _ in range(100_000):
        prior.sample("a", rng)
    per_call = (time.perf_counter() - start) / 100_000
    assert len(responses) == before and prior.requests == 1
    assert per_call < 20e-6  # a dict look-up and a bisection, not I/O


def test_refresh_picks_up_new_counts_and_costs_a_304_otherwise(
    http: TestClient, responses: list[httpx.Response]
) -> None:
    store = seeded(http)
    prior = RemotePrior(store, "maze")
    old = prior.probs("a").copy()
    assert prior.refresh() is False and responses[-1].status_code == 304 and responses[-1].content == b""
    assert prior.version == 1

    store.submit_q_function("maze", np.array([[0, 0, 0, 1.0]] * 6), ["a"] * 6)
    assert prior.probs("a").tolist() == old.tolist()  # nothing changes until a refresh
    assert prior.refresh() is True and prior.version == 2
    np.testing.assert_allclose(prior.probs("a"), [1 / 11, 1 / 11, 1 / 11, 8 / 11])
    assert prior.refresh() is False and prior.requests == 4


def test_automatic_refresh_in_the_loop(http: TestClient) -> None:
    store = seeded(http)
    clock = Clock()
    prior = RemotePrior(store, "maze", refresh_every=10.0, clock=clock)
    store.submit_q_function("maze", np.array([[0, 1.0, 0, 0]] * 3), ["new"] * 3)
    np.testing.assert_allclose(prior.probs("new"), 0.25)
    clock.now = 10.0
    np.testing.assert_allclose(prior.probs("new"), [1 / 7, 4 / 7, 1 / 7, 1 / 7])
    assert prior.version == 2


def test_a_failed_automatic_refresh_keeps_the_table(http: TestClient) -> None:
    store = seeded(http)
    clock = Clock()
    prior = RemotePrior(store, "maze", refresh_every=1.0, clock=clock)
    expected = prior.probs("a").copy()
    store.delete_domain("maze")
    clock.now = 5.0
    np.testing.assert_array_equal(prior.probs("a"), expected)
    assert isinstance(prior.last_error, NotFoundError) and prior.requests == 2
    prior.probs("a")  # not due again yet: no request
    assert prior.requests == 2
    with pytest.raises(NotFoundError):
        prior.refresh()


@pytest.mark.parametrize(
    ("actions", "encoder"), [(["N", "S", "E"], "state.v1"), (ACTIONS, "occ8.v1")], ids=["actions", "encoder"]
)
def test_a_remote_prior_refuses_a_refresh_from_a_domain_made_again_differently(
    store: PriorClient, actions: list[str], encoder: str
) -> None:
    store.create_domain("maze", ACTIONS, encoder="state.v1")
    store.submit_q_function("maze", np.eye(4), ["a", "b", "c", "d"])
    clock = Clock()
    prior = RemotePrior(store, "maze", refresh_every=1.0, clock=clock)
    before = prior.probs("a").copy()
    store.delete_domain("maze")
    store.create_domain("maze", actions, encoder=encoder)
    store.submit_q_function("maze", np.eye(len(actions))[:3], ["a", "b", "c"])
    with pytest.raises(DomainMismatchError):
        prior.refresh()
    clock.now = 5.0  # an automatic refresh keeps the table the learner was built with
    np.testing.assert_array_equal(prior.probs("a"), before)
    assert isinstance(prior.last_error, DomainMismatchError)
    assert (prior.n_actions, prior.table.n_actions, prior.actions, prior.encoder) == (
        4,
        4,
        ACTIONS,
        "state.v1",
    )


def test_a_remote_prior_carries_the_domain_encoder_and_counts_its_coverage(store: PriorClient) -> None:
    task = frozen_lake(MAP)
    store.create_domain("lake", list(task.action_names), encoder="lake4.v1")
    contribute(store, "lake", task, lake_encoder(task), optimal_q(task, 0.95))
    prior = RemotePrior(store, "lake")
    assert prior.encoder == "lake4.v1"
    with pytest.raises(ValueError, match="encoder"):
        QLearner(4, prior, StateEncoder(), QLearnerConfig(), np.random.default_rng(0))
    learner = QLearner(4, prior, lake_encoder(task), QLearnerConfig(), np.random.default_rng(0))
    learner.learn(task.env, 20, seed=0)
    assert prior.coverage().hits > 0 and prior.coverage().share > 0.5
    # The same learning with keys the store never saw: every look-up misses, and it shows.
    wrong = FunctionEncoder("lake4.v1", lambda obs: f"nowhere{obs}")
    before = prior.coverage()
    QLearner(4, prior, wrong, QLearnerConfig(), np.random.default_rng(0)).learn(task.env, 5, seed=0)
    assert prior.coverage().hits == before.hits and prior.coverage().misses > before.misses
    prior.refresh()  # counts survive a refresh
    assert prior.coverage().misses > before.misses
