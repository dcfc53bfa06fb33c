"""Bugs found by the adversarial review of the service, each pinned by the request that showed it."""

import threading
from collections.abc import Callable

from fastapi.testclient import TestClient
from httpx import Response
from sqlalchemy import Engine

from priorstore.store import api_keys

TWINS = 6
ROUNDS = 30  # races that a round of twins hits only now and then


def _herd(n: int, request: Callable[[int], Response]) -> list[Response]:
    """`request(i)` from n threads released together; the answers."""
    start = threading.Barrier(n)
    answers: list[Response] = []

    def run(i: int) -> None:
        start.wait()
        answers.append(request(i))

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return answers


def test_concurrent_twins_of_a_key_creation_leave_one_live_key_and_no_500(
    client: TestClient, engine: Engine
) -> None:
    """On PostgreSQL, twins that lost the Idempotency-Key to a concurrent twin and then waited
    on the same row lock lost again to each other: the second loss was a 500."""
    secret, _ = api_keys.create(engine, "admin")
    admin = {"Authorization": f"Bearer {secret}"}
    headers = {**admin, "Idempotency-Key": "twin"}
    answers = _herd(TWINS, lambda _: client.post("/v1/keys", json={"role": "reader"}, headers=headers))
    assert [answer.status_code for answer in answers] == [201] * TWINS
    listed = client.get("/v1/keys", headers=admin).json()["keys"]
    live = [k["prefix"] for k in listed if k["role"] == "reader" and k["revoked_at"] is None]
    assert len(live) == 1 and live[0] in {answer.json()["prefix"] for answer in answers}


def test_revoking_a_prefix_no_key_can_have_is_a_404_on_every_database(
    client: TestClient, engine: Engine
) -> None:
    """A NUL in the prefix reached PostgreSQL, which refuses it in text: a 500."""
    secret, _ = api_keys.create(engine, "admin")
    admin = {"Authorization": f"Bearer {secret}"}
    for prefix in ("%00", "ab%00cdef", "x" * 300):
        answer = client.delete(f"/v1/keys/{prefix}", headers=admin)
        assert answer.status_code == 404 and answer.json()["error"]["type"] == "not_found"
    assert len(client.get("/v1/keys", headers=admin).json()["keys"]) == 1


def test_the_hot_reads_refuse_a_domain_name_with_a_trailing_newline_as_every_route_does(
    client: TestClient,
) -> None:
    """Python's `$` matches before a final newline, so the hot GETs took `d\\n` for a name
    (a 404) where FastAPI's pattern refuses it (a 422)."""
    assert client.post("/v1/domains", json={"name": "d", "actions": ["a", "b"]}).status_code == 201
    for path in ("/v1/domains/d%0A", "/v1/domains/d%0A/priors?obs=x", "/v1/domains/d%0A/snapshot"):
        answer = client.get(path)
        assert answer.status_code == 422, path
        assert answer.json()["error"]["details"][0]["loc"] == ["path", "name"]


def test_concurrent_twins_of_a_domain_creation_all_get_the_domain(client: TestClient) -> None:
    """On PostgreSQL a twin could miss the first's Idempotency-Key, then see its name
    committed a statement later: a 409 for a retry of the very request that made it."""
    for round_ in range(ROUNDS):

        def create(_: int, name: str = f"twin{round_}") -> Response:
            body = {"name": name, "actions": ["a", "b"]}
            return client.post("/v1/domains", json=body, headers={"Idempotency-Key": f"make-{name}"})

        answers = _herd(TWINS, create)
        assert sorted(answer.status_code for answer in answers) == [201] * TWINS, round_
    assert len(client.get("/v1/domains").json()["domains"]) == ROUNDS
