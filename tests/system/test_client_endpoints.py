"""The SDK covers every endpoint the README lists, against a real `priorstore serve`:
info, metrics, export and import, keys, `ensure_domain`; errors say what failed; and keys
that are not strings are refused before anything is sent."""

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import actionpriors
from actionpriors import (
    AsyncPriorClient,
    AuthenticationError,
    DomainMismatchError,
    PriorClient,
    UnprocessableEntityError,
    ensure_domain,
)

from ..support import running_server

ACTIONS = ["N", "S", "E", "W"]
Q = np.array([[1.0, 0, 0, 0], [0, 0, 2, 0]])


@pytest.fixture
def server(tmp_path: Path) -> Iterator[str]:
    with running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url:
        yield base_url


@pytest.fixture
def client(server: str) -> Iterator[PriorClient]:
    with PriorClient(base_url=server, api_key="") as client:
        yield client


def test_info_and_metrics(client: PriorClient, server: str, tmp_path: Path) -> None:
    info = client.info()
    assert (info.url, info.docs) == (server, f"{server}/docs")
    assert info.database == str(tmp_path / "store.sqlite")
    assert info.schema_revision == info.schema_head and info.schema_revision is not None
    assert (info.auth, info.workers) == (False, 1)
    client.ensure_domain("maze", ACTIONS, pseudocount=1.0)
    client.submit_q_function("maze", Q, ["a", "b"])
    text = client.metrics()
    assert 'priorstore_contributions_applied_total{kind="q_function"} 1.0' in text
    assert 'priorstore_domain_version{domain="maze"} 1.0' in text


def test_ensure_domain_runs_twice_and_refuses_other_actions(client: PriorClient) -> None:
    first = client.ensure_domain("maze", ACTIONS, description="shared", pseudocount=1.0)
    again = ensure_domain(
        client, "maze", ACTIONS, pseudocount=1.0
    )  # the top-level form, as the experiments call it
    assert again.created_at == first.created_at and len(client.list_domains()) == 1
    with pytest.raises(DomainMismatchError) as caught:
        client.ensure_domain("maze", ["N", "S"], pseudocount=1.0)
    assert caught.value.status == 409 and caught.value.details["existing"] == ACTIONS
    assert isinstance(caught.value, ValueError)  # what lifelong.ensure_domain raised before
    from actionpriors.client.domains import ensure_domain as home_ensure_domain

    assert home_ensure_domain is actionpriors.ensure_domain


def test_export_then_import_into_another_store(client: PriorClient, tmp_path: Path) -> None:
    client.ensure_domain("maze", ACTIONS, pseudocount=1.0)
    client.submit_q_function("maze", Q, ["a", "b"], label="task-0")
    document = client.export_domain("maze")
    assert document["domain"]["name"] == "maze" and len(document["contributions"]) == 1
    with (
        running_server(f"sqlite:///{tmp_path / 'other.sqlite'}") as other_url,
        PriorClient(base_url=other_url, api_key="") as other,
    ):
        first = other.import_domain(document)
        again = other.import_domain(document)
        assert (first.imported, first.already_present) == (1, 0)
        assert (again.imported, again.already_present, again.version) == (0, 1, first.version)
        np.testing.assert_allclose(
            other.priors("maze", ["a", "b"], mode="alpha").priors,
            client.priors("maze", ["a", "b"], mode="alpha").priors,
        )


def test_keys_create_list_revoke(client: PriorClient, server: str) -> None:
    admin = client.create_key("admin", label="ops")
    assert admin.key is not None and admin.key.startswith("ps_") and admin.role == "admin"
    time.sleep(1.1)  # the server remembers "auth is off" for AUTH_CACHE_SECONDS
    with pytest.raises(AuthenticationError):
        client.list_keys()  # the first key turned auth on
    with PriorClient(base_url=server, api_key=admin.key) as authed:
        reader = authed.create_key("reader", domain="maze")
        listed = authed.list_keys()
        assert [(k.prefix, k.role, k.domain, k.key) for k in listed] == [
            (admin.prefix, "admin", None, None),
            (reader.prefix, "reader", "maze", None),
        ]
        revoked = authed.revoke_key(reader.prefix)
        assert revoked.revoked_at is not None
        assert authed.info().auth is True


async def test_the_async_twin_has_the_same_methods(server: str) -> None:
    async with AsyncPriorClient(base_url=server, api_key="") as client:
        first = await client.ensure_domain("maze", ACTIONS, pseudocount=1.0)
        assert (await client.ensure_domain("maze", ACTIONS, pseudocount=1.0)).created_at == first.created_at
        await client.submit_q_function("maze", Q, ["a", "b"])
        assert (await client.info()).auth is False
        assert "priorstore_rows_ingested_total" in await client.metrics()
        document = await client.export_domain("maze")
        assert (await client.import_domain(document)).already_present == 1
        admin = await client.create_key("admin")
    async with AsyncPriorClient(base_url=server, api_key=admin.key) as authed:
        assert [k.prefix for k in await authed.list_keys()] == [admin.prefix]
        assert (await authed.revoke_key(admin.prefix)).revoked_at is not None


def test_str_of_an_error_has_status_type_message_and_details(client: PriorClient) -> None:
    client.ensure_domain("maze", ACTIONS, pseudocount=1.0)
    with pytest.raises(UnprocessableEntityError) as caught:
        client.submit_q_function("maze", np.ones((2, 3)), ["a", "b"], format="json")
    text = str(caught.value)
    assert text.startswith("422 invalid_input: each q row must have 4 values, one per action")
    assert '"expected": 4' in text and '"got": 3' in text


@pytest.mark.parametrize(
    "observations",
    [[1, 2], ["a", 2.5], np.array([1, 2]), ["a", None], ["a", ["b"]]],
    ids=["ints", "a float", "an int array", "None", "a list"],
)
def test_keys_that_are_not_strings_are_refused_before_sending(client: PriorClient, observations) -> None:
    client.ensure_domain("maze", ACTIONS, pseudocount=1.0)
    with pytest.raises(TypeError, match="observation keys must be strings"):
        client.submit_q_function("maze", Q, observations)
    with pytest.raises(TypeError, match="observation keys must be strings"):
        client.priors("maze", list(observations))
    with pytest.raises(TypeError, match="observation keys must be strings"):
        client.submit_trajectories("maze", [[(observations[1], "N")]])
    assert client.get_domain("maze").version == 0  # nothing was counted
