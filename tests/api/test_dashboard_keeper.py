"""The dashboard's keeper loads domains nobody opened (preload), keeps a watched domain moving
at every round, and moves one nobody watches at most every `UNWATCHED_SECONDS`, so a stream
of writes to it does not keep the keeper busy for pages nobody opens; what it computes ahead
waits for a pause between pages."""

from fastapi.testclient import TestClient

from priorstore.reads.ledger_filters import LedgerFilter
from priorstore.store import domains
from priorstore.ui import keeper as keeper_module
from priorstore.ui import summaries, tables
from priorstore.ui.keeper import Keeper
from priorstore.ui.tables import TableCache

ACTIONS = ["N", "S", "E", "W"]


def write(http: TestClient, seed: int) -> domains.DomainRecord:
    body = {"observations": [f"k{seed}", "k"], "q": [[1, 0, 0, 0], [0, 1, 0, 0]]}
    assert http.post("/v1/domains/maze/q-functions", json=body).status_code == 201
    return domains.load(http.app.state.engine, "maze")


def test_an_unwatched_domain_rests_between_moves_and_a_watched_one_never_does(client, monkeypatch):
    assert client.post("/v1/domains", json={"name": "maze", "actions": ACTIONS}).status_code == 201
    engine = client.app.state.engine
    cache = TableCache()
    keeper = Keeper(engine, cache, every=1000, preload=True)
    first = write(client, 0)
    keeper.tick()
    assert cache.kept_live(first) is not None  # loaded though no page asked
    second = write(client, 1)
    keeper.tick()
    assert cache.kept_live(second) is None  # nobody watches it: it rests
    monkeypatch.setattr(keeper_module, "UNWATCHED_SECONDS", 0.0)
    keeper.tick()
    assert cache.kept_live(second) is not None
    monkeypatch.setattr(keeper_module, "UNWATCHED_SECONDS", 3600.0)
    cache.read(engine, "maze", LedgerFilter(), 1000)  # a page asks: now it is watched
    third = write(client, 2)
    keeper.tick()
    assert cache.kept_live(third) is not None


def test_a_diff_is_computed_ahead_only_between_pages(client, monkeypatch):
    """The keeper's diff of a far past read against the live one waits while a page is drawn
    and for QUIET_SECONDS after: computed beside a page, it took that page's CPU."""
    assert client.post("/v1/domains", json={"name": "maze", "actions": ACTIONS}).status_code == 201
    for seed in range(9):
        write(client, seed)
    engine, every = client.app.state.engine, 4
    monkeypatch.setattr(tables, "CHECKPOINT_COST_PER_KEY", 0)  # version 2 is read from its checkpoint
    cache = TableCache()
    cache.live(engine, "maze", every)
    cache.figures(engine, "maze", LedgerFilter(as_of=2), every)
    diffs = []
    whole = summaries.diff_of_tables
    monkeypatch.setattr(summaries, "diff_of_tables", lambda *args: diffs.append(args) or whole(*args))
    with cache.drawing():
        cache.build_ahead(engine, every)
    assert not diffs  # a page was being drawn
    monkeypatch.setattr(tables, "QUIET_SECONDS", 60.0)  # "just now", however slow the machine
    cache.build_ahead(engine, every)
    assert not diffs  # one was drawn just now
    monkeypatch.setattr(tables, "QUIET_SECONDS", 0.0)
    cache.build_ahead(engine, every)
    assert len(diffs) == 1
