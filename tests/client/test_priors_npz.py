"""The SDK asks for big prior queries' answers as npz: `priors` returns exactly what it did
from the JSON answer (the same types, values to the bit, the order asked), sync and async."""

import dataclasses
import math
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from actionpriors.client import AsyncPriorClient, PriorClient, wire
from actionpriors.client import priors as prior_reads
from actionpriors.client.types import Priors
from priorstore.app import create_app
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]
NPZ = "application/x-npz"


@pytest.fixture
def http(database_url: str) -> Iterator[TestClient]:
    """A store with "grid" (three contributions, tagged, one retracted) and "fade" (a half-life)."""
    with TestClient(create_app(Settings(database_url=database_url, access_log=False))) as client:
        sdk = PriorClient(http_client=client)
        sdk.create_domain("grid", ACTIONS, pseudocount=[0.5, 1.0, 1.5, 2.0])
        sdk.submit_q_function("grid", np.eye(4)[[0, 1, 2]], ["x", "y", "é🙂"], tags={"task": "1"})
        sdk.submit_q_function("grid", np.eye(4)[[3, 3]], ["x", "z"], tags={"task": "2"})
        [gone] = sdk.submit_q_function("grid", np.eye(4)[[0]], ["y"], tags={"task": "2"})
        sdk.retract("grid", gone.id)
        sdk.create_domain("fade", ACTIONS, half_life=2.0)
        sdk.submit_q_function("fade", np.eye(4)[[0, 1]], ["x", "y"])
        sdk.submit_q_function("fade", np.eye(4)[[2]], ["x"])
        yield client


@pytest.fixture
def answers(http: TestClient) -> list[str]:
    """The content type of each prior query's answer the SDK receives."""
    seen: list[str] = []

    def record(response: httpx.Response) -> None:
        if response.request.url.path.endswith("/priors/query"):
            seen.append(response.headers["content-type"])

    http.event_hooks["response"].append(record)
    return seen


def from_json(http: TestClient, domain: str, keys: list[str], mode: str, **fields: object) -> Priors:
    """The JSON answer to the same query, parsed as the SDK parses it."""
    body = {"observations": keys, "mode": mode, **{k: v for k, v in fields.items() if v is not None}}
    response = http.post(f"/v1/domains/{domain}/priors/query", json=body)
    assert response.status_code == 200 and response.headers["content-type"] == "application/json"
    return wire.parse_priors(response)


def assert_identical(got: Priors, expected: Priors) -> None:
    for field in dataclasses.fields(Priors):
        value, reference = getattr(got, field.name), getattr(expected, field.name)
        assert type(value) is type(reference), field.name
        if isinstance(reference, np.ndarray):
            assert value.dtype == reference.dtype and value.shape == reference.shape, field.name
            assert value.tobytes() == reference.tobytes(), field.name  # to the bit
            assert value.flags.writeable, field.name
        else:
            assert value == reference, field.name
            if isinstance(reference, list):
                assert [type(v) for v in value] == [type(v) for v in reference], field.name


KEYS = ["z", "x", "never", "é🙂", "x", "y", "never"]
READS = [
    ("grid", "mean", {}),
    ("grid", "alpha", {}),
    ("grid", "sample", {"seed": 11}),
    ("grid", "alpha", {"as_of": 2}),
    ("grid", "alpha", {"exclude_tags": {"task": "1"}}),
    ("grid", "sample", {"seed": 2, "only_tags": ["task:2"], "as_of": 3}),
    ("grid", "alpha", {"half_life": 1.0}),
    ("grid", "alpha", {"half_life": math.inf}),
    ("fade", "alpha", {}),
    ("fade", "sample", {"seed": 4}),
]


def _wire_fields(options: dict) -> dict:
    """The SDK's keyword arguments as the JSON body has them."""
    fields = dict(options)
    if "exclude_tags" in fields:
        fields["exclude_tag"] = [f"{k}:{v}" for k, v in fields.pop("exclude_tags").items()]
    if "only_tags" in fields:
        fields["only_tag"] = fields.pop("only_tags")
    if "half_life" in fields:
        fields.update(wire.half_life_wire(fields.pop("half_life")))
    return fields


@pytest.mark.parametrize(("domain", "mode", "options"), READS, ids=lambda v: str(v))
def test_an_npz_answer_gives_what_the_json_answer_gave(
    http: TestClient,
    answers: list[str],
    monkeypatch: pytest.MonkeyPatch,
    domain: str,
    mode: str,
    options: dict,
) -> None:
    monkeypatch.setattr(prior_reads, "NPZ_ANSWER_KEYS", 1)
    got = PriorClient(http_client=http).priors(domain, KEYS, mode, **options)  # type: ignore[arg-type]
    assert answers == [NPZ]
    assert_identical(got, from_json(http, domain, KEYS, mode, **_wire_fields(options)))
    assert got.observations == KEYS


def test_the_sdk_asks_for_npz_from_its_threshold(http: TestClient, answers: list[str]) -> None:
    client = PriorClient(http_client=http)
    small = [f"k{i}" for i in range(prior_reads.NPZ_ANSWER_KEYS - 1)]
    big = [*small, "x"]
    got_small, got_big = client.priors("grid", small, "alpha"), client.priors("grid", big, "sample", 5)
    assert answers == ["application/json", NPZ]
    assert_identical(got_small, from_json(http, "grid", small, "alpha"))
    assert_identical(got_big, from_json(http, "grid", big, "sample", seed=5))


def test_a_chunked_query_merges_npz_answers_in_the_order_asked(
    http: TestClient, answers: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    client = PriorClient(http_client=http)
    keys = [*KEYS, *(f"k{i}" for i in range(10))]
    whole = client.priors("grid", keys, "sample", 9)
    monkeypatch.setattr(prior_reads, "NPZ_ANSWER_KEYS", 1)
    monkeypatch.setattr(prior_reads, "QUERY_CHUNK_KEYS", 5)
    chunked = client.priors("grid", keys, "sample", 9)
    assert answers == ["application/json", *[NPZ] * 4]
    assert chunked.observations == keys and chunked.known.tolist() == whole.known.tolist()
    assert chunked.priors[:5].tobytes() == whole.priors[:5].tobytes()  # chunk 0 keeps the seed
    alpha = client.priors("grid", keys, "alpha")
    monkeypatch.setattr(prior_reads, "QUERY_CHUNK_KEYS", 50_000)
    assert_identical(alpha, client.priors("grid", keys, "alpha"))


async def test_the_async_client_reads_npz_answers_alike(
    database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(prior_reads, "NPZ_ANSWER_KEYS", 1)
    app = create_app(Settings(database_url=database_url, access_log=False))
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://store") as http:
            client = AsyncPriorClient(http_client=http)
            await client.create_domain("grid", ACTIONS)
            await client.submit_q_function("grid", np.eye(4)[[0, 1]], ["x", "y"])
            got = await client.priors("grid", KEYS, "sample", 3)
            response = await http.post(
                "/v1/domains/grid/priors/query", json={"observations": KEYS, "mode": "sample", "seed": 3}
            )
            assert response.headers["content-type"] == "application/json"
            assert_identical(got, wire.parse_priors(response))
