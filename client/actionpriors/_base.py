"""What the sync and async clients share: configuration, the sans-IO `Call`, the retry
policy and one request builder per endpoint. Nothing here does I/O, so the two twins differ
only in how they send a `Call` and sleep between attempts."""

from __future__ import annotations

import os
import random
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from email.utils import parsedate_to_datetime
from typing import Any, Generic, TypeVar

import httpx
import numpy as np

from . import wire
from .errors import (
    APIConnectionError,
    APITimeoutError,
    DomainMismatchError,
    PriorStoreError,
    error_for_status,
)
from .priors import alpha0_of
from .types import (
    FORMATS,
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
    tag_terms,
)
from .wire import JSON_MEDIA_TYPE, NPZ_MEDIA_TYPE

DEFAULT_BASE_URL = "http://127.0.0.1:8000"
DEFAULT_CHUNK_ROWS = 250_000
#: Keys per POST /priors/query; the server refuses more than 100k by default.
QUERY_CHUNK_KEYS = 50_000
#: Bytes of q values per chunk, well under the server's default 64 MiB body limit.
CHUNK_BYTES = 32 * 2**20
#: 409 is not here: the server's conflicts (domain exists, already retracted) are final, and
#: SQLite lock waits are absorbed server-side by busy_timeout (a timeout there is a 500).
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


def _write_headers(content_type: str | None = JSON_MEDIA_TYPE) -> dict[str, str]:
    headers = {"Idempotency-Key": str(uuid.uuid4())}
    if content_type:
        headers["Content-Type"] = content_type
    return headers


class BaseClient(Generic[HttpT]):
    """Configuration, the transport, and the request builders of every v1 endpoint.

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
        self.api_key = api_key if api_key is not None else os.environ.get("PRIORSTORE_API_KEY")
        self.retry = RetryPolicy(max_retries=max_retries)
        self.chunk_rows = chunk_rows
        self._headers = {"Accept": "application/json", "User-Agent": "actionpriors-client"}
        if self.api_key:
            self._headers["Authorization"] = f"Bearer {self.api_key}"

    def _request_args(self, call: Call[Any]) -> dict[str, Any]:
        return {
            "method": call.method,
            "url": self.base_url + call.path,
            "params": call.params,
            "content": call.content,
            "headers": {**self._headers, **call.headers},
        }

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
            kind, message, details = "http_error", response.text[:500], None
        raise error_for_status(response, kind, message, details)

    @staticmethod
    def _transport_error(exc: httpx.TransportError) -> PriorStoreError:
        error: PriorStoreError
        if isinstance(exc, httpx.TimeoutException):
            error = APITimeoutError(f"the request timed out: {exc!r}")
        else:
            error = APIConnectionError(f"the request got no answer: {exc!r}")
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
                return self._result(call, answer, attempt)
            except PriorStoreError as exc:
                error, retry_after = exc, answer.headers.get("Retry-After")
        delay = self.retry.delay(attempt, error, retry_after)
        if delay is None:
            raise error
        return Backoff(delay)

    # The builders: one per endpoint. Writes get their Idempotency-Key here, once.

    def _create_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None,
        tie_policy: str,
        description: str,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
    ) -> Call[Domain]:
        body: dict[str, Any] = {
            "name": name,
            "actions": list(actions),
            "tie_policy": tie_policy,
            "description": description,
        }
        if pseudocount is not None:
            values = np.asarray(pseudocount, dtype=np.float64)
            body["pseudocount"] = float(values) if values.ndim == 0 else values.tolist()
        if pseudocount_total is not None:
            body["pseudocount_total"] = float(pseudocount_total)
        if encoder is not None:
            body["encoder"] = encoder
        return Call(
            "POST", "/v1/domains", wire.parse_domain_response, None, wire.json_bytes(body), _write_headers()
        )

    def _list_domains(self, after: str | None, limit: int) -> Call[DomainPage]:
        params: dict[str, Any] = {"limit": limit}
        if after is not None:
            params["after"] = after
        return Call("GET", "/v1/domains", wire.parse_domain_page, params)

    def _get_domain(self, name: str) -> Call[Domain]:
        return Call("GET", f"/v1/domains/{name}", wire.parse_domain_response)

    def _delete_domain(self, name: str) -> Call[None]:
        return Call("DELETE", f"/v1/domains/{name}", lambda r: None, missing_ok_on_retry=True)

    def _rows_per_chunk(self, n_actions: int, bytes_per_value: int) -> int:
        return max(1, min(self.chunk_rows, CHUNK_BYTES // (bytes_per_value * max(1, n_actions))))

    def _q_function_calls(
        self,
        domain: str,
        q: np.ndarray,
        observations: Sequence[str] | np.ndarray,
        weight: float,
        label: str,
        format: Format,
        tags: Mapping[str, str] | None = None,
    ) -> tuple[int, Iterator[Call[Contribution]]]:
        """The chunk count and a lazy stream of calls, so only one chunk's body is in memory."""
        values = np.asarray(q)
        if values.dtype.kind != "f":
            values = values.astype(np.float64)
        if values.ndim != 2 or values.shape[0] != len(observations):
            raise ValueError("q must be an S x A matrix with one observation per row")
        if format not in FORMATS:
            raise ValueError(f"format must be {' or '.join(map(repr, FORMATS))}")
        keys, obs_index = wire.dictionary_encode(observations)
        size = self._rows_per_chunk(values.shape[1], values.itemsize if format == "npz" else 24)
        starts = range(0, max(1, values.shape[0]), size)

        def calls() -> Iterator[Call[Contribution]]:
            for start in starts:
                rows = slice(start, start + size)
                chunk_keys, chunk_index = keys, obs_index[rows]
                if len(starts) > 1:
                    used, chunk_index = np.unique(chunk_index, return_inverse=True)
                    chunk_keys = keys[used]
                yield self._q_function_call(
                    domain, chunk_keys, chunk_index, values[rows], weight, label, format, tags or {}
                )

        return len(starts), calls()

    def _q_function_call(
        self,
        domain: str,
        keys: np.ndarray,
        obs_index: np.ndarray,
        q: np.ndarray,
        weight: float,
        label: str,
        format: str,
        tags: Mapping[str, str],
    ) -> Call[Contribution]:
        path = f"/v1/domains/{domain}/q-functions"
        if format == "npz":
            params = {"weight": repr(float(weight)), "label": label, "tag": tag_terms(tags)}
            content = wire.npz_body(keys, obs_index, q)
            return Call("POST", path, wire.parse_written, params, content, _write_headers(NPZ_MEDIA_TYPE))
        body = {
            "keys": keys.tolist(),
            "obs_index": obs_index,
            "q": np.ascontiguousarray(q),
            "weight": float(weight),
            "label": label,
            "tags": dict(tags),
        }
        return Call("POST", path, wire.parse_written, None, wire.json_bytes(body), _write_headers())

    def _trajectory_calls(
        self,
        domain: str,
        trajectories: Sequence[Sequence[Step]],
        mode: str,
        weight: float,
        label: str,
        tags: Mapping[str, str] | None = None,
    ) -> tuple[int, Iterator[Call[Contribution]]]:
        """Chunks of whole trajectories (presence counts once per trajectory) under chunk_rows steps."""
        groups: list[list[Sequence[Step]]] = [[]]
        steps = 0
        for trajectory in trajectories:
            if groups[-1] and steps + len(trajectory) > self.chunk_rows:
                groups.append([])
                steps = 0
            groups[-1].append(trajectory)
            steps += len(trajectory)

        def calls() -> Iterator[Call[Contribution]]:
            for group in groups:
                body = {
                    "trajectories": [[wire.step_body(step) for step in t] for t in group],
                    "mode": mode,
                    "weight": float(weight),
                    "label": label,
                    "tags": dict(tags or {}),
                }
                path = f"/v1/domains/{domain}/trajectories"
                yield Call("POST", path, wire.parse_written, None, wire.json_bytes(body), _write_headers())

        return len(groups), calls()

    def _list_contributions(
        self, domain: str, after: int | None, limit: int, tags: TagTerms | None = None
    ) -> Call[ContributionPage]:
        params: dict[str, Any] = {"limit": limit, "tag": tag_terms(tags)}
        if after is not None:
            params["after"] = after
        return Call("GET", f"/v1/domains/{domain}/contributions", wire.parse_contribution_page, params)

    def _retract(self, domain: str, contribution_id: int) -> Call[Contribution]:
        path = f"/v1/domains/{domain}/contributions/{int(contribution_id)}"
        return Call("DELETE", path, wire.parse_written, headers=_write_headers(None))

    def _priors_calls(
        self,
        domain: str,
        observations: Sequence[str],
        mode: PriorMode,
        seed: int | None,
        history: LedgerFilter | None = None,
    ) -> list[Call[Priors]]:
        wire.require_string_observations(observations)
        asked = [str(observation) for observation in observations]  # plain str, numpy's str_ included
        if not asked:
            raise ValueError("ask for at least one observation")
        calls = []
        for i, start in enumerate(range(0, len(asked), QUERY_CHUNK_KEYS)):
            body: dict[str, Any] = {
                "observations": asked[start : start + QUERY_CHUNK_KEYS],
                "mode": mode,
                **(history or LedgerFilter()).wire(),
            }
            if seed is not None:
                body["seed"] = wire.chunk_seed(seed, i)
            path = f"/v1/domains/{domain}/priors/query"
            calls.append(Call("POST", path, wire.parse_priors, None, wire.json_bytes(body), JSON_CONTENT))
        return calls

    def _snapshot(
        self,
        domain: str,
        etag: str | None,
        format: Format,
        history: LedgerFilter | None = None,
    ) -> Call[Snapshot | None]:
        headers = {"If-None-Match": etag} if etag else {}
        path = f"/v1/domains/{domain}/snapshot"
        params = {"format": format, **(history or LedgerFilter()).wire()}
        return Call("GET", path, wire.snapshot_parser(domain), params, headers=headers)

    def _health(self, path: str) -> Call[dict[str, Any]]:
        return Call("GET", path, wire.json_body)

    def _info(self) -> Call[StoreInfo]:
        return Call("GET", "/v1/info", lambda r: wire.known_fields(StoreInfo, r))

    def _metrics(self) -> Call[str]:
        return Call("GET", "/metrics", lambda r: r.text, headers={"Accept": "text/plain"})

    def _export_domain(self, name: str) -> Call[dict[str, Any]]:
        return Call("GET", f"/v1/domains/{name}/export", wire.json_body)

    def _import_document(self, document: Mapping[str, Any] | bytes) -> Call[ImportResult]:
        """Importing is idempotent by contribution uid, so no Idempotency-Key is needed."""
        content = document if isinstance(document, bytes) else wire.json_bytes(document)
        return Call(
            "POST",
            "/v1/import",
            lambda r: wire.known_fields(ImportResult, r),
            None,
            content,
            JSON_CONTENT,
        )

    def _create_key(self, role: str, domain: str | None, label: str) -> Call[ApiKey]:
        body = {"role": role, "domain": domain, "label": label}
        content = wire.json_bytes(body)
        return Call("POST", "/v1/keys", wire.parse_api_key_response, None, content, _write_headers())

    def _list_keys(self) -> Call[list[ApiKey]]:
        return Call("GET", "/v1/keys", lambda r: [wire.parse_api_key(k) for k in wire.json_body(r)["keys"]])

    def _revoke_key(self, prefix: str) -> Call[ApiKey]:
        return Call("DELETE", f"/v1/keys/{prefix}", wire.parse_api_key_response)


def check_same_domain(
    domain: Domain,
    actions: Sequence[str],
    encoder: str | None = None,
    pseudocount: float | Sequence[float] | None = None,
    pseudocount_total: float | None = None,
) -> Domain:
    """`ensure_domain` reuses an existing domain only when its actions are the ones asked for,
    and its encoder and pseudocount too when they are given."""
    asked_alpha0 = None
    if pseudocount is not None or pseudocount_total is not None:
        asked_alpha0 = np.broadcast_to(
            alpha0_of(pseudocount, pseudocount_total, len(actions)), (len(actions),)
        ).tolist()
    for what, existing, asked in (
        ("actions", domain.actions, list(actions)),
        ("encoder", domain.encoder, encoder),
        ("pseudocount", domain.pseudocount, asked_alpha0),
    ):
        if asked is None or existing == asked or (what == "pseudocount" and _close(existing, asked)):
            continue
        raise DomainMismatchError(
            f"domain {domain.name!r} exists with {what} {existing!r}, not {asked!r}",
            status=409,
            type="domain_mismatch",
            details={"domain": domain.name, "existing": existing, "asked": asked},
        )
    return domain


def _close(a: Any, b: Any) -> bool:
    return len(a) == len(b) and bool(np.allclose(a, b, rtol=1e-9, atol=0))
