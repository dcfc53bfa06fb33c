"""Domains: create, list (in pages), read, delete, and idempotent creation, also by twins at once."""

from pathlib import Path
from typing import ClassVar

from fastapi.testclient import TestClient
from httpx import Response

from actionpriors import PriorClient
from priorstore.app import create_app
from priorstore.settings import Settings

from ..support import herd

ACTIONS = ["N", "S", "E", "W"]
TWINS = 6
ROUNDS = 30  # races that a round of twins hits only now and then


def assert_error(response, status: int, error_type: str) -> dict:
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and set(body["error"]) == {"type", "message", "details"}
    assert body["error"]["type"] == error_type
    return body["error"]


def unreplayed(headers) -> dict[str, str]:
    """The headers of an answer but those that must differ between a write and its replay: the
    replay flag, and the id of each request."""
    return {
        name: value for name, value in headers.items() if name not in ("idempotent-replayed", "x-request-id")
    }


def names(client) -> list[str]:
    return [d["name"] for d in client.get("/v1/domains").json()["domains"]]


class TestLifecycle:
    def test_create_fills_in_the_defaults(self, client):
        response = client.post("/v1/domains", json={"name": "grid", "actions": ACTIONS})
        assert response.status_code == 201
        assert response.headers["Idempotent-Replayed"] == "false"
        body = response.json()
        assert body["name"] == "grid"
        assert body["actions"] == ACTIONS
        assert body["pseudocount"] == [0.25] * 4  # a total of 1, spread over the actions
        assert body["tie_policy"] == "split"
        assert body["description"] == ""
        assert (body["version"], body["n_observations"], body["n_contributions"]) == (0, 0, 0)
        assert body["created_at"]

    def test_a_scalar_pseudocount_is_one_value_per_action(self, client):
        response = client.post("/v1/domains", json={"name": "g", "actions": ACTIONS, "pseudocount": 1.0})
        assert response.status_code == 201
        assert response.json()["pseudocount"] == [1.0] * 4

    def test_create_keeps_what_was_given(self, client):
        spec = {
            "name": "maze-v1.occupancy_8",
            "actions": ["up", "down"],
            "pseudocount": [0.5, 2.0],
            "tie_policy": "first",
            "description": "the 23x23 lattice",
        }
        body = client.post("/v1/domains", json=spec).json()
        assert {k: body[k] for k in spec} == spec
        assert client.get("/v1/domains/maze-v1.occupancy_8").json() == body

    def test_list_is_sorted_by_name(self, client):
        for name in ("b", "C", "a"):
            assert client.post("/v1/domains", json={"name": name, "actions": ACTIONS}).status_code == 201
        assert sorted(names(client)) == names(client)
        assert set(names(client)) == {"a", "b", "C"}

    def test_counters_follow_contributions(self, client):
        client.post("/v1/domains", json={"name": "grid", "actions": ACTIONS})
        first = client.post(
            "/v1/domains/grid/q-functions",
            json={"observations": ["a", "b", "a"], "q": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]},
        ).json()
        client.post("/v1/domains/grid/trajectories", json={"trajectories": [[{"obs": "c", "action": "W"}]]})
        body = client.get("/v1/domains/grid").json()
        assert (body["version"], body["n_observations"], body["n_contributions"]) == (2, 3, 2)
        client.delete(f"/v1/domains/grid/contributions/{first['id']}")
        body = client.get("/v1/domains/grid").json()
        assert (body["version"], body["n_observations"], body["n_contributions"]) == (3, 1, 1)
        listed = client.get("/v1/domains").json()["domains"]
        assert listed == [body]

    def test_delete_removes_the_domain_its_counts_and_ledger(self, client):
        client.post("/v1/domains", json={"name": "grid", "actions": ACTIONS})
        client.post("/v1/domains", json={"name": "kept", "actions": ACTIONS})
        for name in ("grid", "kept"):
            client.post(f"/v1/domains/{name}/q-functions", json={"observations": ["a"], "q": [[1, 0, 0, 0]]})
        deleted = client.delete("/v1/domains/grid")
        assert deleted.status_code == 204
        assert deleted.content == b""
        assert_error(client.get("/v1/domains/grid"), 404, "not_found")
        assert_error(client.get("/v1/domains/grid/contributions"), 404, "not_found")
        assert_error(client.delete("/v1/domains/grid"), 404, "not_found")
        assert names(client) == ["kept"]
        # a new domain of the same name starts from nothing
        client.post("/v1/domains", json={"name": "grid", "actions": ["x", "y"]})
        fresh = client.get("/v1/domains/grid").json()
        assert (fresh["actions"], fresh["version"], fresh["n_observations"]) == (["x", "y"], 0, 0)
        assert client.get("/v1/domains/grid/contributions").json()["contributions"] == []
        alpha = client.get("/v1/domains/grid/priors", params={"obs": "a", "mode": "alpha"}).json()
        assert alpha["priors"] == [[0.5, 0.5]] and alpha["known"] == [False]
        assert client.get("/v1/domains/kept").json()["version"] == 1

    def test_unknown_domain_is_not_found(self, client):
        error = assert_error(client.get("/v1/domains/nope"), 404, "not_found")
        assert error["details"] == {"domain": "nope"}


class TestIdempotentCreate:
    SPEC: ClassVar = {"name": "grid", "actions": ACTIONS, "pseudocount": 0.5}

    def test_a_retry_replays_the_first_answer(self, client):
        headers = {"Idempotency-Key": "create-grid"}
        first = client.post("/v1/domains", json=self.SPEC, headers=headers)
        again = client.post("/v1/domains", json=self.SPEC, headers=headers)
        assert first.status_code == again.status_code == 201
        assert again.headers["Idempotent-Replayed"] == "true"
        assert again.json() == first.json()
        assert names(client) == ["grid"]

    def test_a_replay_after_the_domain_changed_returns_the_first_answer_byte_for_byte(self, client):
        headers = {"Idempotency-Key": "create-grid"}
        first = client.post("/v1/domains", json=self.SPEC, headers=headers)
        q = {"observations": ["a"], "q": [[1, 0, 0, 0]]}
        for _ in range(2):
            made = client.post("/v1/domains/grid/q-functions", json=q).json()
        client.delete(f"/v1/domains/grid/contributions/{made['id']}")
        now = client.get("/v1/domains/grid").json()
        assert (now["version"], now["n_observations"], now["n_contributions"]) == (3, 1, 1)

        again = client.post("/v1/domains", json=self.SPEC, headers=headers)
        assert again.status_code == first.status_code == 201
        assert again.content == first.content
        assert (again.json()["version"], again.json()["n_contributions"]) == (0, 0)
        assert again.headers["Idempotent-Replayed"] == "true"
        assert unreplayed(again.headers) == unreplayed(first.headers)

    def test_the_same_key_with_another_body_is_refused(self, client):
        headers = {"Idempotency-Key": "create-grid"}
        client.post("/v1/domains", json=self.SPEC, headers=headers)
        for other in ({**self.SPEC, "pseudocount": 1.0}, {**self.SPEC, "name": "other"}):
            assert_error(
                client.post("/v1/domains", json=other, headers=headers), 422, "idempotency_key_reused"
            )
        assert names(client) == ["grid"]
        assert client.get("/v1/domains/grid").json()["pseudocount"] == [0.5] * 4

    def test_without_a_key_a_second_create_is_a_conflict(self, client):
        client.post("/v1/domains", json=self.SPEC, headers={"Idempotency-Key": "k"})
        error = assert_error(client.post("/v1/domains", json=self.SPEC), 409, "conflict")
        assert error["details"] == {"domain": "grid"}
        # another key for the same name is a new request, and the name is taken
        assert_error(
            client.post("/v1/domains", json=self.SPEC, headers={"Idempotency-Key": "k2"}), 409, "conflict"
        )


class TestEncoderAndTotalPseudocount:
    def test_the_domain_records_its_encoder_in_the_answer_the_snapshot_and_the_export(self, client):
        spec = {"name": "lake", "actions": ACTIONS, "encoder": "lake4.v1"}
        assert client.post("/v1/domains", json=spec).json()["encoder"] == "lake4.v1"
        assert client.get("/v1/domains/lake").json()["encoder"] == "lake4.v1"
        assert client.get("/v1/domains/lake/snapshot").json()["encoder"] == "lake4.v1"
        assert client.get("/v1/domains/lake/export").json()["domain"]["encoder"] == "lake4.v1"

    def test_a_domain_without_an_encoder_records_none(self, client):
        client.post("/v1/domains", json={"name": "plain", "actions": ACTIONS})
        assert client.get("/v1/domains/plain").json()["encoder"] is None

    def test_a_bad_encoder_name_is_refused_and_creates_nothing(self, client):
        for bad in ("", "a:b", "x" * 129, 7):
            response = client.post("/v1/domains", json={"name": "d", "actions": ACTIONS, "encoder": bad})
            assert_error(response, 422, "invalid_input")
        assert names(client) == []

    def test_a_total_pseudocount_is_spread_over_the_actions(self, client):
        body = client.post(
            "/v1/domains", json={"name": "t", "actions": ACTIONS, "pseudocount_total": 2.0}
        ).json()
        assert body["pseudocount"] == [0.5] * 4
        alpha = client.get("/v1/domains/t/priors", params={"obs": "unseen", "mode": "alpha"}).json()
        assert alpha["priors"] == [[0.5] * 4]

    def test_pseudocount_and_its_total_together_are_refused(self, client):
        spec = {"name": "t", "actions": ACTIONS, "pseudocount": 1.0, "pseudocount_total": 2.0}
        assert_error(client.post("/v1/domains", json=spec), 422, "invalid_input")
        assert names(client) == []


def test_concurrent_twins_of_a_domain_creation_all_get_the_domain(client: TestClient) -> None:
    """On PostgreSQL a twin could miss the first's Idempotency-Key, then see its name
    committed a statement later: a 409 for a retry of the very request that made it."""
    for round_ in range(ROUNDS):

        def create(_: int, name: str = f"twin{round_}") -> Response:
            body = {"name": name, "actions": ["a", "b"]}
            return client.post("/v1/domains", json=body, headers={"Idempotency-Key": f"make-{name}"})

        answers = herd(TWINS, create)
        assert sorted(answer.status_code for answer in answers) == [201] * TWINS, round_
    assert len(client.get("/v1/domains").json()["domains"]) == ROUNDS


def test_the_domain_list_comes_in_pages_and_the_sdk_walks_them(tmp_path: Path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}", access_log=False)
    with TestClient(create_app(settings)) as http:
        names = [f"d{i:03d}" for i in range(25)]
        for name in reversed(names):
            assert http.post("/v1/domains", json={"name": name, "actions": ["a", "b"]}).status_code == 201
        first = http.get("/v1/domains", params={"limit": 10}).json()
        assert [d["name"] for d in first["domains"]] == names[:10] and first["next_after"] == "d009"
        last = http.get("/v1/domains", params={"limit": 10, "after": "d019"}).json()
        assert [d["name"] for d in last["domains"]] == names[20:] and last["next_after"] is None
        assert http.get("/v1/domains", params={"limit": 1001}).status_code == 422
        with PriorClient(base_url="http://testserver", http_client=http) as store:
            assert [d.name for d in store.list_domains(page_size=7)] == names
