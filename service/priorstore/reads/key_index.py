"""The key index of a domain without a half-life, made when a decayed look-up first asks.

A decayed look-up of a few keys decodes only the deltas that touched them when the domain
records, per key, which contributions touched it (`decay_keys`); a domain with a half-life
always does. One without pays nothing for it until a look-up asks for a half-life: from
then on its writes record their keys (as a decaying domain's do, costing its writes the
same), and that look-up and the next fill in the older contributions, newest first, each
for about as long as its replay took: none pays more than twice what it would have, and a
long ledger is indexed in as few slow look-ups as a short one. Until the index is complete
a look-up replays the whole ledger; the answers are the same either way.
"""

import logging
import time

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError

from ..errors import NotFound, PriorStoreError
from ..store import decay_keys, domains, ledger
from ..store.db import write_transaction
from ..store.delta import Delta
from .keyed_locks import KeyedLocks

#: Contributions one transaction indexes, and their cells at most (one contribution at
#: least): 250 of 100 keys each held SQLite's writer lock for about 50 ms.
BATCH = 250
BATCH_CELLS = 50_000
#: Batches one look-up indexes at most, however slow its replay was.
MOST_BATCHES = 400

_FILLING = KeyedLocks()
log = logging.getLogger(__name__)


def fill_if_possible(engine: Engine, domain_name: str, seconds: float) -> None:
    """`fill`, after a look-up's answer: a failure (the primary down, SQLite's writer lock
    busy past its timeout) is logged and left for the next look-up, never the answer's."""
    try:
        fill(engine, domain_name, seconds)
    except (SQLAlchemyError, PriorStoreError):
        log.warning(
            "indexing the keys of domain %r failed; a later look-up tries again", domain_name, exc_info=True
        )


def fill(engine: Engine, domain_name: str, seconds: float) -> bool:
    """Start recording the domain's keys if its writes do not yet, and index batches of its
    older contributions for about `seconds` (a look-up's replay time: it pays at most twice
    what it would have, and a long ledger takes as few slow look-ups as a short one), one at
    least; True when its index is complete. Each batch is one write transaction under the
    domain's row lock, which the domain's writers take too, so a contribution is indexed by
    its writer or by a batch, never by both or neither."""
    started = time.perf_counter()
    with _FILLING.held((id(engine), domain_name)):  # concurrent look-ups fill it once
        for _ in range(MOST_BATCHES):
            with write_transaction(engine) as conn:
                try:
                    record = domains.find(conn, domain_name)
                except NotFound:
                    return False  # deleted since the look-up read it
                if not domains.hold_if_same(conn, record.id, record.epoch):
                    return False  # an import is filling its ledger in: later
                pending = domains.keys_pending(conn, record.id)
                if pending == 0:
                    return True
                if pending is None:  # writes from now on record their own keys
                    pending = ledger.last_id(conn, record.id)
                if pending:
                    older = ledger.stored_deltas_down_from(conn, record.id, pending, BATCH, BATCH_CELLS)
                    decay_keys.add(conn, record.id, [(i, Delta.from_bytes(blob).keys) for i, blob in older])
                    pending = older[-1][0] - 1 if older else 0  # below this batch; none left: done
                domains.set_keys_pending(conn, record.id, pending)
            if pending == 0:
                return True
            if time.perf_counter() - started >= seconds:
                return False
    return False
