"""A Hypothesis state machine drives the store and an in-memory model of its counts side by side.

Rules create domains (any tie policy and pseudocount), submit Q-functions and trajectory sets
(with or without an Idempotency-Key), retract contributions (twice, too), replay writes with
their key, and reuse a key for another body. After every step, for every domain, the
snapshot's alpha must equal pseudocount + the model's counts, its version must equal the
model's, and verify must pass. The model follows DESIGN.md's math, written out here afresh.
"""

from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import count
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import Bundle, RuleBasedStateMachine, invariant, rule, run_state_machine_as_test

from priorstore.app import create_app
from priorstore.ops.verify import check_domain
from priorstore.settings import Settings

OBSERVATIONS = ["a", "b", "c", "d"]
TOLERANCE = 1e-9
_names = count()


@dataclass
class DomainModel:
    n_actions: int
    tie_policy: str
    pseudocount: float
    counts: dict[str, np.ndarray] = field(default_factory=dict)
    version: int = 0

    def add(self, delta: dict[str, np.ndarray], sign: float = 1.0) -> None:
        for obs, values in delta.items():
            self.counts[obs] = self.counts.get(obs, np.zeros(self.n_actions)) + sign * values


@dataclass
class Contribution:
    domain: str
    id: int
    path: str
    body: dict[str, Any]
    key: str | None
    delta: dict[str, np.ndarray]
    retracted: bool = False


def q_delta(
    model: DomainModel, observations: list[str], q: list[list[int]], weight: float
) -> dict[str, np.ndarray]:
    delta: dict[str, np.ndarray] = {}
    for obs, row in zip(observations, q, strict=True):
        values = np.asarray(row, dtype=float)
        best = values.max()
        tied = np.flatnonzero(values >= best - 1e-9 * max(1.0, abs(best)))
        add = np.zeros(model.n_actions)
        if model.tie_policy == "split":
            add[tied] = weight / len(tied)
        elif model.tie_policy == "all":
            add[tied] = weight
        else:
            add[tied[0]] = weight
        delta[obs] = delta.get(obs, np.zeros(model.n_actions)) + add
    return delta


def trajectory_delta(
    model: DomainModel, trajectories: list[list[tuple[str, int | None]]], mode: str, weight: float
) -> dict[str, np.ndarray]:
    delta: dict[str, np.ndarray] = {}
    for trajectory in trajectories:
        pairs = [(obs, action) for obs, action in trajectory if action is not None]
        for obs, action in set(pairs) if mode == "presence" else pairs:
            delta.setdefault(obs, np.zeros(model.n_actions))[action] += weight
    return delta


weights = st.sampled_from([0.5, 1.0, 2.0, 3.0])
keyed = st.booleans()


class StoreMachine(RuleBasedStateMachine):
    http: TestClient  # set by the test before the machine runs
    domains = Bundle("domains")
    contributions = Bundle("contributions")

    def __init__(self) -> None:
        super().__init__()
        self.model: dict[str, DomainModel] = {}
        self.keys = count()

    def _key(self, use: bool) -> str | None:
        return f"k{next(_names)}-{next(self.keys)}" if use else None

    def _post(self, path: str, body: dict, key: str | None) -> Any:
        return self.http.post(path, json=body, headers={"Idempotency-Key": key} if key else {})

    @rule(
        target=domains,
        n_actions=st.integers(2, 4),
        tie_policy=st.sampled_from(["split", "all", "first"]),
        pseudocount=st.sampled_from([0.5, 1.0, 2.0]),
    )
    def create_domain(self, n_actions: int, tie_policy: str, pseudocount: float) -> str:
        name = f"m{next(_names)}"
        body = {
            "name": name,
            "actions": [f"act{i}" for i in range(n_actions)],
            "pseudocount": pseudocount,
            "tie_policy": tie_policy,
        }
        assert self._post("/v1/domains", body, None).status_code == 201
        self.model[name] = DomainModel(n_actions, tie_policy, pseudocount)
        return name

    @rule(
        target=contributions,
        domain=domains,
        rows=st.lists(
            st.tuples(st.sampled_from(OBSERVATIONS), st.lists(st.integers(-2, 2), min_size=4, max_size=4)),
            min_size=1,
            max_size=6,
        ),
        weight=weights,
        use_key=keyed,
    )
    def submit_q_function(self, domain: str, rows: list, weight: float, use_key: bool) -> Contribution:
        model = self.model[domain]
        observations = [obs for obs, _ in rows]
        q = [values[: model.n_actions] for _, values in rows]
        body = {"observations": observations, "q": q, "weight": weight}
        key = self._key(use_key)
        path = f"/v1/domains/{domain}/q-functions"
        response = self._post(path, body, key)
        assert response.status_code == 201, response.text
        assert response.headers["Idempotent-Replayed"] == "false"
        delta = q_delta(model, observations, q, weight)
        model.add(delta)
        model.version += 1
        assert response.json()["version"] == model.version
        return Contribution(domain, response.json()["id"], path, body, key, delta)

    @rule(
        target=contributions,
        domain=domains,
        trajectories=st.lists(
            st.lists(st.tuples(st.sampled_from(OBSERVATIONS), st.integers(0, 3)), min_size=1, max_size=5),
            min_size=1,
            max_size=3,
        ),
        end_without_action=st.booleans(),
        by_name=st.booleans(),
        mode=st.sampled_from(["presence", "visits"]),
        weight=weights,
        use_key=keyed,
    )
    def submit_trajectories(
        self,
        domain: str,
        trajectories: list,
        end_without_action: bool,
        by_name: bool,
        mode: str,
        weight: float,
        use_key: bool,
    ) -> Contribution:
        model = self.model[domain]
        steps = [[(obs, action % model.n_actions) for obs, action in t] for t in trajectories]
        if end_without_action:
            steps = [[*t[:-1], (t[-1][0], None)] for t in steps]

        def wire(action: int | None) -> int | str | None:
            return f"act{action}" if by_name and action is not None else action

        body = {
            "trajectories": [[{"obs": obs, "action": wire(action)} for obs, action in t] for t in steps],
            "mode": mode,
            "weight": weight,
        }
        key = self._key(use_key)
        path = f"/v1/domains/{domain}/trajectories"
        response = self._post(path, body, key)
        assert response.status_code == 201, response.text
        delta = trajectory_delta(model, steps, mode, weight)
        model.add(delta)
        model.version += 1
        return Contribution(domain, response.json()["id"], path, body, key, delta)

    @rule(contribution=contributions, use_key=keyed)
    def retract(self, contribution: Contribution, use_key: bool) -> None:
        model = self.model[contribution.domain]
        key = self._key(use_key)
        response = self.http.delete(
            f"/v1/domains/{contribution.domain}/contributions/{contribution.id}",
            headers={"Idempotency-Key": key} if key else {},
        )
        if contribution.retracted:
            assert response.status_code == 409
            assert response.json()["error"]["type"] == "conflict"
            return
        assert response.status_code == 200, response.text
        model.add(contribution.delta, -1.0)
        model.version += 1
        contribution.retracted = True
        assert response.json()["retracted_version"] == model.version

    @rule(contribution=contributions)
    def replay(self, contribution: Contribution) -> None:
        if contribution.key is None:
            return
        response = self._post(contribution.path, contribution.body, contribution.key)
        assert response.status_code == 201
        assert response.headers["Idempotent-Replayed"] == "true"
        assert response.json()["id"] == contribution.id

    @rule(contribution=contributions)
    def reuse_a_key_for_another_body(self, contribution: Contribution) -> None:
        if contribution.key is None:
            return
        other = {**contribution.body, "weight": contribution.body["weight"] + 1.0}
        response = self._post(contribution.path, other, contribution.key)
        assert response.status_code == 422
        assert response.json()["error"]["type"] == "idempotency_key_reused"

    @invariant()
    def store_agrees_with_the_model(self) -> None:
        for name, model in self.model.items():
            snapshot = self.http.get(f"/v1/domains/{name}/snapshot").json()
            assert snapshot["version"] == model.version
            alpha = dict(zip(snapshot["observations"], snapshot["alpha"], strict=True))
            known = {obs for obs, values in model.counts.items() if np.abs(values).max() >= TOLERANCE}
            assert set(alpha) == known
            for obs in known:
                np.testing.assert_allclose(
                    alpha[obs], model.pseudocount + model.counts[obs], rtol=0, atol=1e-9
                )
            check = check_domain(self.http.app.state.engine, name)  # type: ignore[attr-defined]
            assert check.ok, check.mismatches


@pytest.fixture(scope="module")
def http(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    url = f"sqlite:///{tmp_path_factory.mktemp('stateful') / 'store.sqlite'}"
    with TestClient(create_app(Settings(database_url=url, access_log=False))) as client:
        yield client


def test_the_store_matches_a_model_of_its_counts_after_every_step(http: TestClient) -> None:
    StoreMachine.http = http
    run_state_machine_as_test(
        StoreMachine,
        settings=settings(
            max_examples=40,
            stateful_step_count=20,
            deadline=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
        ),
    )
