"""The dashboard's pages on the real app, on SQLite and PostgreSQL: each answers with the
store's own-origin policy and local assets, reads the history the API reads, and changes
nothing. (The browser tests, tests/system/test_dashboard.py, follow the pages as a user.)"""

import re
import threading
import time

import numpy as np
import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient

from priorstore.api import ui_routes
from priorstore.reads.ledger_filters import LedgerFilter
from priorstore.ui import charts, summaries, tables

ACTIONS = ["N", "S", "E", "W"]
KEYS = ["occ8.v1:00000000", "occ8.v1:01100010", "occ8.v1:11111110"]


def _fill(http: TestClient) -> None:
    for name in ("maze", "a_b", "axb"):
        body = {"name": name, "actions": ACTIONS, "encoder": "occ8.v1"}
        assert http.post("/v1/domains", json=body).status_code == 201
    for task in range(3):
        q = [[1, 0, 0, 0], [0, task, 1, 0], [0, 0, 0, 1]]
        body = {"observations": KEYS, "q": q, "tags": {"task": str(task)}}
        assert http.post("/v1/domains/maze/q-functions", json=body).status_code == 201
    assert http.delete("/v1/domains/maze/contributions/1").status_code == 200


PAGES = [
    "/ui",
    "/ui?q=maze",
    "/ui/domains/maze",
    "/ui/domains/maze?as_of=2&tag=task:1",
    "/ui/domains/maze?exclude_tag=task:1",
    f"/ui/domains/maze/observations?key={KEYS[1]}&only_tag=task:2",
    "/ui/domains/maze/diff?from=1&as_of=3",
    "/ui/domains/maze/map?world=actionpriors/RandomMaze-v0&seed=4&as_of=2",
]


def test_every_page_is_same_origin_only_and_changes_nothing(client: TestClient) -> None:
    _fill(client)
    before = client.get("/v1/domains").json()
    for page in PAGES:
        response = client.get(page)
        assert response.status_code == 200, (page, response.text[:500])
        policy = response.headers["content-security-policy"]
        assert "default-src 'self'" in policy and "unsafe-inline" not in policy
        for asset in re.findall(r'(?:src|href)="([^"]+)"', response.text):
            assert asset.startswith("/") and not asset.startswith("//"), (page, asset)
        assert "<script" not in response.text  # nothing to run: the figures are drawn on the server
    assert client.get("/ui/static/style.css").status_code == 200
    assert client.get("/v1/domains").json() == before


def test_the_dashboard_takes_no_write_but_signing_in_and_out(client: TestClient) -> None:
    writes = {
        (route.path, method)
        for route in ui_routes.router.routes
        if isinstance(route, APIRoute)
        for method in route.methods - {"GET", "HEAD"}
    }
    assert writes == {("/ui/sign-in", "POST"), ("/ui/sign-out", "POST")}
    assert client.post("/ui/domains/maze").status_code == 405


def test_the_version_plot_counts_the_ledger_and_search_matches_names_literally(client: TestClient) -> None:
    _fill(client)
    page = client.get("/ui/domains/maze").text
    for version in (1, 2, 3):
        assert f"from version {version}: 1 applied" in page
    assert "from version 4: 1 retracted" in page
    assert ">version 1</text>" in page and ">version 4</text>" in page  # a bar a version: no "4+"
    found = client.get("/ui?q=a_b").text  # `_` is a character here, not a wildcard
    assert 'data-domain="a_b"' in found and 'data-domain="axb"' not in found
    assert 'data-domain="maze"' in client.get("/ui?q=MAZ").text  # search ignores case
    # The one form of a page carries every filter term of its URL, so resubmitting keeps them.
    form = client.get("/ui/domains/maze/diff?from=2&exclude_tag=task:1&exclude_tag=task:2").text
    assert 'name="exclude_tag" value="task:1"' in form and 'name="exclude_tag" value="task:2"' in form


def test_the_live_figures_follow_writes_and_equal_a_fresh_read(client: TestClient, monkeypatch) -> None:
    """After a write the live table is the kept one moved forward by the ledger's changes,
    not a million counts read again: it must hold what reading the counts afresh holds."""
    _fill(client)
    state = client.app.state  # type: ignore[attr-defined]
    assert client.get("/ui/domains/maze").status_code == 200  # keeps the live table
    loads = []
    load = tables.load
    # Only this domain's: the dashboard's keeper may load the others meanwhile, in the background.
    monkeypatch.setattr(tables, "load", lambda *args: args[1] != "maze" or loads.append(args) or load(*args))
    body = {"observations": [KEYS[0], "occ8.v1:00011000"], "q": [[0, 0, 3, 0], [0, 1, 0, 0]]}
    assert client.post("/v1/domains/maze/q-functions", json=body).status_code == 201
    assert client.delete("/v1/domains/maze/contributions/3").status_code == 200
    page = client.get("/ui/domains/maze").text
    domain = client.get("/v1/domains/maze").json()
    assert f'data-observations="{domain["n_observations"]}"' in page
    assert loads == []  # moved forward, not read again
    kept = state.ui_tables.read(state.engine, "maze", LedgerFilter(), state.settings.checkpoint_every)
    fresh = tables.load(state.engine, "maze", LedgerFilter(), state.settings.checkpoint_every)
    assert kept.tag == fresh.tag and kept.record.version == domain["version"]
    assert kept.table.merged().keys.tolist() == fresh.table.merged().keys.tolist()
    assert np.allclose(kept.table.merged().counts, fresh.table.merged().counts, rtol=0, atol=1e-12)


def test_the_ledger_marks_the_contributions_a_read_sums(client: TestClient) -> None:
    """Tasks 0, 1 and 2 at versions 1-3, the first retracted at version 4."""
    _fill(client)
    expected = {
        "": {1: "no: retracted", 2: "yes", 3: "yes"},
        "?as_of=2": {1: "yes", 2: "yes", 3: "no: later"},
        "?exclude_tag=task:1": {1: "no: retracted", 2: "no: filtered out", 3: "yes"},
    }
    row = re.compile(r'<tr data-id="(\d+)" data-counted="(yes|no)".*?<td>(yes|no: [a-z ]+)</td>', re.S)
    for query, in_read in expected.items():
        page = client.get(f"/ui/domains/maze{query}").text
        marked = {int(i): (counted, said) for i, counted, said in row.findall(page)}
        assert marked == {i: ("yes" if said == "yes" else "no", said) for i, said in in_read.items()}, query


def test_a_forms_empty_fields_leave_the_url_by_a_redirect(client: TestClient) -> None:
    _fill(client)
    for asked, clean in [
        ("/ui/domains/maze?as_of=&exclude_tag=&only_tag=", "/ui/domains/maze"),
        (
            "/ui/domains/maze/diff?from=1&as_of=&exclude_tag=task%3A1&only_tag=",
            "/ui/domains/maze/diff?from=1&exclude_tag=task%3A1",
        ),
    ]:
        response = client.get(asked, follow_redirects=False)
        assert response.status_code == 303 and response.headers["location"] == clean
        assert client.get(clean, follow_redirects=False).status_code == 200


def test_the_map_shades_the_cells_whose_observation_the_prior_has_not_seen(client: TestClient) -> None:
    _fill(client)
    page = client.get("/ui/domains/maze/map?world=actionpriors/RandomMaze-v0&seed=4").text
    known = int(re.search(r'data-known="(\d+)"', page).group(1))
    seen, unseen = page.count('fill="#fff" stroke'), page.count(f'fill="{charts.UNSEEN_CELL}"')
    assert seen == known > 0 and unseen > 0


def test_filtered_and_past_figures_moved_from_the_live_table_equal_the_history_read(
    client: TestClient, monkeypatch
) -> None:
    """A filtered or past read's figures come from the kept live table moved by the deltas of
    the contributions between; they must be the figures of the API's own replayed read."""
    monkeypatch.setattr(tables, "CHECKPOINT_COST_PER_KEY", 1e6)  # every past read moves from now
    _fill(client)
    state = client.app.state  # type: ignore[attr-defined]
    cache: tables.TableCache = state.ui_tables
    every = state.settings.checkpoint_every
    body = {"observations": [KEYS[0], "occ8.v1:00011000"], "q": [[0, 0, 3, 0], [0, 1, 0, 0]]}
    assert client.post("/v1/domains/maze/q-functions", json=body).status_code == 201
    cache.live(state.engine, "maze", every)
    for ledger_filter in [
        LedgerFilter(exclude_tags=(("task", "1"),)),
        LedgerFilter(only_tags=(("task", "2"),)),
        LedgerFilter(as_of=2),
        LedgerFilter(as_of=5),
        LedgerFilter(as_of=3, exclude_tags=(("task", "2"),)),
    ]:
        moved = cache.figures(state.engine, "maze", ledger_filter, every)
        exact = tables.load(state.engine, "maze", ledger_filter, every)
        if not ledger_filter.excludes:
            assert moved.base == cache.live(state.engine, "maze", every).tag
        assert moved.tag.lstrip("~") == exact.tag and moved.record.version == exact.record.version
        assert moved.table.merged().keys.tolist() == exact.table.merged().keys.tolist()
        assert np.allclose(moved.table.merged().counts, exact.table.merged().counts, rtol=0, atol=1e-12)
        found = cache.summary(moved)
        expected = summaries.informativeness(exact.table.merged(), exact.record.pseudocount)
        assert (found.n_observations, found.entropy_counts, found.count_counts) == (
            expected.n_observations,
            expected.entropy_counts,
            expected.count_counts,
        )
        assert [c.key for c in found.most_certain] == [c.key for c in expected.most_certain]


def test_past_figures_replayed_from_a_kept_checkpoint_are_the_history_reads_to_the_bit(
    client: TestClient, monkeypatch
) -> None:
    """A version far behind the live one is the checkpoint before it (decoded once, kept)
    plus the ledger after it, summed as `history.read` sums them: the same counts to the
    last bit, so the observation page may print them; a diff of two versions moved from the
    one checkpoint compares only the keys either changed."""
    _fill(client)
    state = client.app.state  # type: ignore[attr-defined]
    rng = np.random.default_rng(5)
    for task in range(9):
        keys = [f"occ8.v1:{k:08b}" for k in rng.choice(256, 6, replace=False)]
        body = {"observations": keys, "q": rng.normal(size=(6, 4)).tolist(), "tags": {"task": str(task)}}
        assert client.post("/v1/domains/maze/q-functions", json=body).status_code == 201
    assert client.delete("/v1/domains/maze/contributions/6").status_code == 200
    monkeypatch.setattr(tables, "CHECKPOINT_COST_PER_KEY", 0)  # as if a checkpoint were cheap to decode
    cache, every = tables.TableCache(), 4
    cache.live(state.engine, "maze", every)
    reads = {}
    for as_of in (9, 10, 2, 5):
        ledger_filter = LedgerFilter(as_of=as_of)
        past = reads[as_of] = cache.figures(state.engine, "maze", ledger_filter, every)
        exact = tables.load(state.engine, "maze", ledger_filter, every)
        assert past.base is not None and past.base.startswith("checkpoint")
        assert past.tag == exact.tag and past.record.version == as_of
        assert past.table.merged().keys.tolist() == exact.table.merged().keys.tolist()
        assert np.array_equal(past.table.merged().counts, exact.table.merged().counts)
        assert cache.summary(past) == summaries.informativeness(
            exact.table.merged(), exact.record.pseudocount
        )
    # 9 and 10 are moved from the one checkpoint at 8, decoded once; 2 from the empty table.
    assert [reads[v].base.rsplit(" ", 1)[1] for v in (9, 10, 2, 5)] == ["8", "8", "0", "4"]  # type: ignore[union-attr]
    page = client.get("/ui/domains/maze/observations?key=occ8.v1:01100010&as_of=9").text
    assert "occ8.v1:01100010" in page
    before, after = reads[9], reads[10]
    assert tables.differing_keys(before, after) is not None  # both moved from checkpoint 8
    fast = cache.diff(before, after)
    pseudocount = before.record.pseudocount
    whole = summaries.diff(before.table.merged(), pseudocount, after.table.merged(), pseudocount, 12)
    assert fast == whole
    # The keeper diffs the newest far past read against the live one before a page asks.
    cache.build_ahead(state.engine, every)
    live = cache.live(state.engine, "maze", every)
    monkeypatch.setattr(summaries, "diff_of_tables", lambda *args: pytest.fail("computed again"))
    assert cache.diff(reads[5], live)[0] > 0


def test_a_decaying_domain_shows_its_half_life_and_the_apis_decayed_prior(client: TestClient) -> None:
    _fill(client)
    body = {"name": "drift", "actions": ACTIONS, "encoder": "occ8.v1", "half_life": 2.0}
    assert client.post("/v1/domains", json=body).status_code == 201
    for task in range(4):
        q = [[1, 0, 0, 0], [0, task, 1, 0], [0, 0, 0, 1]]
        body = {"observations": KEYS, "q": q, "tags": {"task": str(task)}}
        assert client.post("/v1/domains/drift/q-functions", json=body).status_code == 201
    assert '<dd data-field="half_life">2 versions' in client.get("/ui/domains/drift").text
    assert '<dd data-field="half_life">none' in client.get("/ui/domains/maze").text
    for query in ({}, {"half_life": "0.5"}, {"half_life": "inf"}, {"half_life": "1", "as_of": "3"}):
        page = client.get("/ui/domains/drift/observations", params={"key": KEYS[1], **query})
        assert page.status_code == 200, page.text[:300]
        api = client.get("/v1/domains/drift/priors", params={"obs": KEYS[1], "mode": "mean", **query}).json()
        means = [float(m) for m in re.findall(r'data-mean="([^"]+)"', page.text)]
        assert means == pytest.approx(api["priors"][0], rel=0, abs=1e-12)
        effective = re.search(r'data-effective="([^"]+)"', page.text)
        if api.get("half_life") is None:
            assert effective is None and 'data-half-life="none"' in page.text
        else:
            assert float(effective.group(1)) == pytest.approx(api["effective_counts"][0], rel=1e-12)  # type: ignore[union-attr]
            assert f'data-half-life="{api["half_life"]!r}"' in page.text
    bad = client.get("/ui/domains/drift/observations", params={"key": KEYS[1], "half_life": "-1"})
    assert bad.status_code == 422 and "half_life" in bad.text


def test_a_big_domains_first_view_loads_in_the_background_and_the_page_reloads_until_it_is_ready(
    client: TestClient, monkeypatch
) -> None:
    """An unviewed domain whose load takes long answers at once with a page that reloads
    itself (no script: a meta refresh) until the load, run in the background, is over; then
    the page is the usual one, and an error in it is the usual error page."""
    _fill(client)
    monkeypatch.setattr(tables, "BIG_LOAD_ROWS", 1)  # every domain is big
    release = threading.Event()
    load = tables.load
    monkeypatch.setattr(tables, "load", lambda *args: release.wait(10) and load(*args))
    assert client.get("/ui/domains/maze?as_of=99").status_code == 422  # a bad URL fails at once
    path = "/ui/domains/maze/diff?from=1"
    first = client.get(path)
    assert first.status_code == 202 and '<meta http-equiv="refresh" content="1">' in first.text
    assert "<script" not in first.text and client.get(path).status_code == 202  # still loading
    release.set()
    deadline = time.monotonic() + 10
    while (answer := client.get(path)).status_code == 202 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert answer.status_code == 200 and 'data-moved="' in answer.text
    release.clear()  # a load would wait again: the kept table answers
    assert client.get("/ui/domains/maze?as_of=2").status_code == 200
    # A past read of a kept domain that takes long answers "loading" too; the live page not.
    moved = tables.TableCache._moved
    monkeypatch.setattr(tables.TableCache, "_moved", lambda *args: release.wait(10) and moved(*args))
    monkeypatch.setattr(ui_routes, "SLOW_VIEW_WAIT", 0.1)
    past = client.get("/ui/domains/maze?as_of=3")
    assert past.status_code == 202 and "replaying this domain's history" in past.text
    assert client.get("/ui/domains/maze").status_code == 200
    release.set()
    deadline = time.monotonic() + 10
    while (
        answer := client.get("/ui/domains/maze?as_of=3")
    ).status_code == 202 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert answer.status_code == 200 and 'data-version="3"' in answer.text


def test_the_top_lists_are_the_first_rows_of_a_full_sort() -> None:
    rng = np.random.default_rng(3)
    for n, k in [(5, 10), (1000, 10), (1000, 1)]:
        primary = rng.integers(0, 4, n).astype(float)  # many ties, as equal counts give
        secondary = rng.integers(0, 3, n).astype(float)
        chosen = summaries.smallest(primary, secondary, k)
        assert chosen.tolist() == np.lexsort((secondary, primary))[:k].tolist()  # ties by row too


def test_a_bad_url_gets_the_error_page_with_the_apis_status(client: TestClient) -> None:
    _fill(client)
    long_key = "k" * 600
    pairs = [
        ("/ui/domains/maze/observations?key=a%00b", "/v1/domains/maze/priors?obs=a%00b"),
        (f"/ui/domains/maze/observations?key={long_key}", f"/v1/domains/maze/priors?obs={long_key}"),
        (
            "/ui/domains/maze?as_of=99999999999999999999",
            "/v1/domains/maze/snapshot?as_of=99999999999999999999",
        ),
        ("/ui/domains/maze/diff?only_tag=x", "/v1/domains/maze/snapshot?only_tag=x"),
        ("/ui/domains/nope/map", "/v1/domains/nope"),
    ]
    for page, api in pairs:
        expected = client.get(api).status_code
        response = client.get(page)
        assert 400 <= expected < 500 and response.status_code == expected, (page, response.text[:300])
        assert f'data-status="{expected}"' in response.text
    assert client.get("/ui/domains/maze/map?world=nowhere").status_code == 422
    assert client.get("/ui/no-such-page").status_code == 404
    later = client.get("/ui/domains/maze/diff?from=500")  # named as the API names a later as_of
    assert later.status_code == 422 and "from 500 is beyond the domain&#39;s current version" in later.text
