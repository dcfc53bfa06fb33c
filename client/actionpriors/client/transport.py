"""What every resource of the SDK shares: configuration, the sans-IO `Call`, the retry policy,
and the two transports that send a `Call`, blocking (`SyncAPI`) and awaited (`AsyncAPI`).

The resource modules build their `Call`s without I/O, so their sync and async twins differ
only in which transport sends them. Every write carries one Idempotency-Key reused across its
retries, so a retried write counts once."""

from __future__ import annotations

import os
import random
import uuid
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from email.utils import parsedate_to_datetime
from typing import Any, Generic, TypeVar

import httpx

from actionpriors.client import wire
from actionpriors.client.types import Contribution
from actionpriors.client.wire import JSON_MEDIA_TYPE
from actionpriors.errors import APIConnectionError, APITimeoutError, PriorStoreError, error_for_status

DEFAULT_BASE_URL = "http://127.0.0.1:8000"
DEFAULT_CHUNK_ROWS = 250_000
#: 409 is not here: the server's conflicts (domain exists, already retracted) are final, and
#: SQLite lock waits are absorbed server-side by busy_timeout (a timeout there is a 500).
#: The 409 of a read whose min_version is beyond the domain's version on the primary.
VERSION_NOT_REACHED = "version_not_reached"
RETRY_STATUSES = frozenset({408, 429, 500, 502, 503, 504})
JSON_CONTENT = {"Content-Type": JSON_MEDIA_TYPE}  # for bodies that need no Idempotency-Key

T = TypeVar("T")
#: The transport a twin sends with: an `httpx.Client` or an `httpx.AsyncClient`.
HttpT = TypeVar("HttpT", httpx.Client, httpx.AsyncClient)


@dataclass(frozen=True)
class Call(Generic[T]):
    """One logical request: retries resend exactly these bytes and headers (and so the same
    Idempotency-Key), which is what lets the server count a retried write once."""

    method: str
    path: str
    parse: Callable[[httpx.Response], T]
    params: Mapping[str, Any] | None = None
    content: bytes | None = None
    headers: Mapping[str, str] = field(default_factory=dict)
    #: DELETE /domains has no idempotency key: a 404 on a retry means an earlier attempt won.
    missing_ok_on_retry: bool = False
    #: A prior or snapshot read of this domain: it asks for this client's writes to it
    #: (`min_version`), so a replica that has not replayed them leaves it to the primary.
    reads_domain: str | None = None


@dataclass(frozen=True)
class Backoff:
    """The answer to an attempt that will be retried: wait this long first."""

    seconds: float


@dataclass(frozen=True)
class RetryPolicy:
    """Exponential backoff with full jitter; the server's Retry-After wins when it is sane."""

    max_retries: int = 3
    base_delay: float = 0.5
    max_delay: float = 8.0
    max_retry_after: float = 60.0

    def delay(self, attempt: int, error: PriorStoreError, retry_after: str | None) -> float | None:
        """Seconds to wait before retry `attempt + 1`, or None to give up and raise."""
        retriable = isinstance(error, APIConnectionError) or error.status in RETRY_STATUSES
        if not retriable or attempt >= self.max_retries:
            return None
        asked = _retry_after_seconds(retry_after)
        if asked is not None:
            # A server asking for a longer pause than we would wait is better answered now.
            return asked if asked <= self.max_retry_after else None
        return random.random() * min(self.max_delay, self.base_delay * 2**attempt)


def _retry_after_seconds(value: str | None) -> float | None:
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        return max(0.0, (parsedate_to_datetime(value) - datetime.now().astimezone()).total_seconds())
    except (TypeError, ValueError):
        return None


def _clean_key(key: str | None) -> str | None:
    """The key as `priorstore keys create` printed it: a file's or a paste's surrounding
    whitespace (a trailing newline) dropped; a key no header can carry is refused here, without
    echoing the secret, rather than as a connection error that prints it."""
    if key is None:
        return None
    key = key.strip()
    if not key.isascii() or not key.isprintable() or " " in key:
        raise ValueError("the API key holds characters no key has (spaces, control or non-ASCII ones)")
    return key


def write_headers(content_type: str | None = JSON_MEDIA_TYPE) -> dict[str, str]:
    headers = {"Idempotency-Key": str(uuid.uuid4())}
    if content_type:
        headers["Content-Type"] = content_type
    return headers


class BaseClient(Generic[HttpT]):
    """Configuration, the HTTP client, and how an attempt's answer becomes a result or a retry.

    An injected ``http_client`` lends its base URL and is the caller's to close; without one
    the twin's ``new_http()`` makes the client's own."""

    def __init__(
        self,
        base_url: str | None,
        api_key: str | None,
        max_retries: int,
        chunk_rows: int,
        http_client: HttpT | None,
        new_http: Callable[[], HttpT],
    ) -> None:
        if max_retries < 0:
            raise ValueError("max_retries must be >= 0")
        if chunk_rows < 1:
            raise ValueError("chunk_rows must be >= 1")
        injected_base_url = str(http_client.base_url) if http_client is not None else ""
        self.base_url = (
            base_url or os.environ.get("PRIORSTORE_URL") or injected_base_url or DEFAULT_BASE_URL
        ).rstrip("/")
        self._owns_http = http_client is None
        self._http: HttpT = http_client if http_client is not None else new_http()
        self.api_key = _clean_key(api_key if api_key is not None else os.environ.get("PRIORSTORE_API_KEY"))
        self.retry = RetryPolicy(max_retries=max_retries)
        self.chunk_rows = chunk_rows
        self._headers = {"Accept": "application/json", "User-Agent": "actionpriors-client"}
        if self.api_key:
            self._headers["Authorization"] = f"Bearer {self.api_key}"
        #: Per domain, the newest version this client's writes answered: read-your-writes.
        self.written_versions: dict[str, int] = {}

    def _request_args(self, call: Call[Any]) -> dict[str, Any]:
        params = call.params
        written = self.written_versions.get(call.reads_domain) if call.reads_domain else None
        if written is not None:
            params = {**(params or {}), "min_version": written}
        return {
            "method": call.method,
            "url": self.base_url + call.path,
            "params": params,
            "content": call.content,
            "headers": {**self._headers, **call.headers},
        }

    def _remember_write(self, result: object) -> None:
        """A contribution's answer names the domain's version after it (or after its retraction)."""
        if isinstance(result, Contribution):
            version = result.retracted_version if result.retracted_version is not None else result.version
            self.written_versions[result.domain] = max(version, self.written_versions.get(result.domain, 0))

    @staticmethod
    def _result(call: Call[T], response: httpx.Response, attempt: int) -> T:
        """The parsed answer, or the typed error the status stands for."""
        status = response.status_code
        if status < 400 or (status == 404 and call.missing_ok_on_retry and attempt > 0):
            return call.parse(response)
        try:
            error = wire.json_body(response)["error"]
            kind, message, details = error["type"], error["message"], error.get("details")
        except (ValueError, KeyError, TypeError):  # not our error shape, e.g. a proxy's page
            kind, details = "http_error", None
            content_type = response.headers.get("content-type", "no content type")
            message = f"{response.url} answered {status} ({content_type}), not as a prior store does"
        raise error_for_status(response, kind, message, details)

    def _transport_error(self, exc: httpx.TransportError) -> PriorStoreError:
        error: PriorStoreError
        if isinstance(exc, httpx.TimeoutException):
            error = APITimeoutError(f"the request to {self.base_url} timed out: {exc!r}")
        else:
            error = APIConnectionError(f"the request to {self.base_url} got no answer: {exc!r}")
        error.__cause__ = exc
        return error

    def _outcome(
        self, call: Call[T], attempt: int, answer: httpx.Response | httpx.TransportError
    ) -> T | Backoff:
        """The parsed answer, or how long to wait before the next attempt; raises the typed
        error once the retry policy gives up."""
        if isinstance(answer, httpx.TransportError):
            error, retry_after = self._transport_error(answer), None
        else:
            try:
                result = self._result(call, answer, attempt)
            except PriorStoreError as exc:
                error, retry_after = exc, answer.headers.get("Retry-After")
            else:
                self._remember_write(result)
                return result
        if error.type == VERSION_NOT_REACHED and call.reads_domain in self.written_versions:
            # The domain is older than our writes to it: deleted and re-created, or restored.
            # Those writes are gone; read what the store has now.
            del self.written_versions[call.reads_domain]
            return Backoff(0.0)
        delay = self.retry.delay(attempt, error, retry_after)
        if delay is None:
            raise error
        return Backoff(delay)


class SyncAPI(BaseClient[httpx.Client]):
    """Sends a `Call` and blocks, sleeping with ``_sleep`` between attempts."""

    _sleep: Callable[[float], None]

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


class AsyncAPI(BaseClient[httpx.AsyncClient]):
    """Sends a `Call` and awaits it, sleeping with ``_sleep`` between attempts."""

    _sleep: Callable[[float], Awaitable[None]]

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
