"""`RemotePrior`: the store's priors in a learner's inner loop without a request per step.

It keeps a `TablePrior` built from the domain's snapshot and revalidates it with the
snapshot's ETag: an unchanged domain answers 304 with no body, so refreshing often is cheap.
Pinned to a version (`as_of`), it never changes and never asks again.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from actionpriors.client import PriorClient
from actionpriors.client.types import DomainFeatures, LedgerFilter, Snapshot, TagTerms
from actionpriors.errors import DomainMismatchError, PriorStoreError
from actionpriors.priors import Coverage, TablePrior, Uniforms

logger = logging.getLogger(__name__)


class RemotePrior:
    """An `ActionPrior` over a local copy of a domain's snapshot, downloaded at construction.

    With `refresh_every` set, a `probs`/`sample` call at least that many seconds after the
    last check revalidates first; the per-call cost is one `time.monotonic()`. A failed
    automatic refresh keeps the current table (the learner goes on) and is kept in
    `last_error`; an explicit `refresh()` raises instead. Unseen observation keys get alpha0.

    `as_of`, `exclude`, `exclude_tags` and `only_tags` pick part of the ledger, as in
    `PriorClient.snapshot`. With `as_of` the prior is pinned: it is downloaded once and a
    refresh makes no request, since the counts as of a version never change. `half_life` (in
    versions) decays the counts, overriding the domain's own (`math.inf`: no decay); the one
    used is `half_life_used`. `pinned()`
    says which version is served, which is what a result should record to be rerun.

    `encoder` and `actions` are the domain's (a learner checks them), and `coverage()`
    counts look-ups across refreshes. A domain deleted and made again with other actions or
    another encoder is refused (`DomainMismatchError`): the learner was built for the first.

    `backoff=True` (a domain with structured keys) reads a key against the keys that agree
    with it on its most important features (`min_counts`, `strength`), as
    `TablePrior(backoff=True)` does, in the order it chooses from the snapshot's counts
    (`features.backoff_order`) and with the blending strengths it fits to them. The layout
    comes from the store's `PriorClient.features` as of the snapshot's version (one more
    request per new snapshot); `features` keeps that answer, its ranking included, and
    `coverage().backoff` counts the backed-off look-ups.
    """

    def __init__(
        self,
        client: PriorClient,
        domain: str,
        *,
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
        half_life: float | None = None,
        refresh_every: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        backoff: bool = False,
        min_counts: float = 1.0,
        strength: float | None = None,
    ) -> None:
        if refresh_every is not None and not refresh_every > 0:
            raise ValueError("refresh_every must be > 0 seconds, or None")
        self.domain = domain
        self.ledger_filter = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        self.half_life = half_life
        #: The half-life the served counts decayed by (None: undecayed).
        self.half_life_used: float | None = None
        #: The contributions the server left out (None without exclusions).
        self.excluded: list[int] | None = None
        self.refresh_every = refresh_every
        self.backoff = backoff
        self.min_counts = min_counts
        self.strength = strength
        #: With back-off: the store's features answer (the layout, and its own ranking).
        self.features: DomainFeatures | None = None
        #: Snapshot requests made, 304s included: what a test bounds.
        self.requests = 0
        self.last_error: PriorStoreError | None = None
        self._client = client
        self._clock = clock
        self._etag: str | None = None
        self._due = math.inf
        self.refresh()
        #: Fixed by the domain, so known once its first snapshot is in.
        self.n_actions = self._table.n_actions

    @property
    def table(self) -> TablePrior:
        return self._table

    def table_view(self) -> TablePrior | None:
        """The table, when nothing refreshes it between calls (`TableBacked`)."""
        return self._table if self.refresh_every is None else None

    @property
    def version(self) -> int:
        """The domain version of the counts in use (the table's, kept nowhere else)."""
        version = self._table.version
        assert version is not None  # a table built from a snapshot has one
        return version

    def pinned(self) -> int:
        """The version served: pass it as `as_of` to get exactly this prior again."""
        return self.version

    def refresh(self) -> bool:
        """Revalidate against the store; True when newer counts were downloaded. A prior
        pinned with `as_of` is immutable, so it returns False without a request."""
        if self.ledger_filter.as_of is not None and self._etag is not None:
            self._due = math.inf
            return False
        self.requests += 1
        ledger_filter = self.ledger_filter
        try:
            snapshot = self._client.snapshot(
                self.domain,
                etag=self._etag,
                as_of=ledger_filter.as_of,
                exclude=ledger_filter.exclude,
                exclude_tags=ledger_filter.exclude_tags,
                only_tags=ledger_filter.only_tags,
                half_life=self.half_life,
            )
        finally:
            if self.refresh_every is not None:
                self._due = self._clock() + self.refresh_every
        if snapshot is None:
            return False
        table = self._table_of(snapshot)
        previous: TablePrior | None = getattr(self, "_table", None)
        if previous is not None:
            _check_same_domain(self.domain, previous, table)
            # coverage counts across refreshes
            table.hits, table.misses, table.backoff_hits = (
                previous.hits,
                previous.misses,
                previous.backoff_hits,
            )
            table.backoff_levels = previous.backoff_levels
        self._table = table
        if self.refresh_every is None:
            # Nothing to check per call: the learner's calls go straight to the table (one
            # Python frame fewer per exploration step).
            self.probs = table.probs  # type: ignore[method-assign]
            self.sample = table.sample  # type: ignore[method-assign]
        self._etag = snapshot["etag"]
        self.excluded = snapshot.get("excluded")
        self.half_life_used = snapshot.get("half_life")
        self.last_error = None
        return True

    def _table_of(self, snapshot: Snapshot) -> TablePrior:
        if not self.backoff:
            return TablePrior.from_snapshot(snapshot)
        ledger_filter = self.ledger_filter
        features = self._client.features(
            self.domain,
            as_of=int(snapshot["version"]),  # the snapshot's counts, whatever landed since
            exclude=ledger_filter.exclude,
            exclude_tags=ledger_filter.exclude_tags,
            only_tags=ledger_filter.only_tags,
            half_life=self.half_life,
        )
        assert features is not None  # no ETag was sent
        self.features = features
        return TablePrior.from_snapshot(
            snapshot,
            backoff=True,
            features=features.layout,
            min_counts=self.min_counts,
            strength=self.strength,
        )

    @property
    def encoder(self) -> str | None:
        """The encoder the domain records for its observation keys (None if it records none)."""
        return self._table.encoder

    @property
    def actions(self) -> list[str] | None:
        return self._table.actions

    def coverage(self) -> Coverage:
        return self._table.coverage()

    def _refresh_quietly(self) -> None:
        try:
            self.refresh()
        except PriorStoreError as exc:
            self.last_error = exc
            logger.warning("keeping version %s of %r: refresh failed: %s", self.version, self.domain, exc)

    def probs(self, key: str) -> np.ndarray:
        if self.refresh_every is not None and self._clock() >= self._due:
            self._refresh_quietly()
        return self._table.probs(key)

    def sample(self, key: str, rng: Uniforms) -> int:
        if self.refresh_every is not None and self._clock() >= self._due:
            self._refresh_quietly()
        return self._table.sample(key, rng)


def _check_same_domain(domain: str, served: TablePrior, new: TablePrior) -> None:
    """A refresh may bring new counts, never other actions or another encoder."""
    if (new.actions, new.encoder) != (served.actions, served.encoder):
        raise DomainMismatchError(
            f"domain {domain!r} now has actions {new.actions} and encoder {new.encoder!r}, "
            f"not the {served.actions} and {served.encoder!r} this prior serves",
            status=409,
            type="domain_mismatch",
            details={"domain": domain, "actions": new.actions, "encoder": new.encoder},
        )
