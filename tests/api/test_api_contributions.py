"""Submitting Q-functions (JSON and npz) and trajectories, the ledger, retraction, idempotency."""

import io
from typing import ClassVar

import numpy as np
import pytest
from sqlalchemy import text

ACTIONS = ["N", "S", "E", "W"]
NPZ = {"Content-Type": "application/x-npz"}


def create(client, name: str = "grid", **extra) -> dict:
    response = client.post(
        "/v1/domains", json={"name": name, "actions": ACTIONS, "pseudocount": 1.0, **extra}
    )
    assert response.status_code == 201, response.text
    return response.json()


def submit_q(client, observations, q, domain: str = "grid", **extra):
    response = client.post(
        f"/v1/domains/{domain}/q-functions", json={"observations": observations, "q": q, **extra}
    )
    assert response.status_code == 201, response.text
    return response.json()


def submit_trajectories(client, trajectories, domain: str = "grid", **extra):
    response = client.post(f"/v1/domains/{domain}/trajectories", json={"trajectories": trajectories, **extra})
    assert response.status_code == 201, response.text
    return response.json()


def alpha(client, observations, domain: str = "grid") -> tuple[list[list[float]], list[bool], int]:
    body = client.get(f"/v1/domains/{domain}/priors", params={"obs": observations, "mode": "alpha"}).json()
    return body["priors"], body["known"], body["version"]


def snapshot(client, domain: str = "grid") -> dict[str, list[float]]:
    body = client.get(f"/v1/domains/{domain}/snapshot").json()
    return dict(zip(body["observations"], body["alpha"], strict=True))


def version(client, domain: str = "grid") -> int:
    return client.get(f"/v1/domains/{domain}").json()["version"]


def npz(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def assert_error(response, status: int, error_type: str) -> dict:
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"}
    assert set(body["error"]) == {"type", "message", "details"}
    assert body["error"]["type"] == error_type
    assert body["error"]["message"]
    return body["error"]


# --- Q-functions -------------------------------------------------------------------------


class TestQFunctions:
    def test_the_argmax_of_each_row_is_counted(self, client):
        create(client)
        contribution = submit_q(
            client,
            ["a", "b", "a", "a"],
            [[0, 9, 1, 2], [5, 1, 1, 1], [0, 9, 0, 0], [1, 0, 0, 3]],
            label="task-1",
        )
        assert contribution["kind"] == "q_function"
        assert contribution["label"] == "task-1"
        assert contribution["weight"] == 1.0
        assert contribution["n_rows"] == 4
        assert contribution["n_cells"] == 3  # (a, S), (a, W), (b, N)
        assert contribution["version"] == 1
        assert contribution["retracted_at"] is None
        priors, known, _ = alpha(client, ["a", "b"])
        assert priors == [[1, 3, 1, 2], [2, 1, 1, 1]]
        assert known == [True, True]

    @pytest.mark.parametrize(
        ("tie_policy", "expected"),
        [
            ("split", [[2, 2, 1, 1], [1.5, 1.5, 1.5, 1.5]]),
            ("all", [[3, 3, 1, 1], [3, 3, 3, 3]]),
            ("first", [[3, 1, 1, 1], [3, 1, 1, 1]]),
        ],
    )
    def test_ties_follow_the_domain_policy(self, client, tie_policy, expected):
        create(client, tie_policy=tie_policy)
        assert client.get("/v1/domains/grid").json()["tie_policy"] == tie_policy
        # row 2 ties within the tolerance 1e-9 * max(1, |max|) = 2e-9
        submit_q(client, ["a", "b"], [[4, 4, 0, 0], [2, 2, 2 - 1e-9, 2]], weight=2.0)
        np.testing.assert_allclose(alpha(client, ["a", "b"])[0], expected, rtol=1e-12)

    def test_weights_add_up_across_contributions(self, client):
        create(client)
        submit_q(client, ["a"], [[1, 0, 0, 0]], weight=0.25)
        submit_q(client, ["a", "a"], [[1, 0, 0, 0], [0, 0, 0, 1]], weight=4.0)
        assert alpha(client, ["a"])[0] == [[5.25, 1, 1, 5]]
        assert version(client) == 2

    def test_dictionary_encoded_json_equals_one_key_per_row(self, client):
        create(client, "plain")
        create(client, "dict")
        q = [[0, 1, 0, 0], [3, 3, 0, 0], [0, 0, 0, 7], [0, 1, 0, 0]]
        submit_q(client, ["b", "a", "c", "b"], q, domain="plain")
        response = client.post(
            "/v1/domains/dict/q-functions", json={"keys": ["c", "b", "a"], "obs_index": [1, 2, 0, 1], "q": q}
        )
        assert response.status_code == 201
        assert snapshot(client, "dict") == snapshot(client, "plain")


class TestNpzQFunctions:
    Q = np.array([[0, 1, 0, 0], [3, 3, 0, 0], [0, 0, 0, 7], [0, 1, 0, 0]], dtype=np.float64)
    OBS: ClassVar = ["b", "a", "c", "b"]

    def test_obs_and_q_equal_the_json_form(self, client):
        create(client, "json")
        create(client, "npz")
        expected = submit_q(client, self.OBS, self.Q.tolist(), domain="json", weight=0.5, label="L")
        response = client.post(
            "/v1/domains/npz/q-functions",
            params={"weight": 0.5, "label": "L"},
            content=npz(obs=np.array(self.OBS), q=self.Q),
            headers=NPZ,
        )
        assert response.status_code == 201, response.text
        got = response.json()
        for field in ("kind", "weight", "label", "n_rows", "n_cells", "version"):
            assert got[field] == expected[field]
        assert snapshot(client, "npz") == snapshot(client, "json")

    def test_dictionary_encoded_npz_equals_the_json_form(self, client):
        create(client, "json")
        create(client, "npz")
        submit_q(client, self.OBS, self.Q.tolist(), domain="json", weight=3.0)
        body = npz(keys=np.array(["c", "a", "b"]), obs_index=np.array([2, 1, 0, 2]), q=self.Q)
        response = client.post("/v1/domains/npz/q-functions?weight=3", content=body, headers=NPZ)
        assert response.status_code == 201, response.text
        assert response.json()["weight"] == 3.0
        assert snapshot(client, "npz") == snapshot(client, "json")

    def test_byte_string_keys_and_integer_q_are_accepted(self, client):
        create(client, "json")
        create(client, "npz")
        submit_q(client, self.OBS, self.Q.tolist(), domain="json")
        body = npz(obs=np.array([k.encode() for k in self.OBS]), q=self.Q.astype(np.int32))
        response = client.post("/v1/domains/npz/q-functions", content=body, headers=NPZ)
        assert response.status_code == 201, response.text
        assert snapshot(client, "npz") == snapshot(client, "json")

    def test_content_type_parameters_are_ignored(self, client):
        create(client)
        response = client.post(
            "/v1/domains/grid/q-functions",
            content=npz(obs=np.array(["a"]), q=np.eye(1, 4)),
            headers={"Content-Type": "application/x-npz; charset=binary"},
        )
        assert response.status_code == 201, response.text
        assert alpha(client, ["a"])[0] == [[2, 1, 1, 1]]


# --- trajectories ------------------------------------------------------------------------

TRAJECTORIES = [
    [
        {"obs": "a", "action": "N"},
        {"obs": "b", "action": 2},
        {"obs": "a", "action": 0},  # the same pair as step 0, by index
        {"obs": "a", "action": "W"},
        {"obs": "goal", "action": None},
    ],
    [{"obs": "a", "action": "N"}, {"obs": "b", "action": "E"}, {"obs": "b", "action": "E"}],
]


class TestTrajectories:
    def test_presence_counts_each_pair_once_per_trajectory(self, client):
        create(client)
        contribution = submit_trajectories(client, TRAJECTORIES)
        assert contribution["kind"] == "trajectories"
        assert contribution["n_rows"] == 8
        assert contribution["n_cells"] == 3
        priors, known, _ = alpha(client, ["a", "b", "goal"])
        assert priors == [[3, 1, 1, 2], [1, 1, 3, 1], [1, 1, 1, 1]]
        assert known == [True, True, False]  # the final step without an action counts nothing

    def test_visits_counts_every_step(self, client):
        create(client)
        contribution = submit_trajectories(client, TRAJECTORIES, mode="visits", weight=0.5)
        assert contribution["weight"] == 0.5
        priors, _, _ = alpha(client, ["a", "b"])
        assert priors == [[2.5, 1, 1, 1.5], [1, 1, 2.5, 1]]

    def test_presence_is_the_default(self, client):
        create(client)
        submit_trajectories(client, [[{"obs": "a", "action": 1}, {"obs": "a", "action": 1}]])
        assert alpha(client, ["a"])[0] == [[1, 2, 1, 1]]


# --- retraction and the ledger -----------------------------------------------------------


class TestRetraction:
    def test_retraction_restores_the_exact_prior_counts(self, client):
        create(client, pseudocount=[0.5, 1, 2, 4])
        submit_q(client, ["a", "b"], [[0, 1, 0, 0], [1, 1, 0, 0]], weight=0.75)
        observations = ["a", "b", "c"]
        before = alpha(client, observations)
        before_snapshot = snapshot(client)
        later = submit_q(client, ["a", "b", "c"], [[1, 1, 0, 0], [0, 0, 0, 1], [0, 0, 1, 1]], weight=0.25)
        trajectories = submit_trajectories(client, [[{"obs": "a", "action": "S"}, {"obs": "c", "action": 3}]])
        assert alpha(client, observations)[0] != before[0]
        for contribution in (later, trajectories):
            retracted = client.delete(f"/v1/domains/grid/contributions/{contribution['id']}")
            assert retracted.status_code == 200, retracted.text
        priors, known, after_version = alpha(client, observations)
        assert priors == before[0]
        assert known == before[1] == [True, True, False]  # "c" is gone again, not a row of zeros
        assert after_version == before[2] + 4
        assert snapshot(client) == before_snapshot

    def test_retraction_of_inexact_splits_returns_to_the_prior(self, client):
        create(client)
        submit_q(client, ["a"], [[0, 0, 1, 0]])
        before = alpha(client, ["a", "b"])
        third = submit_q(client, ["a", "b"], [[1, 1, 1, 0], [0, 2, 2, 2]], weight=0.1)
        client.delete(f"/v1/domains/grid/contributions/{third['id']}")
        priors, known, _ = alpha(client, ["a", "b"])
        np.testing.assert_allclose(priors, before[0], rtol=1e-12)
        assert known == [True, False]

    def test_retract_bumps_the_version_and_marks_the_ledger(self, client):
        create(client)
        contribution = submit_q(client, ["a"], [[1, 0, 0, 0]])
        submit_q(client, ["a"], [[0, 1, 0, 0]])
        response = client.delete(f"/v1/domains/grid/contributions/{contribution['id']}")
        assert response.status_code == 200
        body = response.json()
        assert body["id"] == contribution["id"]
        assert body["version"] == 1
        assert body["retracted_version"] == 3
        assert body["retracted_at"] is not None
        domain = client.get("/v1/domains/grid").json()
        assert domain["version"] == 3
        assert domain["n_contributions"] == 1
        listed = client.get("/v1/domains/grid/contributions").json()["contributions"]
        assert [c["retracted_version"] for c in listed] == [3, None]

    def test_retracting_twice_is_a_conflict_and_changes_nothing(self, client):
        create(client)
        contribution = submit_q(client, ["a"], [[1, 0, 0, 0]])
        client.delete(f"/v1/domains/grid/contributions/{contribution['id']}")
        before = (version(client), snapshot(client))
        error = assert_error(
            client.delete(f"/v1/domains/grid/contributions/{contribution['id']}"), 409, "conflict"
        )
        assert error["details"]["contribution"] == contribution["id"]
        assert (version(client), snapshot(client)) == before

    def test_retracting_an_unknown_contribution_is_not_found(self, client):
        create(client)
        create(client, "other")
        elsewhere = submit_q(client, ["a"], [[1, 0, 0, 0]], domain="other")
        assert_error(client.delete("/v1/domains/grid/contributions/999"), 404, "not_found")
        # a contribution of another domain is not found through this one
        assert_error(client.delete(f"/v1/domains/grid/contributions/{elsewhere['id']}"), 404, "not_found")
        assert_error(client.delete("/v1/domains/nope/contributions/1"), 404, "not_found")
        assert version(client, "other") == 1

    def test_a_retraction_retried_with_its_key_is_replayed(self, client):
        create(client)
        contribution = submit_q(client, ["a"], [[1, 0, 0, 0]])
        path = f"/v1/domains/grid/contributions/{contribution['id']}"
        first = client.delete(path, headers={"Idempotency-Key": "undo-1"})
        again = client.delete(path, headers={"Idempotency-Key": "undo-1"})
        assert first.status_code == again.status_code == 200
        assert first.headers["Idempotent-Replayed"] == "false"
        assert again.headers["Idempotent-Replayed"] == "true"
        assert again.json() == first.json()
        assert version(client) == 2


class TestLedger:
    def test_pages_follow_next_after(self, client):
        create(client)
        ids = [submit_q(client, [f"o{i}"], [[1, 0, 0, 0]], label=f"t{i}")["id"] for i in range(5)]
        seen, after, pages = [], None, 0
        while True:
            params = {"limit": 2} if after is None else {"limit": 2, "after": after}
            page = client.get("/v1/domains/grid/contributions", params=params)
            assert page.status_code == 200
            body = page.json()
            pages += 1
            assert len(body["contributions"]) <= 2
            seen.extend(c["id"] for c in body["contributions"])
            after = body["next_after"]
            if after is None:
                break
            assert after == seen[-1]
        assert seen == ids
        assert pages == 3
        full = client.get("/v1/domains/grid/contributions").json()
        assert [c["label"] for c in full["contributions"]] == [f"t{i}" for i in range(5)]
        assert [c["version"] for c in full["contributions"]] == [1, 2, 3, 4, 5]
        assert full["next_after"] is None
        tail = client.get("/v1/domains/grid/contributions", params={"after": ids[3]}).json()
        assert [c["id"] for c in tail["contributions"]] == [ids[4]]

    def test_an_exactly_full_last_page_has_no_next(self, client):
        create(client)
        for i in range(2):
            submit_q(client, [f"o{i}"], [[1, 0, 0, 0]])
        assert client.get("/v1/domains/grid/contributions", params={"limit": 2}).json()["next_after"] is None

    def test_the_ledger_of_an_unknown_domain_is_not_found(self, client):
        assert_error(client.get("/v1/domains/nope/contributions"), 404, "not_found")


# --- idempotency -------------------------------------------------------------------------


def _q_json(client, key, body):
    return client.post("/v1/domains/grid/q-functions", json=body, headers={"Idempotency-Key": key})


def _q_npz(client, key, body, **params):
    return client.post(
        "/v1/domains/grid/q-functions", content=body, params=params, headers={**NPZ, "Idempotency-Key": key}
    )


def _trajectories(client, key, body):
    return client.post("/v1/domains/grid/trajectories", json=body, headers={"Idempotency-Key": key})


FIRST_Q = {"observations": ["a", "b"], "q": [[1, 0, 0, 0], [0, 0, 2, 0]]}
OTHER_Q = {"observations": ["a", "b"], "q": [[0, 1, 0, 0], [0, 0, 2, 0]]}
FIRST_NPZ = npz(obs=np.array(["a", "b"]), q=np.array([[1.0, 0, 0, 0], [0, 0, 2, 0]]))
FIRST_T = {"trajectories": [[{"obs": "a", "action": "E"}]]}
OTHER_T = {"trajectories": [[{"obs": "a", "action": "W"}]], "mode": "visits"}


class TestIdempotency:
    @pytest.mark.parametrize(
        ("send", "first", "changed"),
        [
            pytest.param(_q_json, FIRST_Q, OTHER_Q, id="q-json"),
            pytest.param(_q_json, FIRST_Q, {**FIRST_Q, "weight": 2.0}, id="q-json-weight"),
            pytest.param(_q_npz, FIRST_NPZ, npz(obs=np.array(["a"]), q=np.ones((1, 4))), id="q-npz"),
            pytest.param(_trajectories, FIRST_T, OTHER_T, id="trajectories"),
        ],
    )
    def test_same_key_replays_and_another_body_is_refused(self, client, send, first, changed):
        create(client)
        original = send(client, "key-1", first)
        assert original.status_code == 201, original.text
        assert original.headers["Idempotent-Replayed"] == "false"
        state = (version(client), snapshot(client))

        replay = send(client, "key-1", first)
        assert replay.status_code == 201
        assert replay.headers["Idempotent-Replayed"] == "true"
        assert replay.json() == original.json()
        assert (version(client), snapshot(client)) == state

        error = assert_error(send(client, "key-1", changed), 422, "idempotency_key_reused")
        assert error["details"] == {"idempotency_key": "key-1"}
        assert (version(client), snapshot(client)) == state
        ledger = client.get("/v1/domains/grid/contributions").json()["contributions"]
        assert [c["id"] for c in ledger] == [original.json()["id"]]

        fresh = send(client, "key-2", changed)
        assert fresh.status_code == 201
        assert fresh.json()["id"] != original.json()["id"]
        assert version(client) == 2

    def test_npz_query_parameters_are_part_of_the_request(self, client):
        create(client)
        assert _q_npz(client, "k", FIRST_NPZ, weight=1.0).status_code == 201
        assert _q_npz(client, "k", FIRST_NPZ, weight=1.0).headers["Idempotent-Replayed"] == "true"
        assert_error(_q_npz(client, "k", FIRST_NPZ, weight=2.0), 422, "idempotency_key_reused")
        assert_error(_q_npz(client, "k", FIRST_NPZ, weight=1.0, label="x"), 422, "idempotency_key_reused")
        assert version(client) == 1

    def test_a_q_function_key_is_not_reused_for_trajectories(self, client):
        create(client)
        assert _q_json(client, "k", FIRST_Q).status_code == 201
        assert_error(_trajectories(client, "k", FIRST_T), 422, "idempotency_key_reused")
        assert version(client) == 1

    def test_keys_are_scoped_to_their_domain(self, client):
        create(client)
        create(client, "other")
        assert _q_json(client, "shared", FIRST_Q).status_code == 201
        elsewhere = client.post(
            "/v1/domains/other/q-functions", json=FIRST_Q, headers={"Idempotency-Key": "shared"}
        )
        assert elsewhere.status_code == 201
        assert elsewhere.headers["Idempotent-Replayed"] == "false"
        assert version(client, "other") == 1

    @pytest.mark.parametrize(
        ("send", "first"),
        [
            pytest.param(_q_json, FIRST_Q, id="q-json"),
            pytest.param(_q_npz, FIRST_NPZ, id="q-npz"),
            pytest.param(_trajectories, FIRST_T, id="trajectories"),
        ],
    )
    def test_a_replay_after_retraction_returns_the_first_answer_and_counts_nothing(self, client, send, first):
        create(client)
        original = send(client, "k", first)
        client.delete(f"/v1/domains/grid/contributions/{original.json()['id']}")
        submit_q(client, ["c"], [[0, 1, 0, 0]])
        replay = send(client, "k", first)
        assert replay.status_code == original.status_code == 201
        assert replay.headers["Idempotent-Replayed"] == "true"
        assert replay.content == original.content  # byte for byte: not retracted, as first answered
        assert replay.json()["retracted_at"] is None
        assert set(snapshot(client)) == {"c"}
        assert version(client) == 3

    def test_a_retraction_replayed_after_later_writes_returns_its_first_answer(self, client):
        create(client)
        made = submit_q(client, ["a"], [[1, 0, 0, 0]])
        path = f"/v1/domains/grid/contributions/{made['id']}"
        first = client.delete(path, headers={"Idempotency-Key": "undo"})
        submit_q(client, ["b"], [[1, 0, 0, 0]])
        again = client.delete(path, headers={"Idempotency-Key": "undo"})
        assert again.status_code == first.status_code == 200
        assert again.headers["Idempotent-Replayed"] == "true"
        assert again.content == first.content
        assert version(client) == 3

    def test_a_write_kept_without_its_answer_replays_as_it_reads_now(self, client, engine):
        """Rows written before the answers were kept (revision 0008) have none to return."""
        create(client)
        original = _q_json(client, "k", FIRST_Q).json()
        with engine.begin() as conn:
            conn.execute(text("UPDATE contributions SET answer = NULL"))
        client.delete(f"/v1/domains/grid/contributions/{original['id']}")
        replay = _q_json(client, "k", FIRST_Q)
        assert replay.headers["Idempotent-Replayed"] == "true"
        assert replay.json() == {
            **original,
            "retracted_at": replay.json()["retracted_at"],
            "retracted_version": 2,
        }
        assert version(client) == 2
