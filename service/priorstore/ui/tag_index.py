"""Which contributions carry each tag, kept in memory per domain: what a filter keeps.

`ledger.live_tags` reads and parses the tags of every live contribution (a second for 1e5)
on each filtered read. A contribution's tags never change once it is in the ledger, and ids
only grow, so a domain's index is read once (the keeper does it in the background) and then
moved forward by the contributions added since. With the domain's timeline (which ids were
live at a version) it answers `LedgerFilter.keeps` for every contribution at once.
"""

from dataclasses import dataclass

import numpy as np
import orjson
from sqlalchemy import Connection, Text, cast, select

from ..reads.ledger_filters import LedgerFilter, Tag
from ..store.models import contributions_table


@dataclass(frozen=True)
class TagIndex:
    last_id: int  # the newest contribution it knows (0: none)
    by_tag: dict[Tag, np.ndarray]  # each (key, value) -> the ids carrying it, sorted

    @classmethod
    def empty(cls) -> "TagIndex":
        return cls(0, {})

    @property
    def nbytes(self) -> int:
        return sum(int(ids.nbytes) for ids in self.by_tag.values())

    def moved(self, conn: Connection, domain_id: int) -> "TagIndex":
        """This index with the contributions added since it was read."""
        c = contributions_table.c
        rows = conn.execute(
            select(c.id, cast(c.tags, Text))
            .where(c.domain_id == domain_id, c.id > self.last_id)
            .order_by(c.id)
        ).all()
        if not rows:
            return self
        added: dict[Tag, list[int]] = {}
        for contribution_id, text in rows:
            if text and text != "{}":
                for tag in orjson.loads(text).items():
                    added.setdefault(tag, []).append(contribution_id)
        by_tag = dict(self.by_tag)
        for tag, ids in added.items():
            new = np.array(ids, dtype=np.int64)
            by_tag[tag] = np.concatenate([by_tag[tag], new]) if tag in by_tag else new
        return TagIndex(int(rows[-1][0]), by_tag)

    def keeps(self, ledger_filter: LedgerFilter, ids: np.ndarray) -> np.ndarray:
        """`ledger_filter.keeps` of each of these contributions (sorted ids), as a mask."""
        kept = ~np.isin(ids, np.fromiter(ledger_filter.exclude, dtype=np.int64))
        for tag in set(ledger_filter.exclude_tags):
            kept &= ~np.isin(ids, self._carrying(tag))
        required = dict(ledger_filter.only_tags)
        if len(required) != len(set(ledger_filter.only_tags)):  # one key asked two values
            return np.zeros(ids.shape[0], dtype=bool)
        for tag in required.items():
            kept &= np.isin(ids, self._carrying(tag))
        return kept

    def _carrying(self, tag: Tag) -> np.ndarray:
        return self.by_tag.get(tag, np.array([], dtype=np.int64))
