"""Priors from the ledger's history: as of a version, without some contributions, and the
checkpoints that keep replay short, checked against counts computed by hand."""

import io
import threading
import uuid
from concurrent.futures import ThreadPoolExecutor
from urllib.parse import urlencode

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import event, text
from typer.testing import CliRunner

from priorstore.app import create_app
from priorstore.ops.cli import app as cli
from priorstore.ops.verify import check_domain
from priorstore.reads import history
from priorstore.reads.ledger_filters import LedgerFilter
from priorstore.settings import Settings

ACTIONS = ["N", "S", "E", "W"]
BASE = "/v1/domains/grid"
EVERY = 2  # a checkpoint every 2 versions, so the ledgers below cross several


@pytest.fixture
def store(database_url):
    with TestClient(create_app(Settings(database_url=database_url, checkpoint_every=EVERY))) as http:
        yield http


def q_function(http, observations, q, tags=None):
    response = http.post(
        f"{BASE}/q-functions", json={"observations": observations, "q": q, "tags": tags or {}}
    )
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.fixture
def ledger(store):
    """Five versions, counted by hand below:

    v1 c1  x: N+1
    v2 c2  x: S+1, y: N+1        tags task=2
    v3     c1 retracted (a retraction before the as-of versions 3..5)
    v4 c3  y: E+1                 tags task=3
    v5     c3 retracted (after as_of=4)
    """
    assert (
        store.post("/v1/domains", json={"name": "grid", "actions": ACTIONS, "pseudocount": 1.0}).status_code
        == 201
    )
    c1 = q_function(store, ["x"], [[1, 0, 0, 0]])
    c2 = q_function(store, ["x", "y"], [[0, 1, 0, 0], [1, 0, 0, 0]], {"task": "2"})
    assert store.delete(f"{BASE}/contributions/{c1}").status_code == 200
    c3 = q_function(store, ["y"], [[0, 0, 1, 0]], {"task": "3"})
    assert store.delete(f"{BASE}/contributions/{c3}").status_code == 200
    return store, {"c1": c1, "c2": c2, "c3": c3}


COUNTS_AS_OF = {
    0: {},
    1: {"x": [1, 0, 0, 0]},
    2: {"x": [1, 1, 0, 0], "y": [1, 0, 0, 0]},
    3: {"x": [0, 1, 0, 0], "y": [1, 0, 0, 0]},
    4: {"x": [0, 1, 0, 0], "y": [1, 0, 1, 0]},
    5: {"x": [0, 1, 0, 0], "y": [1, 0, 0, 0]},
}


def snapshot(http, **params):
    response = http.get(f"{BASE}/snapshot", params=params)
    assert response.status_code == 200, response.text
    return response


def counts(body) -> dict[str, list[float]]:
    pairs = zip(body["observations"], body["alpha"], strict=True)
    return {key: [a - 1.0 for a in alpha] for key, alpha in pairs}


@pytest.mark.parametrize("version", sorted(COUNTS_AS_OF))
def test_the_snapshot_as_of_each_version_matches_the_hand_counts(ledger, version):
    http, _ = ledger
    response = snapshot(http, as_of=version)
    body = response.json()
    assert body["version"] == version
    assert counts(body) == COUNTS_AS_OF[version]
    assert "excluded" not in body
    assert response.headers["Cache-Control"] == "max-age=31536000, immutable"


def test_priors_as_of_a_version_match_the_hand_counts(ledger):
    http, _ = ledger
    got = http.get(f"{BASE}/priors", params={"obs": ["x", "y", "z"], "mode": "alpha", "as_of": 4}).json()
    assert got["version"] == 4
    assert got["priors"] == [[1, 2, 1, 1], [2, 1, 2, 1], [1, 1, 1, 1]]
    assert got["known"] == [True, True, False]
    posted = http.post(
        f"{BASE}/priors/query", json={"observations": ["y"], "mode": "alpha", "as_of": 2}
    ).json()
    assert posted["version"] == 2 and posted["priors"] == [[2, 1, 1, 1]]


def test_as_of_the_current_version_is_the_live_snapshot_under_its_own_tag(ledger):
    """The same counts here (dyadic weights), but the ledger's replay and the live table
    agree only to rounding in general: one tag names one body, so they are tagged apart."""
    http, _ = ledger
    live, past = snapshot(http), snapshot(http, as_of=5)
    assert past.json() == live.json()
    assert past.headers["ETag"] != live.headers["ETag"]
    for fmt in ("npz",):
        a, b = snapshot(http, format=fmt).content, snapshot(http, format=fmt, as_of=5).content
        with np.load(io.BytesIO(a)) as left, np.load(io.BytesIO(b)) as right:
            assert left.files == right.files
            for name in left.files:
                np.testing.assert_array_equal(left[name], right[name])


def test_live_and_replayed_counts_that_differ_never_share_a_tag(store):
    """A weight of 1e-10 is a live count, but the replay drops cells that close to zero:
    the live snapshot and the one as of the same version differ, so a tag held for one
    must not revalidate the other (it did: both were tagged by the version alone)."""
    assert store.post("/v1/domains", json={"name": "grid", "actions": ACTIONS}).status_code == 201
    body = {"observations": ["tiny"], "q": [[1, 0, 0, 0]], "weight": 1e-10}
    assert store.post(f"{BASE}/q-functions", json=body).status_code == 201
    live, past = snapshot(store), snapshot(store, as_of=1)
    assert live.json()["observations"] == ["tiny"] and past.json()["observations"] == []
    assert live.headers["ETag"] != past.headers["ETag"]
    held = {"If-None-Match": live.headers["ETag"]}
    crossed = store.get(f"{BASE}/snapshot", params={"as_of": 1}, headers=held)
    assert crossed.status_code == 200 and crossed.json() == past.json()
    back = store.get(f"{BASE}/snapshot", headers={"If-None-Match": past.headers["ETag"]})
    assert back.status_code == 200 and back.json() == live.json()


def test_a_past_snapshot_revalidates_with_a_304_and_never_changes(ledger):
    http, _ = ledger
    first = snapshot(http, as_of=2)
    tag = first.headers["ETag"]
    assert tag != snapshot(http).headers["ETag"]
    q_function(http, ["z"], [[0, 0, 0, 1]])  # the domain moves on; version 2 does not
    again = http.get(f"{BASE}/snapshot", params={"as_of": 2}, headers={"If-None-Match": tag})
    assert again.status_code == 304 and again.headers["ETag"] == tag
    assert again.headers["Cache-Control"] == "max-age=31536000, immutable"
    assert snapshot(http, as_of=2).json() == first.json()


@pytest.mark.parametrize(
    ("params", "expected", "excluded"),
    [
        # c2 excluded at version 4: x had only c1 (retracted at 3) and c2; y keeps c3.
        ({"as_of": 4, "exclude": "c2"}, {"y": [0, 0, 1, 0]}, ["c2"]),
        ({"as_of": 4, "exclude_tag": "task:2"}, {"y": [0, 0, 1, 0]}, ["c2"]),
        ({"as_of": 4, "only_tag": "task:3"}, {"y": [0, 0, 1, 0]}, ["c2"]),
        ({"as_of": 4, "exclude_tag": ["task:2", "task:3"]}, {}, ["c2", "c3"]),
        # Excluding a contribution retracted at or before the version changes nothing.
        ({"as_of": 4, "exclude": "c1"}, COUNTS_AS_OF[4], []),
        ({"exclude": "c3"}, COUNTS_AS_OF[5], []),
        # ... but one retracted after it is left out: c1 counted at version 2.
        ({"as_of": 2, "exclude": "c1"}, {"x": [0, 1, 0, 0], "y": [1, 0, 0, 0]}, ["c1"]),
        ({"as_of": 1, "only_tag": "task:2"}, {}, ["c1"]),
        ({"exclude_tag": "task:9"}, COUNTS_AS_OF[5], []),
        # Many terms are one set: 299 that match nothing and one that does.
        (
            {"as_of": 4, "exclude_tag": [f"task:{i}" for i in range(4, 303)] + ["task:2"]},
            {"y": [0, 0, 1, 0]},
            ["c2"],
        ),
        # Every only_tag must match: one key asked for two values keeps nothing.
        ({"as_of": 4, "only_tag": ["task:3", "task:2"]}, {}, ["c2", "c3"]),
        ({"as_of": 4, "only_tag": ["task:3", "task:3"]}, {"y": [0, 0, 1, 0]}, ["c2"]),
    ],
)
def test_excluded_contributions_match_the_hand_counts(ledger, params, expected, excluded):
    http, ids = ledger
    params = {k: ids.get(v, v) if isinstance(v, str) else v for k, v in params.items()}
    body = snapshot(http, **params).json()
    assert counts(body) == expected
    assert body["excluded"] == [ids[name] for name in excluded]
    keys = ["x", "y"]
    priors = http.get(f"{BASE}/priors", params={"obs": keys, "mode": "alpha", **params}).json()
    assert priors["excluded"] == body["excluded"]
    assert priors["priors"] == [[1 + c for c in expected.get(k, [0, 0, 0, 0])] for k in keys]


def test_a_filtered_snapshot_has_its_own_tag(ledger):
    http, ids = ledger
    plain = snapshot(http, as_of=4).headers["ETag"]
    by_id = snapshot(http, as_of=4, exclude=ids["c2"]).headers["ETag"]
    by_tag = snapshot(http, as_of=4, exclude_tag="task:2").headers["ETag"]
    assert plain != by_id and by_id != by_tag
    assert snapshot(http, as_of=4, exclude=[ids["c2"], ids["c2"]]).headers["ETag"] == by_id
    revalidated = http.get(
        f"{BASE}/snapshot", params={"as_of": 4, "exclude": ids["c2"]}, headers={"If-None-Match": by_id}
    )
    assert revalidated.status_code == 304
    without_as_of = snapshot(http, exclude=ids["c2"])
    assert "Cache-Control" not in without_as_of.headers  # it follows the domain's version


@pytest.mark.parametrize(
    "params",
    [
        {"as_of": 6},
        {"as_of": -1},
        {"as_of": 2**31},
        {"exclude": 999},
        {"exclude_tag": "nocolon"},
        {"only_tag": "bad key:v"},
        {"exclude": list(range(1001))},
    ],
)
def test_bad_history_requests_are_a_422(ledger, params):
    http, _ = ledger
    # A query string past the URL limit (1001 ids) is refused before it is parsed: a 414.
    get_status = 414 if len(urlencode(params, doseq=True)) > Settings().max_url_bytes else 422
    for response, status in (
        (http.get(f"{BASE}/snapshot", params=params), get_status),
        (http.get(f"{BASE}/priors", params={"obs": "x", **params}), get_status),
        (http.post(f"{BASE}/priors/query", json={"observations": ["x"], **params}), 422),
    ):
        assert response.status_code == status, (params, response.text)
        assert set(response.json()["error"]) == {"type", "message", "details"}


@pytest.mark.parametrize("name", ["as_of", "exclude", "seed"])
def test_an_integer_too_long_for_python_to_parse_is_a_422(ledger, name):
    """4,301 digits and more make Python's int() raise: that was a 500."""
    http, _ = ledger
    digits = "9" * 5000
    requests = [(f"{BASE}/priors", {"obs": "x", "mode": "sample", name: digits})]
    if name != "seed":
        requests.append((f"{BASE}/snapshot", {name: digits}))
    for path, params in requests:
        response = http.get(path, params=params)
        assert response.status_code == 422, (path, response.text)
        assert set(response.json()["error"]) == {"type", "message", "details"}


def test_a_star_on_a_request_that_is_a_422_answers_the_422(ledger):
    """`If-None-Match: *` matches any current snapshot, but a request that names unknown
    contributions has none: validation comes first (it answered 304)."""
    http, _ = ledger
    for params in ({"exclude": 999}, {"as_of": 2, "exclude": 999}, {"as_of": 6}):
        response = http.get(f"{BASE}/snapshot", params=params, headers={"If-None-Match": "*"})
        assert response.status_code == 422, (params, response.text)
        assert response.json()["error"]["type"] == "invalid_input"


def test_as_of_beyond_the_version_names_both(ledger):
    http, _ = ledger
    error = http.get(f"{BASE}/snapshot", params={"as_of": 6}).json()["error"]
    assert error["details"] == {"as_of": 6, "version": 5}


def test_past_reads_build_checkpoints_that_verify(ledger, engine):
    http, _ = ledger
    snapshot(http, as_of=5, exclude_tag="task:2")
    with engine.connect() as conn:
        versions = conn.execute(text("SELECT version FROM checkpoints ORDER BY version")).scalars().all()
    assert versions == [2, 4]
    assert check_domain(engine, "grid").ok
    for version, expected in COUNTS_AS_OF.items():  # now replayed from the checkpoints
        assert counts(snapshot(http, as_of=version).json()) == expected


def test_verify_catches_a_tampered_checkpoint(ledger, engine, database_url):
    http, _ = ledger
    snapshot(http, as_of=5, exclude_tag="task:2")
    with engine.begin() as conn:
        good = conn.execute(text("SELECT counts FROM checkpoints WHERE version = 4")).scalar_one()
        conn.execute(text("UPDATE checkpoints SET counts = :c WHERE version = 2"), {"c": good})
    check = check_domain(engine, "grid")
    assert not check.ok
    assert any(m.startswith("checkpoint 2:") for m in check.mismatches), check.mismatches
    assert not any(m.startswith("checkpoint 4:") for m in check.mismatches)
    result = CliRunner().invoke(cli, ["verify", "--database-url", database_url])
    assert result.exit_code == 1 and "checkpoint 2:" in result.output


def test_verify_repair_rebuilds_bad_checkpoints_under_a_new_tag(ledger, engine, database_url):
    """A bad checkpoint is derived data: `verify --repair` rebuilds it from the ledger, and
    the past priors it served get new tags, so no client keeps the wrong ones by a 304."""
    http, _ = ledger
    snapshot(http, as_of=5, exclude_tag="task:2")
    with engine.begin() as conn:
        good = conn.execute(text("SELECT counts FROM checkpoints WHERE version = 4")).scalar_one()
        conn.execute(text("UPDATE checkpoints SET counts = :c WHERE version = 2"), {"c": good})
    served = snapshot(http, as_of=3)
    assert counts(served.json()) != COUNTS_AS_OF[3]  # replayed from the bad checkpoint
    runner = CliRunner()
    repaired = runner.invoke(cli, ["verify", "--repair", "--database-url", database_url])
    assert repaired.exit_code == 0, repaired.output
    assert "checkpoints rebuilt" in repaired.output
    assert runner.invoke(cli, ["verify", "--database-url", database_url]).exit_code == 0
    held = {"If-None-Match": served.headers["ETag"]}
    again = http.get(f"{BASE}/snapshot", params={"as_of": 3}, headers=held)
    assert again.status_code == 200 and again.headers["ETag"] != served.headers["ETag"]
    for version, expected in COUNTS_AS_OF.items():
        assert counts(snapshot(http, as_of=version).json()) == expected


def test_one_read_builds_a_bounded_number_of_checkpoints(store, engine):
    """A long history is checkpointed a bounded stretch per request (one read built them
    all: 20,000 in one request after a jump of the version), and the answer is the same."""
    assert (
        store.post("/v1/domains", json={"name": "grid", "actions": ACTIONS, "pseudocount": 1.0}).status_code
        == 201
    )
    n = EVERY * (history.BUILT_PER_READ + 5)
    for i in range(n):
        q_function(store, [f"k{i % 3}"], [[0, 1, 0, 0]])
    expected = {f"k{k}": [0, len(range(k, n, 3)), 0, 0] for k in range(3)}
    for built, task in ((history.BUILT_PER_READ, 8), (history.BUILT_PER_READ + 5, 9)):
        assert counts(snapshot(store, as_of=n, exclude_tag=f"task:{task}").json()) == expected
        with engine.connect() as conn:
            assert conn.execute(text("SELECT COUNT(*) FROM checkpoints")).scalar_one() == built
    assert check_domain(engine, "grid").ok


def test_deleting_a_domain_deletes_its_checkpoints(ledger, engine):
    http, _ = ledger
    snapshot(http, as_of=5, exclude_tag="task:2")
    assert http.delete(BASE).status_code == 204
    with engine.connect() as conn:
        assert conn.execute(text("SELECT COUNT(*) FROM checkpoints")).scalar_one() == 0


# A random ledger: each step adds a small Q-function (tagged with one of three tasks) or
# retracts a live contribution; weights are dyadic so sums in any order are exact.
steps = st.lists(
    st.one_of(
        st.tuples(
            st.just("add"),
            st.lists(st.sampled_from("abcde"), min_size=1, max_size=3),
            st.integers(0, 3),
            st.sampled_from([0.5, 1.0, 2.0]),
            st.integers(0, 2),
        ),
        st.tuples(st.just("retract"), st.integers(0, 50)),
    ),
    min_size=1,
    max_size=14,
)


@pytest.fixture(scope="module")
def hypothesis_store(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('history') / 'store.sqlite'}"
    with TestClient(create_app(Settings(database_url=url, checkpoint_every=3))) as http:
        yield http


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ledger_steps=steps)
def test_checkpoints_agree_with_replay_on_random_ledgers(hypothesis_store, ledger_steps):
    http = hypothesis_store
    engine = http.app.state.engine
    name = f"h{uuid.uuid4().hex}"
    assert (
        http.post("/v1/domains", json={"name": name, "actions": ACTIONS, "pseudocount": 1.0}).status_code
        == 201
    )
    # Per version, by hand: the cells each live contribution added, and its task.
    added: dict[int, tuple[dict[tuple[str, int], float], int]] = {}
    live: list[int] = []
    by_version: list[dict[int, tuple[dict[tuple[str, int], float], int]]] = [{}]
    for step in ledger_steps:
        if step[0] == "add":
            _, keys, action, weight, task = step
            q = [[1.0 if a == action else 0.0 for a in range(4)] for _ in keys]
            response = http.post(
                f"/v1/domains/{name}/q-functions",
                json={"observations": keys, "q": q, "weight": weight, "tags": {"task": str(task)}},
            )
            cid = response.json()["id"]
            cells: dict[tuple[str, int], float] = {}
            for key in keys:
                cells[(key, action)] = cells.get((key, action), 0.0) + weight
            added[cid] = (cells, task)
            live.append(cid)
        elif live:
            cid = live.pop(step[1] % len(live))
            assert http.delete(f"/v1/domains/{name}/contributions/{cid}").status_code == 200
        else:
            continue
        by_version.append({c: added[c] for c in live})
    record_version = len(by_version) - 1
    for version in range(record_version, -1, -1):  # newest first: the first read builds checkpoints
        for task in (None, 1):
            flt = LedgerFilter(as_of=version, exclude_tags=(("task", str(task)),) if task is not None else ())
            past = history.read(engine, name, flt, every=3)
            expected: dict[str, list[float]] = {}
            for cells, cell_task in by_version[version].values():
                if task is not None and cell_task == task:
                    continue
                for (key, action), amount in cells.items():
                    expected.setdefault(key, [0.0] * 4)[action] += amount
            got = dict(zip(past.table.keys.tolist(), past.table.counts.tolist(), strict=True))
            assert got == expected, (version, task)
    assert check_domain(engine, name).ok
    with engine.connect() as conn:
        stored = conn.execute(
            text(
                "SELECT c.version FROM checkpoints c JOIN domains d ON d.id = c.domain_id "
                "WHERE d.name = :n ORDER BY c.version"
            ),
            {"n": name},
        ).scalars()
        assert list(stored) == list(range(3, record_version + 1, 3))


def test_concurrent_first_reads_build_each_checkpoint_once(store, engine):
    """Readers racing to build the same checkpoints store one each and agree."""
    assert (
        store.post("/v1/domains", json={"name": "grid", "actions": ACTIONS, "pseudocount": 1.0}).status_code
        == 201
    )
    for i in range(9):
        q_function(store, [f"k{i % 4}"], [[0, 0, 0, 1]], {"task": str(i % 3)})
    with ThreadPoolExecutor(4) as pool:
        pasts = list(pool.map(lambda _: history.read(engine, "grid", LedgerFilter(as_of=9), EVERY), range(4)))
    expected = {f"k{k}": [0, 0, 0, len(range(k, 9, 4))] for k in range(4)}
    for past in pasts:
        assert dict(zip(past.table.keys.tolist(), past.table.counts.tolist(), strict=True)) == expected
    with engine.connect() as conn:
        versions = conn.execute(text("SELECT version FROM checkpoints ORDER BY version")).scalars().all()
    assert versions == [2, 4, 6, 8]
    assert check_domain(engine, "grid").ok


def test_eight_concurrent_first_reads_build_and_store_each_checkpoint_once(store, engine):
    """The first readers of a long unread ledger share the build (was: each built them all)."""
    assert store.post("/v1/domains", json={"name": "grid", "actions": ACTIONS}).status_code == 201
    for i in range(40):
        q_function(store, [f"k{i % 7}", f"j{i}"], [[0, 0, 0, 1], [1, 0, 0, 0]])
    inserts = []

    def count_inserts(conn, cursor, statement, *_):
        if statement.lstrip().upper().startswith("INSERT INTO CHECKPOINTS"):
            inserts.append(statement)

    event.listen(engine, "before_cursor_execute", count_inserts)
    start = threading.Barrier(8)

    def first_read(_):
        start.wait()
        return history.read(engine, "grid", LedgerFilter(as_of=40), EVERY)

    try:
        with ThreadPoolExecutor(8) as pool:
            pasts = list(pool.map(first_read, range(8)))
    finally:
        event.remove(engine, "before_cursor_execute", count_inserts)
    assert len(inserts) == 40 // EVERY
    assert len({past.table.counts.tobytes() for past in pasts}) == 1
    assert check_domain(engine, "grid").ok


@pytest.mark.parametrize("value", ["x", "1.5", "²", " 1", "", "99999999999999999999"])
def test_a_malformed_version_or_id_in_a_query_string_is_a_422(ledger, value):
    http, _ = ledger
    for name in ("as_of", "exclude"):
        response = http.get(f"{BASE}/snapshot", params={name: value})
        assert response.status_code == 422, (name, value, response.text)
        assert response.json()["error"]["type"] == "invalid_input"
    twice = http.get(f"{BASE}/priors", params={"obs": "x", "as_of": [1, 2]})
    assert twice.status_code == 422


def test_the_openapi_page_documents_the_history_parameters(ledger):
    http, _ = ledger
    paths = http.get("/openapi.json").json()["paths"]
    for path in (f"{BASE}/priors", f"{BASE}/snapshot"):
        names = {p["name"] for p in paths[path.replace("grid", "{name}")]["get"]["parameters"]}
        assert {"as_of", "exclude", "exclude_tag", "only_tag"} <= names
