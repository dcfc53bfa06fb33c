"""The dashboard's tag index, moved forward by the contributions added since it was read,
keeps what `LedgerFilter.keeps` keeps of the ledger's own tags, after writes and retractions,
at every version."""

import numpy as np
from fastapi.testclient import TestClient

from priorstore.reads.ledger_filters import LedgerFilter
from priorstore.store import domains, ledger
from priorstore.store.db import read_transaction
from priorstore.ui.tag_index import TagIndex

FILTERS = [
    LedgerFilter(exclude_tags=(("task", "1"),)),
    LedgerFilter(exclude_tags=(("task", "1"), ("lab", "b"))),
    LedgerFilter(only_tags=(("task", "2"),)),
    LedgerFilter(only_tags=(("task", "2"), ("lab", "a"))),
    LedgerFilter(only_tags=(("task", "2"), ("task", "3"))),
    LedgerFilter(exclude=frozenset({2, 5}), exclude_tags=(("lab", "a"),)),
]


def test_the_moved_tag_index_keeps_what_the_ledgers_tags_keep(client: TestClient) -> None:
    rng = np.random.default_rng(0)
    body = {"name": "d", "actions": ["a", "b"]}
    assert client.post("/v1/domains", json=body).status_code == 201
    engine = client.app.state.engine  # type: ignore[attr-defined]
    index = TagIndex.empty()
    n = 0
    for _ in range(6):
        for _ in range(5):
            tags = {"task": str(rng.integers(4))} | (
                {"lab": "ab"[rng.integers(2)]} if rng.random() < 0.6 else {}
            )
            body = {"observations": ["o"], "q": [[1.0, 0.0]], "tags": tags}
            assert client.post("/v1/domains/d/q-functions", json=body).status_code == 201
            n += 1
        gone = int(rng.integers(1, n + 1))
        assert client.delete(f"/v1/domains/d/contributions/{gone}").status_code in (200, 409)
        record = domains.load(engine, "d")
        with read_transaction(engine) as conn:
            index = index.moved(conn, record.id)
            for version in range(record.version + 1):
                live = ledger.live_tags(conn, record.id, version)
                ids = np.array([i for i, _ in live], dtype=np.int64)
                for ledger_filter in FILTERS:
                    expected = [ledger_filter.keeps(i, tags) for i, tags in live]
                    assert index.keeps(ledger_filter, ids).tolist() == expected
