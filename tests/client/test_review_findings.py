"""What a review of the SDK found, each pinned by the test that first failed."""

from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from actionpriors.client import AsyncPriorClient, PriorClient
from actionpriors.errors import DomainMismatchError, PermissionDeniedError
from actionpriors.priors import TablePrior
from actionpriors.remote import RemotePrior
from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store import api_keys

ACTIONS = ["N", "S", "E", "W"]


def test_a_json_snapshot_of_a_domain_with_no_counts_parses(store: PriorClient) -> None:
    store.create_domain("maze", ACTIONS, pseudocount=[1.0, 2.0, 3.0, 4.0])
    snapshot = store.snapshot("maze", format="json")
    assert snapshot is not None and snapshot["observations"] == []
    assert snapshot["alpha"].shape == (0, 4)
    prior = TablePrior.from_snapshot(snapshot)
    assert prior.probs("anything").tolist() == [0.1, 0.2, 0.3, 0.4]


@pytest.fixture
def secured(tmp_path) -> Iterator[tuple[TestClient, dict[str, str]]]:
    """A store that demands keys, with a domain made by its admin, and a key per role."""
    settings = Settings(database_url=f"sqlite:///{tmp_path / 's.sqlite'}", require_auth=True)
    with TestClient(create_app(settings)) as http:
        engine = http.app.state.engine  # type: ignore[attr-defined]
        made = {role: api_keys.create(engine, role)[0] for role in ("admin", "writer", "reader")}
        PriorClient(http_client=http, api_key=made["admin"]).create_domain("maze", ACTIONS)
        yield http, made


@pytest.mark.parametrize("role", ["writer", "reader"])
def test_ensure_domain_with_a_key_that_may_not_create_reuses_the_domain(
    secured: tuple[TestClient, dict[str, str]], role: str
) -> None:
    http, made = secured
    client = PriorClient(http_client=http, api_key=made[role])
    assert client.ensure_domain("maze", ACTIONS).name == "maze"
    with pytest.raises(DomainMismatchError):
        client.ensure_domain("maze", ["N", "S"])
    with pytest.raises(PermissionDeniedError):  # a domain it would have to create: still refused
        client.ensure_domain("other", ACTIONS)


async def test_the_async_ensure_domain_reuses_the_domain_for_a_writer(
    secured: tuple[TestClient, dict[str, str]],
) -> None:
    http, made = secured
    transport = httpx.ASGITransport(app=http.app)
    async with httpx.AsyncClient(transport=transport, base_url="http://store") as inner:
        client = AsyncPriorClient(http_client=inner, api_key=made["writer"])
        assert (await client.ensure_domain("maze", ACTIONS)).name == "maze"
        with pytest.raises(PermissionDeniedError):
            await client.ensure_domain("other", ACTIONS)


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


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
