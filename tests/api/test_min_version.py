"""`min_version` on the prior and snapshot reads, with or without replicas: a read at or below
the domain's version answers, one beyond it is a 409 that changes nothing; the SDK sends the
version its last write answered, and forgets it when the domain turns out older (re-created)."""

import pytest
from pydantic import ValidationError

from actionpriors.client import PriorClient
from priorstore.settings import Settings

Q = [[1.0, 0.0, 0.0]]


def _written(client) -> int:
    assert client.post("/v1/domains", json={"name": "maze", "actions": list("abc")}).status_code == 201
    answer = client.post("/v1/domains/maze/q-functions", json={"observations": ["k"], "q": Q})
    return answer.json()["version"]


def test_a_read_at_its_writes_version_answers_and_one_beyond_the_domain_is_409(client):
    version = _written(client)
    reads = {
        "priors": lambda v: client.get("/v1/domains/maze/priors", params={"obs": "k", "min_version": v}),
        "snapshot": lambda v: client.get("/v1/domains/maze/snapshot", params={"min_version": v}),
        "query": lambda v: client.post(
            "/v1/domains/maze/priors/query", params={"min_version": v}, json={"observations": ["k"]}
        ),
    }
    for read in reads.values():
        answer = read(version)
        assert answer.status_code == 200 and answer.json()["version"] == version
        beyond = read(version + 1)
        assert beyond.status_code == 409, beyond.text
        assert beyond.json()["error"] == {
            "type": "version_not_reached",
            "message": beyond.json()["error"]["message"],
            "details": {"min_version": version + 1, "version": version},
        }
    # A read of the ledger (as of a version, filtered) is held to the domain's version too.
    for params in ({"as_of": version}, {"exclude": 1}):
        past = client.get("/v1/domains/maze/snapshot", params={**params, "min_version": version + 1})
        assert past.status_code == 409 and past.json()["error"]["type"] == "version_not_reached"
        fine = client.get("/v1/domains/maze/priors", params={**params, "obs": "k", "min_version": version})
        assert fine.status_code == 200, fine.text
    assert client.get("/v1/domains/maze").json()["version"] == version  # nothing changed


@pytest.mark.parametrize("value", ["x", "-1", "1e3", "99999999999999999999999"])
def test_a_bad_min_version_is_422(client, value):
    _written(client)
    for answer in (
        client.get("/v1/domains/maze/priors", params={"obs": "k", "min_version": value}),
        client.get("/v1/domains/maze/snapshot", params={"min_version": value}),
        client.post(
            "/v1/domains/maze/priors/query", params={"min_version": value}, json={"observations": ["k"]}
        ),
    ):
        assert answer.status_code == 422 and answer.json()["error"]["type"] == "invalid_input"
    twice = client.get(
        "/v1/domains/maze/priors", params=[("obs", "k"), ("min_version", 1), ("min_version", 1)]
    )
    assert twice.status_code == 422


def test_the_sdk_reads_after_its_writes_and_forgets_a_re_created_domains_old_versions(store: PriorClient):
    store.ensure_domain("maze", list("abc"))
    for key in ("a", "b", "c"):
        written = store.submit_q_function("maze", Q, [key])[0]
    assert store.written_versions == {"maze": written.version} and written.version == 3
    assert store.priors("maze", ["c"]).version == 3  # sent min_version=3
    retracted = store.retract("maze", written.id)
    assert store.written_versions == {"maze": retracted.retracted_version}
    store.delete_domain("maze")
    store.ensure_domain("maze", list("abc"))  # someone else's re-creation, as far as the SDK knows
    fresh = store.priors("maze", ["c"])  # min_version=4 is a 409: the SDK drops it and reads again
    assert fresh.version == 0 and fresh.known.tolist() == [False]
    assert store.written_versions == {}


def test_replicas_need_postgresql_on_both_sides(tmp_path):
    sqlite = f"sqlite:///{tmp_path / 'store.sqlite'}"
    replica = "postgres://reader@replica-1:5432/priors"
    with pytest.raises(ValidationError, match="needs DATABASE_URL on PostgreSQL"):
        Settings(database_url=sqlite, read_database_url=replica)
    with pytest.raises(ValidationError, match="SQLite has none"):
        Settings(database_url="postgresql://p@primary/priors", read_database_url=f"{replica},{sqlite}")
    settings = Settings(
        database_url="postgresql://p@primary/priors", read_database_url=f" {replica}, {replica}2"
    )
    assert settings.read_database_urls() == [
        "postgresql+psycopg://reader@replica-1:5432/priors",
        "postgresql+psycopg://reader@replica-1:5432/priors2",
    ]
    assert Settings(database_url=sqlite, read_database_url="").read_database_urls() == []
