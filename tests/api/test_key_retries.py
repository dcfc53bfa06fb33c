"""A retried key creation leaves one live key, whose secret the caller has.

Only a key's hash is stored, so a retry cannot be shown the first secret: it revokes the key
the first attempt made and answers with a new one. Without an Idempotency-Key, a retry after
a lost answer left a live key whose secret nobody saw.
"""

from fastapi.testclient import TestClient
from sqlalchemy import Engine

from priorstore.store import api_keys

from ..support import herd

READER = {"role": "reader", "label": "ci"}
TWINS = 6


def _admin(client: TestClient, engine: Engine) -> dict[str, str]:
    secret, _ = api_keys.create(engine, "admin")
    return {"Authorization": f"Bearer {secret}"}


def _works(client: TestClient, secret: str) -> bool:
    return client.get("/v1/domains", headers={"Authorization": f"Bearer {secret}"}).status_code == 200


def test_a_retried_creation_replaces_the_key_it_made(client: TestClient, engine: Engine) -> None:
    admin = _admin(client, engine)
    headers = {**admin, "Idempotency-Key": "make-ci-reader"}
    first = client.post("/v1/keys", json=READER, headers=headers)
    retry = client.post("/v1/keys", json=READER, headers=headers)
    assert first.status_code == retry.status_code == 201
    assert first.json()["key"] != retry.json()["key"]
    assert not _works(client, first.json()["key"]) and _works(client, retry.json()["key"])
    readers = [k for k in client.get("/v1/keys", headers=admin).json()["keys"] if k["role"] == "reader"]
    assert [k["prefix"] for k in readers if k["revoked_at"] is None] == [retry.json()["prefix"]]
    assert len(readers) == 2


def test_the_same_idempotency_key_with_another_body_is_refused(client: TestClient, engine: Engine) -> None:
    admin = _admin(client, engine)
    headers = {**admin, "Idempotency-Key": "make-ci-reader"}
    made = client.post("/v1/keys", json=READER, headers=headers)
    other = client.post("/v1/keys", json={"role": "admin"}, headers=headers)
    assert other.status_code == 422 and other.json()["error"]["type"] == "idempotency_key_reused"
    assert _works(client, made.json()["key"])
    assert len(client.get("/v1/keys", headers=admin).json()["keys"]) == 2  # the admin and the reader


def test_creations_without_an_idempotency_key_stay_independent(client: TestClient, engine: Engine) -> None:
    admin = _admin(client, engine)
    made = [client.post("/v1/keys", json=READER, headers=admin).json()["key"] for _ in range(2)]
    assert all(_works(client, secret) for secret in made)


def test_concurrent_twins_of_a_key_creation_leave_one_live_key_and_no_500(
    client: TestClient, engine: Engine
) -> None:
    """On PostgreSQL, twins that lost the Idempotency-Key to a concurrent twin and then waited
    on the same row lock lost again to each other: the second loss was a 500."""
    secret, _ = api_keys.create(engine, "admin")
    admin = {"Authorization": f"Bearer {secret}"}
    headers = {**admin, "Idempotency-Key": "twin"}
    answers = herd(TWINS, lambda _: client.post("/v1/keys", json={"role": "reader"}, headers=headers))
    assert [answer.status_code for answer in answers] == [201] * TWINS
    listed = client.get("/v1/keys", headers=admin).json()["keys"]
    live = [k["prefix"] for k in listed if k["role"] == "reader" and k["revoked_at"] is None]
    assert len(live) == 1 and live[0] in {answer.json()["prefix"] for answer in answers}
