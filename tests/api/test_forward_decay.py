"""Forward decay: a decaying domain's live reads come from decayed counts its writes keep, and
equal the definition (each live contribution's delta times 2^(-(V - v)/H)) and the ledger
replayed, to 1e-9 relative, after any sequence of submits, retractions and imports, rebases
included; under concurrent writers and retried writes too."""

import itertools
import json
import math
import threading

import numpy as np
import pytest
from alembic import command
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from priorstore.app import create_app
from priorstore.counting import forward_decay
from priorstore.settings import Settings
from priorstore.store.migrate import alembic_config

from ..support import new_postgres_database

ACTIONS = ["N", "S", "E", "W"]
KEYS = ["a", "b", "c", "d", "e"]
RTOL, ATOL = 1e-9, forward_decay.ABSOLUTE_FLOOR
EXAMPLES = itertools.count()


@pytest.fixture
def store(database_url):
    with TestClient(create_app(Settings(database_url=database_url, checkpoint_every=4))) as http:
        yield http


def create(http, name, half_life):
    body = {"name": name, "actions": ACTIONS, "pseudocount": 0.5, "half_life": half_life}
    assert http.post("/v1/domains", json=body).status_code == 201


def q_body(cells, weight, label):
    """A Q-function whose argmax gives each listed (key, action) `weight` (one cell per key)."""
    q = [[1.0 if a == action else 0.0 for a in range(len(ACTIONS))] for _, action in cells]
    return {"observations": [key for key, _ in cells], "q": q, "weight": weight, "label": label}


def submit(http, name, cells, weight, label, key=None):
    headers = {"Idempotency-Key": key} if key else {}
    response = http.post(
        f"/v1/domains/{name}/q-functions", json=q_body(cells, weight, label), headers=headers
    )
    assert response.status_code in (200, 201), response.text
    return response.json()["id"]


def ledger_page(http, name):
    found, after = [], None
    while True:
        params = {"limit": 1000, **({} if after is None else {"after": after})}
        page = http.get(f"/v1/domains/{name}/contributions", params=params).json()
        found += page["contributions"]
        after = page["next_after"]
        if after is None:
            return found


def by_definition(http, name, cells_of, half_life):
    """The decayed counts of KEYS by the issue's definition, from the ledger's versions and
    the cells each label was given (the store's own replay is not used)."""
    version = http.get(f"/v1/domains/{name}").json()["version"]
    counts = np.zeros((len(KEYS), len(ACTIONS)))
    for item in ledger_page(http, name):
        if item["retracted_version"] is None:
            weight = math.pow(2.0, -(version - item["version"]) / half_life)
            for key, action in cells_of[item["label"]]:
                counts[KEYS.index(key), action] += item["weight"] * weight
    return version, counts


def check_reads(http, name, cells_of, half_life):
    version, expected = by_definition(http, name, cells_of, half_life)
    params = {"obs": KEYS, "mode": "alpha"}
    live = http.get(f"/v1/domains/{name}/priors", params=params).json()
    replayed = http.get(f"/v1/domains/{name}/priors", params={**params, "as_of": version}).json()
    assert live["version"] == version and live["half_life"] == half_life
    for body in (live, replayed):
        np.testing.assert_allclose(body["effective_counts"], expected.sum(axis=1), rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(np.array(body["priors"]) - 0.5, expected, rtol=RTOL, atol=1e-12)
    assert live["known"] == replayed["known"]
    snapshot = http.get(f"/v1/domains/{name}/snapshot").json()
    rows = [KEYS.index(key) for key in snapshot["observations"]]
    np.testing.assert_allclose(snapshot["effective_counts"], expected[rows].sum(axis=1), rtol=RTOL, atol=ATOL)
    assert snapshot["observations"] == [k for k, known in zip(KEYS, live["known"], strict=True) if known]


cell_lists = st.lists(
    st.tuples(st.sampled_from(KEYS), st.integers(0, len(ACTIONS) - 1)),
    min_size=1,
    max_size=4,
    unique_by=lambda c: c[0],
)
weights = st.floats(1e-3, 1e3)
operations = st.lists(
    st.one_of(
        st.tuples(st.just("submit"), cell_lists, weights),
        st.tuples(st.just("retract"), st.integers(0, 50)),
        st.tuples(
            st.just("import"), st.lists(st.tuples(cell_lists, weights, st.booleans()), min_size=1, max_size=3)
        ),
    ),
    min_size=1,
    max_size=14,
)
#: 0.05: twenty halvings a version, a rebase every 13 versions and weights down to the floor.
half_lives = st.sampled_from([0.05, 0.7, 3.0, 1000.0])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(half_life=half_lives, steps=operations)
def test_live_decayed_reads_equal_the_definition_and_the_replay(store, half_life, steps):
    name = f"fd{next(EXAMPLES)}"  # one domain per example
    create(store, name, half_life)
    cells_of: dict[str, list] = {}
    live_ids: list[int] = []
    for number, step in enumerate(steps):
        if step[0] == "submit":
            label = f"s{number}"
            cells_of[label] = step[1]
            live_ids.append(submit(store, name, step[1], step[2], label))
        elif step[0] == "retract" and live_ids:
            gone = live_ids.pop(step[1] % len(live_ids))
            assert store.delete(f"/v1/domains/{name}/contributions/{gone}").status_code == 200
        elif step[0] == "import":
            imported_into(store, name, half_life, step[1], number, cells_of)
            live_ids = [c["id"] for c in ledger_page(store, name) if c["retracted_version"] is None]
        check_reads(store, name, cells_of, half_life)


def imported_into(http, name, half_life, items, number, cells_of):
    """Import an export of another domain's contributions (some retracted) into `name`: they
    are numbered after its own."""
    source = f"{name}-src{number}"
    create(http, source, half_life)
    for index, (cells, weight, retracted) in enumerate(items):
        label = f"i{number}-{index}"
        cells_of[label] = cells
        made = submit(http, source, cells, weight, label)
        if retracted:
            assert http.delete(f"/v1/domains/{source}/contributions/{made}").status_code == 200
    document = http.get(f"/v1/domains/{source}/export").json()
    document["domain"]["name"] = name
    assert http.post("/v1/import", content=json.dumps(document)).status_code in (200, 201)
    assert http.delete(f"/v1/domains/{source}").status_code in (200, 204)


def test_a_copy_imported_with_its_versions_reads_as_the_original(store, tmp_path):
    create(store, "fade", 0.05)  # rebased while it is written, and again by the copy
    cells_of = {}
    for number in range(30):
        cells = [(KEYS[number % 5], number % 4), (KEYS[(number + 2) % 5], (number + 1) % 4)]
        cells_of[f"c{number}"] = cells
        made = submit(store, "fade", cells, 1.0 + number, f"c{number}")
        if number % 7 == 3:
            assert store.delete(f"/v1/domains/fade/contributions/{made}").status_code == 200
    document = store.get("/v1/domains/fade/export").content
    with TestClient(create_app(Settings(database_url=f"sqlite:///{tmp_path / 'copy.sqlite'}"))) as copy:
        assert copy.post("/v1/import", content=document).status_code in (200, 201)
        check_reads(copy, "fade", cells_of, 0.05)
        params = {"obs": KEYS, "mode": "alpha"}
        np.testing.assert_allclose(
            copy.get("/v1/domains/fade/priors", params=params).json()["effective_counts"],
            store.get("/v1/domains/fade/priors", params=params).json()["effective_counts"],
            rtol=RTOL,
            atol=ATOL,
        )
    check_reads(store, "fade", cells_of, 0.05)


def test_a_retraction_that_cancels_most_of_a_cell_leaves_the_rest_exact(store):
    """A cell holding an old contribution and one 60 half-lives newer: retracting the new one
    leaves 2^-60 of what was there, less than the rounding of the sum; it is summed again."""
    create(store, "fade", 1.0)
    cells_of = {"old": [("a", 0)], "new": [("a", 0)]}
    submit(store, "fade", [("a", 0)], 3.0, "old")
    for number in range(59):
        cells_of[f"f{number}"] = [("b", 1)]
        submit(store, "fade", [("b", 1)], 1.0, f"f{number}")
    new = submit(store, "fade", [("a", 0)], 1.0, "new")
    assert store.delete(f"/v1/domains/fade/contributions/{new}").status_code == 200
    body = store.get("/v1/domains/fade/priors", params={"obs": ["a"], "mode": "alpha"}).json()
    assert body["effective_counts"][0] == pytest.approx(3.0 * 2.0**-61, rel=1e-12)
    check_reads(store, "fade", cells_of, 1.0)


def test_own_half_life_reads_are_tagged_apart_from_the_replay_and_revalidate(store):
    create(store, "fade", 2.0)
    submit(store, "fade", [("a", 0)], 1.0, "x")
    first = store.get("/v1/domains/fade/snapshot")
    tag = first.headers["ETag"]
    assert tag.endswith('.1.d2.0"')  # the live decayed counts: no `.h` (not the ledger's)
    asked = store.get("/v1/domains/fade/snapshot", params={"half_life": 2})
    assert asked.headers["ETag"] == tag and asked.content == first.content
    held = {"If-None-Match": tag}
    assert store.get("/v1/domains/fade/snapshot", headers=held).status_code == 304
    assert store.get("/v1/domains/fade/snapshot", params={"as_of": 1}, headers=held).status_code == 200
    other = store.get("/v1/domains/fade/snapshot", params={"half_life": 3}, headers=held)
    assert other.status_code == 200 and other.headers["ETag"].endswith('.1.h.d3.0"')
    submit(store, "fade", [("a", 1)], 1.0, "y")
    moved = store.get("/v1/domains/fade/snapshot", headers=held)
    assert moved.status_code == 200 and moved.headers["ETag"].endswith('.2.d2.0"')
    assert moved.json()["effective_counts"] == [pytest.approx(2**-0.5 + 1.0, rel=1e-12)]


def test_concurrent_writers_and_retried_writes_keep_the_decayed_counts_exact(store):
    """Four threads submit (each write sent twice with one Idempotency-Key) and retract at
    once: every write counts once, in the undecayed and the decayed counts alike."""
    create(store, "fade", 3.0)
    cells_of: dict[str, list] = {}
    lock = threading.Lock()
    failures: list[BaseException] = []

    def writer(worker: int) -> None:
        try:
            mine = []
            for number in range(12):
                label = f"w{worker}-{number}"
                cells = [
                    (KEYS[(worker + number) % 5], number % 4),
                    (KEYS[(worker * 3 + number) % 5], worker % 4),
                ]
                cells = list(dict(cells).items())
                with lock:
                    cells_of[label] = cells
                first = submit(store, "fade", cells, 1.0 + worker, label, key=label)
                assert submit(store, "fade", cells, 1.0 + worker, label, key=label) == first
                mine.append(first)
                if number % 4 == 3:
                    gone = mine.pop(0)
                    key = {"Idempotency-Key": f"r{gone}"}
                    assert (
                        store.delete(f"/v1/domains/fade/contributions/{gone}", headers=key).status_code == 200
                    )
                    assert (
                        store.delete(f"/v1/domains/fade/contributions/{gone}", headers=key).status_code == 200
                    )
        except BaseException as exc:  # reported by the main thread
            failures.append(exc)

    threads = [threading.Thread(target=writer, args=(worker,)) for worker in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not failures, failures
    assert len(ledger_page(store, "fade")) == 48
    check_reads(store, "fade", cells_of, 3.0)


@pytest.mark.parametrize(
    "params",
    [
        {"as_of": 5},
        {"half_life": 0.5},
        {"as_of": 6, "half_life": 4},
        {"exclude_tag": "task:1"},
        {"only_tag": "task:0", "as_of": 7},
        {"exclude": "FIRST"},
    ],
)
def test_a_look_up_that_replays_reads_only_its_keys_deltas_and_equals_the_whole_replay(store, params):
    """A past, filtered or other-half-life look-up of a decaying domain decodes only the
    contributions that touched its keys: its answer is the whole replay's (the snapshot's)."""
    create(store, "fade", 2.0)
    ids = []
    for number in range(9):
        body = q_body(
            [(KEYS[number % 5], number % 4), (KEYS[(number + 1) % 5], 0)], 1.0 + number, f"c{number}"
        )
        body["tags"] = {"task": str(number % 2)}
        ids.append(store.post("/v1/domains/fade/q-functions", json=body).json()["id"])
    assert store.delete(f"/v1/domains/fade/contributions/{ids[3]}").status_code == 200
    params = {key: ids[0] if value == "FIRST" else value for key, value in params.items()}
    snapshot = store.get("/v1/domains/fade/snapshot", params=params).json()
    wanted = ["b", "e", "nowhere"]
    body = store.get("/v1/domains/fade/priors", params={**params, "obs": wanted, "mode": "alpha"}).json()
    whole = dict(zip(snapshot["observations"], snapshot["alpha"], strict=True))
    assert body["known"] == [key in whole for key in wanted]
    assert body["priors"] == [whole.get(key, [0.5] * 4) for key in wanted]
    effective = dict(zip(snapshot["observations"], snapshot["effective_counts"], strict=True))
    assert body["effective_counts"] == [effective.get(key, 0.0) for key in wanted]
    assert body.get("excluded") == snapshot.get("excluded")


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_the_migration_keeps_decayed_counts_for_a_domain_that_had_a_half_life(tmp_path, backend):
    """A store written before revision 0011 (here: written at head, then taken back to 0010,
    which drops the decayed counts) gets them from its ledger on upgrading."""

    def check(url: str) -> None:
        cells_of = {}
        with TestClient(create_app(Settings(database_url=url))) as http:
            create(http, "fade", 0.7)
            for number in range(12):
                cells = [(KEYS[number % 5], number % 4), (KEYS[(number + 3) % 5], 1)]
                cells_of[f"c{number}"] = cells
                made = submit(http, "fade", cells, 1.0 + number, f"c{number}")
                if number % 5 == 2:
                    assert http.delete(f"/v1/domains/fade/contributions/{made}").status_code == 200
        command.downgrade(alembic_config(url), "0010")
        command.upgrade(alembic_config(url), "head")
        with TestClient(create_app(Settings(database_url=url), migrate=False)) as http:
            check_reads(http, "fade", cells_of, 0.7)
            submit(http, "fade", [("a", 2)], 5.0, "later")  # and the kept counts go on from there
            cells_of["later"] = [("a", 2)]
            check_reads(http, "fade", cells_of, 0.7)

    if backend == "sqlite":
        check(f"sqlite:///{tmp_path / 'old.sqlite'}")
    else:
        with new_postgres_database() as url:
            check(url)
