"""HTTP clients of the prior store: `PriorClient` and its `AsyncPriorClient` twin.

Both build every request in `BaseClient` and differ only in how they send it. Every write
carries one Idempotency-Key reused across its retries, so a retried write counts once.
A large submission is split into chunks of at most `chunk_rows` rows (or whole trajectories):
each chunk is its own contribution in the ledger, with its own key, and the method returns
them all. If a chunk fails after others were applied, `PartialSubmissionError.applied` lists
those, so they can be retracted or the rest resubmitted.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Iterable, Iterator, Mapping, Sequence
from functools import partial
from types import TracebackType
from typing import Any, Literal, TypeVar

import httpx
import numpy as np

from ._base import DEFAULT_CHUNK_ROWS, Backoff, BaseClient, Call, check_same_domain
from .errors import (
    ConflictError,
    NotFoundError,
    PartialSubmissionError,
    PermissionDeniedError,
    PriorStoreError,
)
from .types import (
    ApiKey,
    Contribution,
    ContributionPage,
    Domain,
    DomainPage,
    Format,
    ImportResult,
    LedgerFilter,
    PriorMode,
    Priors,
    Snapshot,
    Step,
    StoreInfo,
    TagTerms,
    TiePolicy,
    TrajectoryMode,
)
from .wire import merge_priors

__all__ = [
    "ApiKey",
    "AsyncPriorClient",
    "Contribution",
    "ContributionPage",
    "Domain",
    "DomainPage",
    "ImportResult",
    "LedgerFilter",
    "PriorClient",
    "Priors",
    "Snapshot",
    "StoreInfo",
    "TagTerms",
    "ensure_domain",
]
Role = Literal["reader", "writer", "admin"]

T = TypeVar("T")


class PriorClient(BaseClient[httpx.Client]):
    """A blocking client; reuse one per process (it pools connections).

    `base_url` and `api_key` default to PRIORSTORE_URL and PRIORSTORE_API_KEY (then to an
    injected client's base URL, then http://127.0.0.1:8000); `api_key=""` sends no key.

    `http_client` may be any `httpx.Client`, a FastAPI `TestClient` included; an injected
    client keeps its own timeout and is the caller's to close. `sleep` is how the client
    waits between retries.
    """

    def __init__(
        self,
        *,
        base_url: str | None = None,
        api_key: str | None = None,
        timeout: float = 30.0,
        max_retries: int = 3,
        http_client: httpx.Client | None = None,
        chunk_rows: int = DEFAULT_CHUNK_ROWS,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        new_http = partial(httpx.Client, timeout=timeout)
        super().__init__(base_url, api_key, max_retries, chunk_rows, http_client, new_http)
        self._sleep = sleep

    def close(self) -> None:
        if self._owns_http:
            self._http.close()

    def __enter__(self) -> PriorClient:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _send(self, call: Call[T]) -> T:
        attempt = 0
        while True:
            answer: httpx.Response | httpx.TransportError
            try:
                answer = self._http.request(**self._request_args(call))
            except httpx.TransportError as exc:
                answer = exc
            outcome = self._outcome(call, attempt, answer)
            if not isinstance(outcome, Backoff):
                return outcome
            self._sleep(outcome.seconds)
            attempt += 1

    def _send_chunks(self, n_chunks: int, calls: Iterator[Call[Contribution]]) -> list[Contribution]:
        applied: list[Contribution] = []
        for call in calls:
            try:
                applied.append(self._send(call))
            except PriorStoreError as exc:
                if not applied:
                    raise
                raise PartialSubmissionError(exc, applied, n_chunks) from exc
        return applied

    def create_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None = None,
        tie_policy: TiePolicy = "split",
        description: str = "",
        *,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
    ) -> Domain:
        """``encoder``: the name of the encoder the observation keys come from. Give
        ``pseudocount`` (alpha0 per action) or ``pseudocount_total`` (spread over the
        actions; neither: the store's default, a total of 1): see `actionpriors.priors`."""
        return self._send(
            self._create_domain(
                name, actions, pseudocount, tie_policy, description, encoder, pseudocount_total
            )
        )

    def ensure_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None = None,
        tie_policy: TiePolicy = "split",
        description: str = "",
        *,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
    ) -> Domain:
        """Create the domain, or return the existing one when its actions (and the encoder and
        pseudocount, if given) match, so a script can run twice; a mismatch raises DomainMismatchError
        (a ConflictError). A key that may not create domains (a writer's, a reader's) gets
        the existing one too; the 403 stands only when there is none."""
        call = self._create_domain(
            name, actions, pseudocount, tie_policy, description, encoder, pseudocount_total
        )
        try:
            return self._send(call)
        except ConflictError:
            return check_same_domain(self.get_domain(name), actions, encoder, pseudocount, pseudocount_total)
        except PermissionDeniedError as denied:
            try:
                existing = self.get_domain(name)
            except NotFoundError:
                raise denied from None
            return check_same_domain(existing, actions, encoder, pseudocount, pseudocount_total)

    def list_domains(self, *, page_size: int = 1000) -> list[Domain]:
        """Every domain by name, fetched a page at a time."""
        return list(self.iter_domains(page_size=page_size))

    def iter_domains(self, *, page_size: int = 1000) -> Iterator[Domain]:
        after = None
        while True:
            page = self._send(self._list_domains(after, page_size))
            yield from page.domains
            if page.next_after is None:
                return
            after = page.next_after

    def get_domain(self, name: str) -> Domain:
        return self._send(self._get_domain(name))

    def delete_domain(self, name: str) -> None:
        """Delete a domain with its counts and ledger (the server may require an admin key)."""
        self._send(self._delete_domain(name))

    def submit_q_function(
        self,
        domain: str,
        q: np.ndarray,
        observations: Sequence[str] | np.ndarray,
        *,
        weight: float = 1.0,
        label: str = "",
        format: Format = "npz",
        tags: Mapping[str, str] | None = None,
    ) -> list[Contribution]:
        """Count each row's argmax action for its observation; one contribution per chunk,
        each carrying `tags` (a small string map: task id, encoder, run id...)."""
        calls = self._q_function_calls(domain, q, observations, weight, label, format, tags)
        return self._send_chunks(*calls)

    def submit_trajectories(
        self,
        domain: str,
        trajectories: Sequence[Sequence[Step]],
        *,
        mode: TrajectoryMode = "presence",
        weight: float = 1.0,
        label: str = "",
        tags: Mapping[str, str] | None = None,
    ) -> list[Contribution]:
        """Count (observation key, action) steps; chunks hold whole trajectories, one
        contribution each."""
        return self._send_chunks(*self._trajectory_calls(domain, trajectories, mode, weight, label, tags))

    def list_contributions(
        self, domain: str, after: int | None = None, limit: int = 100, *, tags: TagTerms | None = None
    ) -> ContributionPage:
        """A page of the ledger; with `tags`, only contributions carrying every one of them."""
        return self._send(self._list_contributions(domain, after, limit, tags))

    def iter_contributions(
        self, domain: str, *, page_size: int = 1000, tags: TagTerms | None = None
    ) -> Iterator[Contribution]:
        """Every contribution in ledger order, fetched a page at a time."""
        after = None
        while True:
            page = self.list_contributions(domain, after=after, limit=page_size, tags=tags)
            yield from page.contributions
            if page.next_after is None:
                return
            after = page.next_after

    def retract(self, domain: str, contribution_id: int) -> Contribution:
        """Withdraw a contribution exactly; retracting it again raises ConflictError."""
        return self._send(self._retract(domain, contribution_id))

    def priors(
        self,
        domain: str,
        observations: Sequence[str],
        mode: PriorMode = "mean",
        seed: int | None = None,
        *,
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
    ) -> Priors:
        """Priors for these observation keys; `as_of` and the exclusions pick part of the ledger (see
        `LedgerFilter`), and `Priors.excluded` names what was left out."""
        history = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        calls = self._priors_calls(domain, observations, mode, seed, history)
        return merge_priors([self._send(c) for c in calls])

    def snapshot(
        self,
        domain: str,
        etag: str | None = None,
        *,
        format: Format = "npz",
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
    ) -> Snapshot | None:
        """Every known observation's alpha, or None when `etag` is still current (a 304);
        `as_of` and the exclusions pick part of the ledger, as in `priors`."""
        history = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        return self._send(self._snapshot(domain, etag, format, history))

    def health(self) -> dict[str, Any]:
        return self._send(self._health("/healthz"))

    def ready(self) -> dict[str, Any]:
        """Raises ServiceUnavailableError (503) when the database is unreachable or not migrated."""
        return self._send(self._health("/readyz"))

    def info(self) -> StoreInfo:
        """The store's database, schema revision, auth state and workers."""
        return self._send(self._info())

    def metrics(self) -> str:
        """The Prometheus text of /metrics."""
        return self._send(self._metrics())

    def export_domain(self, name: str) -> dict[str, Any]:
        """A domain's whole ledger as a JSON document, for `import_domain` on another store."""
        return self._send(self._export_domain(name))

    def import_domain(self, document: Mapping[str, Any] | bytes) -> ImportResult:
        """Merge an export; contributions the store already has are not counted again (admin)."""
        return self._send(self._import_document(document))

    def create_key(self, role: Role, *, domain: str | None = None, label: str = "") -> ApiKey:
        """A new API key; `.key` is the secret, shown in this answer only (admin)."""
        return self._send(self._create_key(role, domain, label))

    def list_keys(self) -> list[ApiKey]:
        return self._send(self._list_keys())

    def revoke_key(self, prefix: str) -> ApiKey:
        return self._send(self._revoke_key(prefix))


class AsyncPriorClient(BaseClient[httpx.AsyncClient]):
    """The asyncio twin of `PriorClient`, with the same methods awaited."""

    def __init__(
        self,
        *,
        base_url: str | None = None,
        api_key: str | None = None,
        timeout: float = 30.0,
        max_retries: int = 3,
        http_client: httpx.AsyncClient | None = None,
        chunk_rows: int = DEFAULT_CHUNK_ROWS,
        sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
    ) -> None:
        new_http = partial(httpx.AsyncClient, timeout=timeout)
        super().__init__(base_url, api_key, max_retries, chunk_rows, http_client, new_http)
        self._sleep = sleep

    async def close(self) -> None:
        if self._owns_http:
            await self._http.aclose()

    async def __aenter__(self) -> AsyncPriorClient:
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def _send(self, call: Call[T]) -> T:
        attempt = 0
        while True:
            answer: httpx.Response | httpx.TransportError
            try:
                answer = await self._http.request(**self._request_args(call))
            except httpx.TransportError as exc:
                answer = exc
            outcome = self._outcome(call, attempt, answer)
            if not isinstance(outcome, Backoff):
                return outcome
            await self._sleep(outcome.seconds)
            attempt += 1

    async def _send_chunks(self, n_chunks: int, calls: Iterator[Call[Contribution]]) -> list[Contribution]:
        applied: list[Contribution] = []
        for call in calls:
            try:
                applied.append(await self._send(call))
            except PriorStoreError as exc:
                if not applied:
                    raise
                raise PartialSubmissionError(exc, applied, n_chunks) from exc
        return applied

    async def create_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None = None,
        tie_policy: TiePolicy = "split",
        description: str = "",
        *,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
    ) -> Domain:
        return await self._send(
            self._create_domain(
                name, actions, pseudocount, tie_policy, description, encoder, pseudocount_total
            )
        )

    async def ensure_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None = None,
        tie_policy: TiePolicy = "split",
        description: str = "",
        *,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
    ) -> Domain:
        call = self._create_domain(
            name, actions, pseudocount, tie_policy, description, encoder, pseudocount_total
        )
        try:
            return await self._send(call)
        except ConflictError:
            return check_same_domain(
                await self.get_domain(name), actions, encoder, pseudocount, pseudocount_total
            )
        except PermissionDeniedError as denied:
            try:
                existing = await self.get_domain(name)
            except NotFoundError:
                raise denied from None
            return check_same_domain(existing, actions, encoder, pseudocount, pseudocount_total)

    async def list_domains(self, *, page_size: int = 1000) -> list[Domain]:
        return [domain async for domain in self.iter_domains(page_size=page_size)]

    async def iter_domains(self, *, page_size: int = 1000) -> AsyncIterator[Domain]:
        after = None
        while True:
            page = await self._send(self._list_domains(after, page_size))
            for domain in page.domains:
                yield domain
            if page.next_after is None:
                return
            after = page.next_after

    async def get_domain(self, name: str) -> Domain:
        return await self._send(self._get_domain(name))

    async def delete_domain(self, name: str) -> None:
        await self._send(self._delete_domain(name))

    async def submit_q_function(
        self,
        domain: str,
        q: np.ndarray,
        observations: Sequence[str] | np.ndarray,
        *,
        weight: float = 1.0,
        label: str = "",
        format: Format = "npz",
        tags: Mapping[str, str] | None = None,
    ) -> list[Contribution]:
        calls = self._q_function_calls(domain, q, observations, weight, label, format, tags)
        return await self._send_chunks(*calls)

    async def submit_trajectories(
        self,
        domain: str,
        trajectories: Sequence[Sequence[Step]],
        *,
        mode: TrajectoryMode = "presence",
        weight: float = 1.0,
        label: str = "",
        tags: Mapping[str, str] | None = None,
    ) -> list[Contribution]:
        calls = self._trajectory_calls(domain, trajectories, mode, weight, label, tags)
        return await self._send_chunks(*calls)

    async def list_contributions(
        self, domain: str, after: int | None = None, limit: int = 100, *, tags: TagTerms | None = None
    ) -> ContributionPage:
        return await self._send(self._list_contributions(domain, after, limit, tags))

    async def iter_contributions(
        self, domain: str, *, page_size: int = 1000, tags: TagTerms | None = None
    ) -> AsyncIterator[Contribution]:
        after = None
        while True:
            page = await self.list_contributions(domain, after=after, limit=page_size, tags=tags)
            for contribution in page.contributions:
                yield contribution
            if page.next_after is None:
                return
            after = page.next_after

    async def retract(self, domain: str, contribution_id: int) -> Contribution:
        return await self._send(self._retract(domain, contribution_id))

    async def priors(
        self,
        domain: str,
        observations: Sequence[str],
        mode: PriorMode = "mean",
        seed: int | None = None,
        *,
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
    ) -> Priors:
        history = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        calls = self._priors_calls(domain, observations, mode, seed, history)
        return merge_priors([await self._send(c) for c in calls])

    async def snapshot(
        self,
        domain: str,
        etag: str | None = None,
        *,
        format: Format = "npz",
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
    ) -> Snapshot | None:
        history = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        return await self._send(self._snapshot(domain, etag, format, history))

    async def health(self) -> dict[str, Any]:
        return await self._send(self._health("/healthz"))

    async def ready(self) -> dict[str, Any]:
        return await self._send(self._health("/readyz"))

    async def info(self) -> StoreInfo:
        return await self._send(self._info())

    async def metrics(self) -> str:
        return await self._send(self._metrics())

    async def export_domain(self, name: str) -> dict[str, Any]:
        return await self._send(self._export_domain(name))

    async def import_domain(self, document: Mapping[str, Any] | bytes) -> ImportResult:
        return await self._send(self._import_document(document))

    async def create_key(self, role: Role, *, domain: str | None = None, label: str = "") -> ApiKey:
        return await self._send(self._create_key(role, domain, label))

    async def list_keys(self) -> list[ApiKey]:
        return await self._send(self._list_keys())

    async def revoke_key(self, prefix: str) -> ApiKey:
        return await self._send(self._revoke_key(prefix))


def ensure_domain(
    client: PriorClient,
    name: str,
    actions: Iterable[str],
    *,
    pseudocount: float | Sequence[float] | None = None,
    description: str = "",
    encoder: str | None = None,
    pseudocount_total: float | None = None,
) -> Domain:
    """`client.ensure_domain` as a function, the form the lifelong loop and experiments call."""
    return client.ensure_domain(
        name,
        list(actions),
        pseudocount=pseudocount,
        description=description,
        encoder=encoder,
        pseudocount_total=pseudocount_total,
    )
