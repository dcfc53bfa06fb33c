"""The SDK's side of decay by version: a domain's half_life, reads that override it or turn it
off, the half-life used and the effective counts in the typed answers, and a RemotePrior."""

import math

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from actionpriors.client import AsyncPriorClient, PriorClient
from actionpriors.client.domains import ensure_domain
from actionpriors.errors import DomainMismatchError, UnprocessableEntityError
from actionpriors.remote import RemotePrior

ACTIONS = ["N", "S", "E", "W"]
NORTH, EAST = [1.0, 0, 0, 0], [0, 0, 1.0, 0]


@pytest.fixture
def store(client: TestClient) -> PriorClient:
    """N at "a" (v1), E at "a" (v2), N at "b" (v3), in a domain with a half-life of 1 version."""
    sdk = PriorClient(http_client=client)
    domain = sdk.create_domain("fade", ACTIONS, pseudocount=1.0, half_life=1)
    assert domain.half_life == 1.0
    sdk.submit_q_function("fade", np.array([NORTH]), ["a"])
    sdk.submit_q_function("fade", np.array([EAST]), ["a"], format="json")
    sdk.submit_q_function("fade", np.array([NORTH]), ["b"])
    return sdk


def test_priors_decay_by_the_domains_half_life_or_the_one_asked_for(store: PriorClient) -> None:
    # V=3, H=1: a: N 2^-2, E 2^-1; b: N 1.
    decayed = store.priors("fade", ["a", "b", "c"], mode="alpha")
    np.testing.assert_array_equal(decayed.priors, [[1.25, 1, 1.5, 1], [2, 1, 1, 1], [1, 1, 1, 1]])
    assert decayed.half_life == 1.0
    np.testing.assert_array_equal(decayed.effective_counts, [0.75, 1.0, 0.0])
    # H=2 as of 2: a: N 2^-0.5, E 1.
    slower = store.priors("fade", ["a"], mode="alpha", half_life=2, as_of=2)
    np.testing.assert_allclose(slower.priors, [[1 + 2**-0.5, 1, 2, 1]])
    undecayed = store.priors("fade", ["a"], mode="alpha", half_life=math.inf)
    np.testing.assert_array_equal(undecayed.priors, [[2, 1, 2, 1]])
    assert undecayed.half_life is None and undecayed.effective_counts is None


@pytest.mark.parametrize("format", ["npz", "json"])
def test_a_decayed_snapshot_names_its_half_life_and_revalidates(store: PriorClient, format: str) -> None:
    snapshot = store.snapshot("fade", format=format)  # type: ignore[arg-type]
    assert snapshot is not None and snapshot["half_life"] == 1.0
    np.testing.assert_array_equal(snapshot["alpha"], [[1.25, 1, 1.5, 1], [2, 1, 1, 1]])
    np.testing.assert_array_equal(snapshot["effective_counts"], [0.75, 1.0])
    assert snapshot["etag"].endswith('.d1.0"')
    assert store.snapshot("fade", snapshot["etag"], format=format) is None  # type: ignore[arg-type]
    other = store.snapshot("fade", snapshot["etag"], format=format, half_life=4)  # type: ignore[arg-type]
    assert other is not None and other["half_life"] == 4.0


def test_bad_half_lives_are_refused_by_the_store(store: PriorClient) -> None:
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(UnprocessableEntityError):
            store.priors("fade", ["a"], half_life=bad)
        with pytest.raises(UnprocessableEntityError):
            store.snapshot("fade", half_life=bad)
    for bad in (-2.0, math.nan, math.inf):
        with pytest.raises(UnprocessableEntityError):
            store.create_domain("bad", ACTIONS, half_life=bad)


def test_ensure_domain_passes_the_half_life_and_checks_it(store: PriorClient) -> None:
    assert store.ensure_domain("fade", ACTIONS, half_life=1).half_life == 1.0
    with pytest.raises(DomainMismatchError):
        store.ensure_domain("fade", ACTIONS, half_life=2)
    assert ensure_domain(store, "new", ACTIONS, half_life=5).half_life == 5.0
    assert store.get_domain("new").half_life == 5.0


def test_a_remote_prior_serves_the_decayed_counts(store: PriorClient) -> None:
    decayed = RemotePrior(store, "fade")
    assert decayed.half_life_used == 1.0
    np.testing.assert_allclose(decayed.probs("a"), np.array([1.25, 1, 1.5, 1]) / 4.75)
    plain = RemotePrior(store, "fade", half_life=math.inf)
    assert plain.half_life_used is None
    np.testing.assert_allclose(plain.probs("a"), np.array([2, 1, 2, 1]) / 6)
    assert not decayed.refresh()  # the same version and half-life: a 304


async def test_the_async_client_takes_the_half_life_too(client: TestClient) -> None:
    transport = httpx.ASGITransport(app=client.app)
    async with httpx.AsyncClient(transport=transport, base_url="http://store") as raw:
        sdk = AsyncPriorClient(http_client=raw)
        assert (await sdk.ensure_domain("fade", ACTIONS, pseudocount=1.0, half_life=1)).half_life == 1.0
        await sdk.submit_q_function("fade", np.array([NORTH]), ["a"])
        await sdk.submit_q_function("fade", np.array([EAST]), ["a"])
        priors = await sdk.priors("fade", ["a"], mode="alpha", half_life=1)
        np.testing.assert_array_equal(priors.priors, [[1.5, 1, 2, 1]])
        np.testing.assert_array_equal(priors.effective_counts, [1.5])
        snapshot = await sdk.snapshot("fade", half_life=math.inf)
        assert snapshot is not None and snapshot.get("half_life") is None
