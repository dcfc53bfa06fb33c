"""PriorClient against the real app in process: every endpoint, typed errors, retries, chunks.

Tests taking `store` run on SQLite and PostgreSQL (conftest's `client`); the rest use a fresh
SQLite file. The only fakes are transport faults: a dropped connection or a throttling proxy
in front of the real app.
"""

import functools
import http.server
import threading
from collections.abc import Callable, Iterator

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from actionpriors.client import PriorClient
from actionpriors.client import priors as prior_reads
from actionpriors.client.contributions import PartialSubmissionError
from actionpriors.errors import (
    APIConnectionError,
    APIStatusError,
    APITimeoutError,
    AuthenticationError,
    ConflictError,
    DomainMismatchError,
    InternalServerError,
    NotFoundError,
    PayloadTooLargeError,
    PermissionDeniedError,
    RateLimitError,
    ServiceUnavailableError,
    UnprocessableEntityError,
)
from actionpriors.priors import TablePrior
from priorstore.app import create_app
from priorstore.settings import Settings
from priorstore.store import api_keys

ACTIONS = ["N", "S", "E", "W"]
Forward = Callable[[], httpx.Response]
Fault = Callable[[httpx.Request, Forward], httpx.Response]


class FaultyTransport(httpx.BaseTransport):
    """Forwards every request to the real app; the next matching request meets the next fault."""

    def __init__(self, app: TestClient, faults: list[Fault], when: Callable[[httpx.Request], bool]) -> None:
        self.app = app
        self.faults = faults
        self.when = when
        self.seen: list[httpx.Request] = []

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        self.seen.append(request)
        request.read()

        def forward() -> httpx.Response:
            answer = self.app.send(request)
            return httpx.Response(answer.status_code, headers=answer.headers, content=answer.content)

        if self.faults and self.when(request):
            return self.faults.pop(0)(request, forward)
        return forward()


def drop_after_applying(exc_type: type[httpx.TransportError]) -> Fault:
    """The server applies the request, then the connection dies before the answer arrives."""

    def fault(request: httpx.Request, forward: Forward) -> httpx.Response:
        forward()
        raise exc_type("connection lost", request=request)

    return fault


def answer(status: int, **headers: str) -> Fault:
    def fault(request: httpx.Request, forward: Forward) -> httpx.Response:
        body = {"error": {"type": "throttled", "message": "slow down", "details": None}}
        return httpx.Response(status, headers=headers, json=body)

    return fault


def is_write(request: httpx.Request) -> bool:
    return request.method in ("POST", "DELETE") and "/priors/" not in request.url.path


def first_attempts() -> Callable[[httpx.Request], bool]:
    """Matches the first attempt of each logical write (told apart by its Idempotency-Key)."""
    seen: set[str] = set()

    def when(request: httpx.Request) -> bool:
        key = request.headers.get("Idempotency-Key") or f"{request.method} {request.url.path}"
        if not is_write(request) or key in seen:
            return False
        seen.add(key)
        return True

    return when


@pytest.fixture
def store(client: TestClient) -> PriorClient:
    """A client of the real app on SQLite and on PostgreSQL."""
    return PriorClient(http_client=client)


@pytest.fixture
def app(tmp_path) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}"))) as http:
        yield http


class Sleeps(list[float]):
    def __call__(self, seconds: float) -> None:
        self.append(seconds)


def faulty_client(
    app: TestClient, *faults: Fault, when=None, **kwargs
) -> tuple[PriorClient, FaultyTransport, Sleeps]:  # type: ignore[no-untyped-def]
    transport = FaultyTransport(app, list(faults), when or first_attempts())
    sleeps = Sleeps()
    http = httpx.Client(transport=transport, base_url="http://testserver")
    return PriorClient(http_client=http, sleep=sleeps, **kwargs), transport, sleeps


def alpha_table(client: PriorClient, domain: str) -> dict[str, list[float]]:
    snapshot = client.snapshot(domain)
    assert snapshot is not None
    return dict(zip(snapshot["observations"], snapshot["alpha"].tolist(), strict=True))


# --- every endpoint, on both databases -------------------------------------------------


def test_domain_lifecycle(store: PriorClient) -> None:
    created = store.create_domain("maze", ACTIONS, pseudocount=0.5, tie_policy="all", description="23x23")
    assert (created.name, created.actions, created.pseudocount) == ("maze", ACTIONS, [0.5] * 4)
    assert (created.tie_policy, created.description, created.version) == ("all", "23x23", 0)
    store.create_domain("grid", ["L", "R"], pseudocount=[1.0, 2.0])
    assert [d.name for d in store.list_domains()] == ["grid", "maze"]
    assert store.get_domain("grid").pseudocount == [1.0, 2.0]

    store.delete_domain("maze")
    with pytest.raises(NotFoundError) as missing:
        store.get_domain("maze")
    assert (missing.value.status, missing.value.type) == (404, "not_found")
    assert missing.value.details == {"domain": "maze"}
    assert [d.name for d in store.list_domains()] == ["grid"]


@pytest.mark.parametrize("format", ["npz", "json"])
def test_q_function_counts_argmax_and_splits_ties(store: PriorClient, format) -> None:  # type: ignore[no-untyped-def]
    store.create_domain("maze", ACTIONS, pseudocount=1.0)
    q = np.array([[1, 2, 3, 3], [0, 0, 0, 1], [5, 0, 0, 0]], dtype=float)
    [contribution] = store.submit_q_function("maze", q, ["a", "a", "b"], label="task-1", format=format)
    assert (contribution.kind, contribution.n_rows, contribution.label) == ("q_function", 3, "task-1")
    assert contribution.version == 1 and not contribution.replayed
    assert alpha_table(store, "maze") == {"a": [1, 1, 1.5, 2.5], "b": [2, 1, 1, 1]}
    domain = store.get_domain("maze")
    assert (domain.version, domain.n_observations, domain.n_contributions) == (1, 2, 1)


def test_weights_and_float32_q(store: PriorClient) -> None:
    store.create_domain("maze", ACTIONS, pseudocount=1.0)
    q = np.array([[0, 0, 1, 0], [0, 0, 1, 1]], dtype=np.float32)
    store.submit_q_function("maze", q, np.array(["x", "x"]), weight=2.0)
    assert alpha_table(store, "maze") == {"x": [1, 1, 4, 2]}


def test_trajectories_presence_and_visits(store: PriorClient) -> None:
    store.create_domain("maze", ACTIONS, pseudocount=1.0)
    loop = [("a", "E"), ("b", 1), ("a", "E"), {"obs": "goal", "action": None}]
    [presence] = store.submit_trajectories("maze", [loop])
    assert (presence.kind, presence.n_rows) == ("trajectories", 4)
    assert alpha_table(store, "maze") == {"a": [1, 1, 2, 1], "b": [1, 2, 1, 1]}
    store.submit_trajectories("maze", [loop], mode="visits", weight=0.5)
    assert alpha_table(store, "maze") == {"a": [1, 1, 3, 1], "b": [1, 2.5, 1, 1]}


def test_ledger_pages_and_exact_retraction(store: PriorClient) -> None:
    store.create_domain("maze", ACTIONS, pseudocount=1.0)
    ids = [
        store.submit_q_function("maze", np.eye(4)[[i % 4]], [f"o{i}"], label=str(i))[0].id for i in range(5)
    ]
    page = store.list_contributions("maze", limit=2)
    assert [c.id for c in page.contributions] == ids[:2] and page.next_after == ids[1]
    assert store.list_contributions("maze", after=ids[3]).contributions[0].label == "4"
    assert [c.id for c in store.iter_contributions("maze", page_size=2)] == ids

    retracted = store.retract("maze", ids[0])
    assert retracted.retracted_at is not None and retracted.retracted_version == 6
    assert "o0" not in alpha_table(store, "maze")
    with pytest.raises(ConflictError) as twice:
        store.retract("maze", ids[0])
    assert twice.value.status == 409 and twice.value.details["contribution"] == ids[0]
    with pytest.raises(NotFoundError):
        store.retract("maze", 999)


def test_priors_modes(store: PriorClient) -> None:
    store.create_domain("maze", ACTIONS, pseudocount=1.0)
    store.submit_q_function("maze", np.array([[0, 0, 0, 1.0]] * 3), ["a"] * 3)
    alpha = store.priors("maze", ["a", "unseen"], mode="alpha")
    assert alpha.priors.tolist() == [[1, 1, 1, 4], [1, 1, 1, 1]]
    assert alpha.known.tolist() == [True, False] and alpha.version == 1 and alpha.actions == ACTIONS
    mean = store.priors("maze", ["a"])
    np.testing.assert_allclose(mean.priors, [[1 / 7, 1 / 7, 1 / 7, 4 / 7]])
    first = store.priors("maze", ["a", "unseen"], mode="sample", seed=7)
    again = store.priors("maze", ["a", "unseen"], mode="sample", seed=7)
    np.testing.assert_array_equal(first.priors, again.priors)
    np.testing.assert_allclose(first.priors.sum(axis=1), 1.0)


def test_snapshot_revalidates_and_builds_a_table_prior(store: PriorClient) -> None:
    store.create_domain("maze", ACTIONS, pseudocount=[1, 1, 2, 2])
    store.submit_q_function("maze", np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]]), ["a", "b"])
    snapshot = store.snapshot("maze")
    assert snapshot is not None and snapshot["version"] == 1 and snapshot["actions"] == ACTIONS
    as_json = store.snapshot("maze", format="json")
    assert as_json is not None and as_json["observations"] == snapshot["observations"]
    np.testing.assert_array_equal(as_json["alpha"], snapshot["alpha"])
    np.testing.assert_array_equal(as_json["alpha0"], snapshot["alpha0"])
    assert as_json["etag"] == snapshot["etag"]

    assert store.snapshot("maze", etag=snapshot["etag"]) is None
    prior = TablePrior.from_snapshot(snapshot)
    np.testing.assert_allclose(prior.probs("a"), [2 / 7, 1 / 7, 2 / 7, 2 / 7])
    np.testing.assert_allclose(prior.probs("never"), [1 / 6, 1 / 6, 2 / 6, 2 / 6])
    store.submit_q_function("maze", np.array([[1.0, 0, 0, 0]]), ["c"])
    newer = store.snapshot("maze", etag=snapshot["etag"])
    assert newer is not None and newer["version"] == 2


def test_chunked_submissions_count_like_one(store: PriorClient) -> None:
    rng = np.random.default_rng(3)
    q = rng.integers(0, 3, size=(300, 4)).astype(float)  # many ties
    observations = [f"o{k}" for k in rng.integers(0, 40, size=300)]
    trajectories = [[(f"o{k}", int(rng.integers(4))) for k in rng.integers(0, 40, size=9)] for _ in range(30)]
    chunked = PriorClient(http_client=store._http, chunk_rows=32)
    for name, client in (("whole", store), ("chunked", chunked)):
        store.create_domain(name, ACTIONS, pseudocount=1.0)
        q_parts = client.submit_q_function(name, q, observations)
        t_parts = client.submit_trajectories(name, trajectories)
        assert len(q_parts) == (1 if client is store else 10)
        assert len(t_parts) == (1 if client is store else 10)  # 3 trajectories of 9 steps fit in 32
        assert sum(c.n_rows for c in q_parts) == 300
    whole, parts = alpha_table(store, "whole"), alpha_table(store, "chunked")
    assert whole.keys() == parts.keys()
    for key in whole:
        np.testing.assert_allclose(parts[key], whole[key], rtol=1e-12)
    assert store.get_domain("chunked").version == 20


# --- typed errors -----------------------------------------------------------------------


def test_typed_errors(app: TestClient) -> None:
    client = PriorClient(http_client=app)
    with pytest.raises(NotFoundError):
        client.submit_q_function("nowhere", np.ones((1, 4)), ["a"])
    client.create_domain("maze", ACTIONS, pseudocount=1.0)
    with pytest.raises(ConflictError) as exists:
        client.create_domain("maze", ACTIONS, pseudocount=1.0)
    assert exists.value.type == "conflict"
    with pytest.raises(UnprocessableEntityError) as width:
        client.submit_q_function("maze", np.ones((2, 3)), ["a", "b"])
    assert width.value.details == {"expected": 4, "got": 3}
    with pytest.raises(UnprocessableEntityError):
        client.create_domain("bad name!", ACTIONS, pseudocount=1.0)
    with pytest.raises(UnprocessableEntityError):
        client.submit_trajectories("maze", [[("a", "UP")]])
    with pytest.raises(ValueError, match="one observation per row"):
        client.submit_q_function("maze", np.ones((2, 4)), ["a"])


def test_payload_too_large(tmp_path) -> None:  # type: ignore[no-untyped-def]
    settings = Settings(database_url=f"sqlite:///{tmp_path / 's.sqlite'}", max_body_bytes=2048)
    with TestClient(create_app(settings)) as app:
        client = PriorClient(http_client=app)
        client.create_domain("maze", ACTIONS, pseudocount=1.0)
        with pytest.raises(PayloadTooLargeError) as large:
            client.submit_q_function("maze", np.ones((500, 4)), ["a"] * 500)
        assert large.value.details == {"max_body_bytes": 2048}
        # Smaller chunks fit under the limit.
        parts = PriorClient(http_client=app, chunk_rows=25).submit_q_function(
            "maze", np.ones((500, 4)), ["a"] * 500
        )
        assert len(parts) == 20


def test_api_keys_and_roles(tmp_path) -> None:  # type: ignore[no-untyped-def]
    settings = Settings(database_url=f"sqlite:///{tmp_path / 's.sqlite'}", require_auth=True)
    with TestClient(create_app(settings)) as app:
        engine = app.app.state.engine  # type: ignore[attr-defined]
        admin, _ = api_keys.create(engine, "admin")
        reader, _ = api_keys.create(engine, "reader")
        with pytest.raises(AuthenticationError) as anonymous:
            PriorClient(http_client=app, api_key="").list_domains()
        assert anonymous.value.status == 401
        with pytest.raises(AuthenticationError):
            PriorClient(http_client=app, api_key="ps_not-a-key").list_domains()
        PriorClient(http_client=app, api_key=admin).create_domain("maze", ACTIONS, pseudocount=1.0)
        as_reader = PriorClient(http_client=app, api_key=f"{reader}\n")  # as read from a key file
        assert [d.name for d in as_reader.list_domains()] == ["maze"]
        with pytest.raises(PermissionDeniedError) as denied:
            as_reader.submit_q_function("maze", np.ones((1, 4)), ["a"])
        assert denied.value.status == 403 and denied.value.details["needs"] == "writer"


def test_environment_configures_url_and_key(monkeypatch, app: TestClient) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("PRIORSTORE_URL", "http://store.example:9000/")
    monkeypatch.setenv("PRIORSTORE_API_KEY", "sk-test")
    seen: list[httpx.Request] = []
    app.event_hooks["request"].append(seen.append)
    client = PriorClient(http_client=app)
    assert client.health() == {"status": "ok"}
    assert str(seen[0].url) == "http://store.example:9000/healthz"
    assert seen[0].headers["Authorization"] == "Bearer sk-test"
    explicit = PriorClient(http_client=app, base_url="http://other:1", api_key="")
    explicit.ready()
    assert seen[1].url.host == "other" and "Authorization" not in seen[1].headers
    monkeypatch.delenv("PRIORSTORE_URL")
    assert PriorClient().base_url == "http://127.0.0.1:8000"


# --- retries ----------------------------------------------------------------------------


@pytest.mark.parametrize("lost", [httpx.ConnectError, httpx.ReadTimeout])
def test_a_retried_write_counts_once(app: TestClient, lost: type[httpx.TransportError]) -> None:
    client, transport, sleeps = faulty_client(app, *[drop_after_applying(lost)] * 3)
    client.create_domain("maze", ACTIONS, pseudocount=1.0)
    [contribution] = client.submit_q_function("maze", np.array([[0, 0, 0, 1.0]]), ["a"])
    assert contribution.replayed and contribution.version == 1
    assert alpha_table(client, "maze") == {"a": [1, 1, 1, 2]}
    retracted = client.retract("maze", contribution.id)
    assert retracted.replayed and retracted.retracted_version == 2
    assert client.get_domain("maze").version == 2
    writes = [r for r in transport.seen if is_write(r)]
    assert len(writes) == 6 and len(sleeps) == 3
    keys = [r.headers["Idempotency-Key"] for r in writes]
    assert keys[0] == keys[1] and keys[2] == keys[3] and keys[4] == keys[5]
    assert len(set(keys)) == 3  # one key per logical write


def test_a_retried_key_creation_leaves_one_live_key(app: TestClient) -> None:
    admin, _ = api_keys.create(app.app.state.engine, "admin")  # type: ignore[attr-defined]
    client, transport, _ = faulty_client(app, drop_after_applying(httpx.ReadTimeout), api_key=admin)
    made = client.create_key("reader", label="ci")
    assert len([r for r in transport.seen if r.url.path == "/v1/keys"]) == 2  # the lost answer, the retry
    readers = [k for k in client.list_keys() if k.role == "reader"]
    assert [k.prefix for k in readers if k.revoked_at is None] == [made.prefix]
    assert PriorClient(http_client=app, api_key=made.key).list_domains() == []


def test_a_retried_delete_that_already_happened_succeeds(app: TestClient) -> None:
    client, _, _ = faulty_client(app, drop_after_applying(httpx.ReadTimeout))
    client.create_domain("maze", ACTIONS, pseudocount=1.0)  # consumes the fault: counted once, replayed
    client, _, _ = faulty_client(app, drop_after_applying(httpx.ReadTimeout))
    client.delete_domain("maze")
    with pytest.raises(NotFoundError):
        client.get_domain("maze")
    with pytest.raises(NotFoundError):
        client.delete_domain("maze")  # a first attempt that finds nothing still raises


def test_retry_after_is_honoured(app: TestClient) -> None:
    client, transport, sleeps = faulty_client(app, answer(429, **{"Retry-After": "2"}), when=lambda r: True)
    assert client.create_domain("maze", ACTIONS, pseudocount=1.0).version == 0
    assert sleeps == [2.0] and len(transport.seen) == 2


def test_backoff_is_jittered_and_bounded(app: TestClient) -> None:
    client, transport, sleeps = faulty_client(app, *[answer(503)] * 4, when=lambda r: True)
    with pytest.raises(ServiceUnavailableError) as failed:
        client.list_domains()
    assert failed.value.status == 503 and len(transport.seen) == 4
    caps = [0.5, 1.0, 2.0]
    assert len(sleeps) == 3 and all(0 <= s <= cap for s, cap in zip(sleeps, caps, strict=True))


@pytest.mark.parametrize(("status", "cls"), [(500, InternalServerError), (503, ServiceUnavailableError)])
def test_status_errors_carry_the_status_and_the_answer(
    app: TestClient, status: int, cls: type[APIStatusError]
) -> None:
    client, _, _ = faulty_client(app, answer(status), when=lambda r: True, max_retries=0)
    with pytest.raises(APIStatusError) as failed:
        client.list_domains()
    assert type(failed.value) is cls and failed.value.status == status
    assert failed.value.response is not None and failed.value.response.status_code == status
    assert failed.value.response.json()["error"]["type"] == "throttled"
    assert isinstance(failed.value, InternalServerError) == (status != 503)


def test_too_long_retry_after_and_final_errors_are_not_retried(app: TestClient) -> None:
    client, transport, sleeps = faulty_client(
        app, answer(429, **{"Retry-After": "3600"}), when=lambda r: True
    )
    with pytest.raises(RateLimitError):
        client.list_domains()
    client.create_domain("maze", ACTIONS, pseudocount=1.0)
    [contribution] = client.submit_q_function("maze", np.ones((1, 4)), ["a"])
    client.retract("maze", contribution.id)
    before = len(transport.seen)
    with pytest.raises(ConflictError):
        client.retract("maze", contribution.id)
    assert len(transport.seen) == before + 1 and sleeps == []


def test_a_key_no_header_can_carry_is_refused_without_showing_it() -> None:
    secret = "ps_0123abcd_secret\x00part"
    with pytest.raises(ValueError) as refused:
        PriorClient(base_url="http://127.0.0.1:9", api_key=secret)
    assert "secret" not in str(refused.value)


def test_unreachable_server_raises_connection_error() -> None:
    sleeps = Sleeps()
    client = PriorClient(base_url="http://127.0.0.1:9", max_retries=2, timeout=2.0, sleep=sleeps)
    with client, pytest.raises(APIConnectionError) as down:
        client.health()
    assert len(sleeps) == 2 and down.value.status is None
    assert not isinstance(down.value, APITimeoutError)
    assert "http://127.0.0.1:9" in str(down.value)  # which store it could not reach


def test_an_answer_that_is_not_a_stores_is_named_not_pasted(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A URL that reaches some other web server: its page is summarised, not dumped into the error."""
    (tmp_path / "index.html").write_text("<!DOCTYPE html><html>" + "x" * 5000 + "</html>")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(tmp_path))
    with http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler) as other:
        threading.Thread(target=other.serve_forever, daemon=True).start()
        url = f"http://127.0.0.1:{other.server_address[1]}"
        with PriorClient(base_url=url) as client, pytest.raises(NotFoundError) as found:
            client.get_domain("maze")
        other.shutdown()
    message = str(found.value)
    assert "<html" not in message and len(message) < 300 and "not as a prior store does" in message


def test_a_failed_chunk_reports_what_was_applied(app: TestClient) -> None:
    PriorClient(http_client=app).create_domain("maze", ACTIONS, pseudocount=1.0)
    # First chunk: a 503, then applied on its retry; second chunk: a final 422.
    client, _, _ = faulty_client(app, answer(503), answer(422), chunk_rows=2)
    with pytest.raises(PartialSubmissionError) as partial:
        client.submit_q_function("maze", np.eye(4), ["a", "b", "c", "d"])
    assert [c.n_rows for c in partial.value.applied] == [2] and partial.value.n_chunks == 2
    assert isinstance(partial.value.__cause__, UnprocessableEntityError)
    assert set(alpha_table(client, "maze")) == {"a", "b"}


def test_large_queries_are_chunked(app: TestClient, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    client = PriorClient(http_client=app)
    client.create_domain("maze", ACTIONS, pseudocount=1.0)
    keys = [f"o{i}" for i in range(25)]
    client.submit_q_function("maze", np.eye(4)[np.arange(25) % 4], keys)
    whole = client.priors("maze", [*keys, "new"], mode="alpha")
    seeded = client.priors("maze", keys, mode="sample", seed=5)
    monkeypatch.setattr(prior_reads, "QUERY_CHUNK_KEYS", 10)
    chunked = client.priors("maze", [*keys, "new"], mode="alpha")
    np.testing.assert_array_equal(chunked.priors, whole.priors)
    assert chunked.observations == whole.observations and chunked.known.tolist() == whole.known.tolist()
    chunked_sample = client.priors("maze", keys, mode="sample", seed=5)
    np.testing.assert_array_equal(chunked_sample.priors[:10], seeded.priors[:10])  # chunk 0 keeps the seed
    np.testing.assert_array_equal(
        client.priors("maze", keys, mode="sample", seed=5).priors, chunked_sample.priors
    )


def test_a_json_snapshot_of_a_domain_with_no_counts_parses(store: PriorClient) -> None:
    store.create_domain("maze", ACTIONS, pseudocount=[1.0, 2.0, 3.0, 4.0])
    snapshot = store.snapshot("maze", format="json")
    assert snapshot is not None and snapshot["observations"] == []
    assert snapshot["alpha"].shape == (0, 4)
    prior = TablePrior.from_snapshot(snapshot)
    assert prior.probs("anything").tolist() == [0.1, 0.2, 0.3, 0.4]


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
