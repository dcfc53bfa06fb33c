"""What the sync and async clients share: configuration, request building, body encoding,
response parsing, error mapping and the retry policy. Nothing here does I/O, so the two
twins differ only in how they send a `Call` and sleep between attempts."""

from __future__ import annotations

import io
import os
import random
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from datetime import datetime
from email.utils import parsedate_to_datetime
from typing import Any, Generic, Literal, NotRequired, TypedDict, TypeVar

import httpx
import numpy as np
import orjson

from .errors import (
    APIConnectionError,
    APITimeoutError,
    DomainMismatchError,
    PriorStoreError,
    error_for_status,
)

DEFAULT_BASE_URL = "http://127.0.0.1:8000"
DEFAULT_CHUNK_ROWS = 250_000
#: Keys per POST /priors/query; the server refuses more than 100k by default.
QUERY_CHUNK_KEYS = 50_000
#: Bytes of q values per chunk, well under the server's default 64 MiB body limit.
CHUNK_BYTES = 32 * 2**20
#: 409 is not here: the server's conflicts (domain exists, already retracted) are final, and
#: SQLite lock waits are absorbed server-side by busy_timeout (a timeout there is a 500).
RETRY_STATUSES = frozenset({408, 429, 500, 502, 503, 504})
NPZ_MEDIA_TYPE = "application/x-npz"
JSON_MEDIA_TYPE = "application/json"
JSON_CONTENT = {"Content-Type": JSON_MEDIA_TYPE}  # for bodies that need no Idempotency-Key

T = TypeVar("T")
PriorMode = Literal["mean", "sample", "alpha"]
#: A trajectory step: `(obs, action)` or `{"obs": ..., "action": ...}`; action None ends it.
Step = Sequence[Any] | Mapping[str, Any]
#: Tags to filter by: `{"task": "3"}` or `["task:3", "task:4"]` (the wire's `key:value`).
TagTerms = Mapping[str, str] | Sequence[str]


@dataclass(frozen=True)
class Domain:
    name: str
    actions: list[str]
    pseudocount: list[float]
    tie_policy: str
    description: str
    version: int
    n_observations: int
    n_contributions: int
    created_at: datetime
    #: The encoder the domain's keys come from, when its creator said (a learner checks it).
    encoder: str | None = None


@dataclass(frozen=True)
class Contribution:
    """One ledger entry; `replayed` is True when the server answered a retry from its record."""

    id: int
    domain: str
    kind: str
    label: str
    weight: float
    n_rows: int
    n_cells: int
    version: int
    created_at: datetime
    retracted_at: datetime | None
    retracted_version: int | None
    replayed: bool = False
    tags: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class DomainPage:
    domains: list[Domain]
    next_after: str | None


@dataclass(frozen=True)
class ContributionPage:
    contributions: list[Contribution]
    next_after: int | None


@dataclass(frozen=True)
class Priors:
    """Priors for a batch of keys: `values[i]` is the mean, a sample or alpha for `observations[i]`.

    A query split into chunks is not one atomic read; `version` is then the oldest chunk's.
    """

    domain: str
    version: int
    mode: str
    actions: list[str]
    observations: list[str]
    values: np.ndarray
    known: np.ndarray
    #: With exclude, exclude_tags or only_tags: the contribution ids the server left out.
    excluded: list[int] | None = None


class Snapshot(TypedDict):
    """Every known observation's alpha (alpha0 included): what `TablePrior.from_snapshot` takes."""

    domain: str
    version: int
    etag: str
    actions: list[str]
    alpha0: np.ndarray
    observations: list[str]
    alpha: np.ndarray
    excluded: NotRequired[list[int] | None]
    encoder: str | None


@dataclass(frozen=True)
class StoreInfo:
    """What the store is (GET /v1/info): the facts `priorstore serve` prints at start-up."""

    url: str
    docs: str
    version: str
    database: str
    schema_revision: str | None
    schema_head: str | None
    auth: bool
    auth_reason: str
    workers: int


@dataclass(frozen=True)
class ApiKey:
    """An API key's record; `key` holds the secret only in the answer that created it."""

    prefix: str
    role: str
    domain: str | None
    label: str
    created_at: datetime
    revoked_at: datetime | None
    key: str | None = None


@dataclass(frozen=True)
class ImportResult:
    domain: str
    imported: int
    already_present: int
    version: int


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


def _json_bytes(payload: Any) -> bytes:
    return orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)


def _body(response: httpx.Response) -> Any:
    return orjson.loads(response.content)


def _time(value: str | None) -> datetime | None:
    return datetime.fromisoformat(value) if value else None


def _domain(data: Mapping[str, Any]) -> Domain:
    return Domain(
        name=data["name"],
        actions=list(data["actions"]),
        pseudocount=[float(x) for x in data["pseudocount"]],
        tie_policy=data["tie_policy"],
        description=data["description"],
        version=int(data["version"]),
        n_observations=int(data["n_observations"]),
        n_contributions=int(data["n_contributions"]),
        created_at=datetime.fromisoformat(data["created_at"]),
        encoder=data.get("encoder"),
    )


def _known_fields(cls: type[T], response: httpx.Response) -> T:
    """The dataclass from the fields it knows, so a newer server's extra fields break nothing."""
    data = _body(response)
    return cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data})  # type: ignore[arg-type]


def _api_key(data: Mapping[str, Any]) -> ApiKey:
    return ApiKey(
        prefix=data["prefix"],
        role=data["role"],
        domain=data.get("domain"),
        label=data["label"],
        created_at=datetime.fromisoformat(data["created_at"]),
        revoked_at=_time(data.get("revoked_at")),
        key=data.get("key"),
    )


def _contribution(data: Mapping[str, Any], replayed: bool = False) -> Contribution:
    return Contribution(
        id=int(data["id"]),
        domain=data["domain"],
        kind=data["kind"],
        label=data["label"],
        weight=float(data["weight"]),
        n_rows=int(data["n_rows"]),
        n_cells=int(data["n_cells"]),
        version=int(data["version"]),
        created_at=datetime.fromisoformat(data["created_at"]),
        retracted_at=_time(data.get("retracted_at")),
        retracted_version=data.get("retracted_version"),
        replayed=replayed,
        tags=dict(data.get("tags") or {}),
    )


def _written(response: httpx.Response) -> Contribution:
    return _contribution(_body(response), response.headers.get("Idempotent-Replayed") == "true")


def _domain_page(response: httpx.Response) -> DomainPage:
    data = _body(response)
    return DomainPage([_domain(d) for d in data["domains"]], data.get("next_after"))


def _page(response: httpx.Response) -> ContributionPage:
    data = _body(response)
    return ContributionPage([_contribution(c) for c in data["contributions"]], data.get("next_after"))


def _priors(response: httpx.Response) -> Priors:
    data = _body(response)
    return Priors(
        domain=data["domain"],
        version=int(data["version"]),
        mode=data["mode"],
        actions=list(data["actions"]),
        observations=list(data["observations"]),
        values=np.asarray(data["priors"], dtype=np.float64).reshape(len(data["observations"]), -1),
        known=np.asarray(data["known"], dtype=bool),
        excluded=data.get("excluded"),
    )


def merge_priors(parts: Sequence[Priors]) -> Priors:
    """One result from the chunks of a large query, in the order the keys were asked."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    return Priors(
        domain=first.domain,
        version=min(p.version for p in parts),
        mode=first.mode,
        actions=first.actions,
        observations=[key for p in parts for key in p.observations],
        values=np.concatenate([p.values for p in parts]),
        known=np.concatenate([p.known for p in parts]),
        excluded=first.excluded,
    )


def _snapshot_parser(domain: str) -> Callable[[httpx.Response], Snapshot | None]:
    def parse(response: httpx.Response) -> Snapshot | None:
        if response.status_code == 304:
            return None
        etag = response.headers.get("ETag", "")
        if response.headers.get("Content-Type", "").startswith(NPZ_MEDIA_TYPE):
            with np.load(io.BytesIO(response.content), allow_pickle=False) as data:
                return Snapshot(
                    domain=domain,
                    version=int(data["version"]),
                    etag=etag,
                    actions=data["actions"].tolist(),
                    alpha0=data["alpha0"],
                    observations=data["observations"].tolist(),
                    alpha=data["alpha"],
                    excluded=data["excluded"].tolist() if "excluded" in data.files else None,
                    encoder=(str(data["encoder"]) or None) if "encoder" in data.files else None,
                )
        body = _body(response)
        return Snapshot(
            domain=body["domain"],
            version=int(body["version"]),
            etag=etag,
            actions=list(body["actions"]),
            alpha0=np.asarray(body["alpha0"], dtype=np.float64),
            observations=list(body["observations"]),
            alpha=np.asarray(body["alpha"], dtype=np.float64).reshape(len(body["observations"]), -1),
            excluded=body.get("excluded"),
            encoder=body.get("encoder"),
        )

    return parse


def require_string_keys(keys: Iterable[Any]) -> None:
    """Observation keys are strings; numpy would quietly turn 5 into "5" and 5.0 into "5.0"."""
    for position, key in enumerate(keys):
        if not isinstance(key, str):
            raise TypeError(
                f"observation keys must be strings, got {type(key).__name__} {key!r} at position {position}"
            )


def _dictionary_encode(observations: Sequence[str] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct keys in first-seen order and each row's index into them.

    A dict pass is ~4x faster than np.unique's sort on a million strings, and the server
    wants no particular order. Only the distinct keys are type-checked.
    """
    if isinstance(observations, np.ndarray) and observations.dtype.kind != "U":
        raise TypeError(f"observation keys must be strings, got an array of {observations.dtype}")
    index: dict[Any, int] = {}
    try:
        rows = np.fromiter(
            (index.setdefault(key, len(index)) for key in observations),
            dtype=np.int64,
            count=len(observations),
        )
    except TypeError:  # an unhashable key, such as a list
        require_string_keys(observations)
        raise
    if not all(isinstance(key, str) for key in index):  # distinct keys only: cheap
        require_string_keys(observations)  # raises, naming the first such row
    return np.asarray(list(index), dtype=str), rows


def _utf8(keys: np.ndarray) -> np.ndarray:
    """ASCII keys (the usual case) cast in C, 2x faster than encoding each key."""
    try:
        return keys.astype(np.bytes_)
    except UnicodeEncodeError:
        return np.char.encode(keys, "utf-8")


def _npz(keys: np.ndarray, obs_index: np.ndarray, q: np.ndarray) -> bytes:
    """Uncompressed: compression saved under 10% on Q-values and cost ~30x the time."""
    buffer = io.BytesIO()
    small = keys.shape[0] < 2**31
    np.savez(
        buffer,
        keys=_utf8(keys),  # UTF-8 bytes are a quarter of numpy's UTF-32
        obs_index=obs_index.astype(np.int32 if small else np.int64),
        q=q,
    )
    return buffer.getvalue()


class BaseClient:
    """Configuration and the request builders of every v1 endpoint."""

    def __init__(
        self,
        *,
        base_url: str | None,
        api_key: str | None,
        max_retries: int,
        chunk_rows: int,
        injected_base_url: str = "",
    ) -> None:
        if max_retries < 0:
            raise ValueError("max_retries must be >= 0")
        if chunk_rows < 1:
            raise ValueError("chunk_rows must be >= 1")
        self.base_url = (
            base_url or os.environ.get("PRIORSTORE_URL") or injected_base_url or DEFAULT_BASE_URL
        ).rstrip("/")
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
            error = _body(response)["error"]
            kind, message, details = error["type"], error["message"], error.get("details")
        except (ValueError, KeyError, TypeError):  # not our error shape, e.g. a proxy's page
            kind, message, details = "http_error", response.text[:500], None
        raise error_for_status(status, kind, message, details)

    @staticmethod
    def _transport_error(exc: httpx.TransportError) -> PriorStoreError:
        error: PriorStoreError
        if isinstance(exc, httpx.TimeoutException):
            error = APITimeoutError(f"the request timed out: {exc!r}")
        else:
            error = APIConnectionError(f"the request got no answer: {exc!r}")
        error.__cause__ = exc
        return error

    # The builders: one per endpoint. Writes get their Idempotency-Key here, once.

    def _create_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float],
        tie_policy: str,
        description: str,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
    ) -> Call[Domain]:
        values = np.asarray(pseudocount, dtype=np.float64)
        pseudo = float(values) if values.ndim == 0 else values.tolist()
        body: dict[str, Any] = {
            "name": name,
            "actions": list(actions),
            "tie_policy": tie_policy,
            "description": description,
        }
        if pseudocount_total is None:
            body["pseudocount"] = pseudo
        else:
            body["pseudocount_total"] = float(pseudocount_total)
        if encoder is not None:
            body["encoder"] = encoder
        return Call(
            "POST", "/v1/domains", lambda r: _domain(_body(r)), None, _json_bytes(body), _write_headers()
        )

    def _list_domains(self, after: str | None, limit: int) -> Call[DomainPage]:
        params: dict[str, Any] = {"limit": limit}
        if after is not None:
            params["after"] = after
        return Call("GET", "/v1/domains", _domain_page, params)

    def _get_domain(self, name: str) -> Call[Domain]:
        return Call("GET", f"/v1/domains/{name}", lambda r: _domain(_body(r)))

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
        format: Literal["npz", "json"],
        tags: Mapping[str, str] | None = None,
    ) -> tuple[int, Iterator[Call[Contribution]]]:
        """The chunk count and a lazy stream of calls, so only one chunk's body is in memory."""
        values = np.asarray(q)
        if values.dtype.kind != "f":
            values = values.astype(np.float64)
        if values.ndim != 2 or values.shape[0] != len(observations):
            raise ValueError("q must be an S x A matrix with one observation per row")
        if format not in ("npz", "json"):
            raise ValueError("format must be 'npz' or 'json'")
        keys, obs_index = _dictionary_encode(observations)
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
            params = {"weight": repr(float(weight)), "label": label, "tag": _tag_terms(tags)}
            content = _npz(keys, obs_index, q)
            return Call("POST", path, _written, params, content, _write_headers(NPZ_MEDIA_TYPE))
        body = {
            "keys": keys.tolist(),
            "obs_index": obs_index,
            "q": np.ascontiguousarray(q),
            "weight": float(weight),
            "label": label,
            "tags": dict(tags),
        }
        return Call("POST", path, _written, None, _json_bytes(body), _write_headers())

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
                    "trajectories": [[_step(step) for step in t] for t in group],
                    "mode": mode,
                    "weight": float(weight),
                    "label": label,
                    "tags": dict(tags or {}),
                }
                path = f"/v1/domains/{domain}/trajectories"
                yield Call("POST", path, _written, None, _json_bytes(body), _write_headers())

        return len(groups), calls()

    def _list_contributions(
        self, domain: str, after: int | None, limit: int, tags: TagTerms | None = None
    ) -> Call[ContributionPage]:
        params: dict[str, Any] = {"limit": limit, "tag": _tag_terms(tags)}
        if after is not None:
            params["after"] = after
        return Call("GET", f"/v1/domains/{domain}/contributions", _page, params)

    def _retract(self, domain: str, contribution_id: int) -> Call[Contribution]:
        path = f"/v1/domains/{domain}/contributions/{int(contribution_id)}"
        return Call("DELETE", path, _written, headers=_write_headers(None))

    def _priors_calls(
        self,
        domain: str,
        observations: Sequence[str],
        mode: PriorMode,
        seed: int | None,
        history: LedgerFilter | None = None,
    ) -> list[Call[Priors]]:
        require_string_keys(observations)
        keys = [str(key) for key in observations]  # plain str, numpy's str_ included
        if not keys:
            raise ValueError("ask for at least one observation")
        calls = []
        for i, start in enumerate(range(0, len(keys), QUERY_CHUNK_KEYS)):
            body: dict[str, Any] = {
                "observations": keys[start : start + QUERY_CHUNK_KEYS],
                "mode": mode,
                **(history or LedgerFilter()).wire(),
            }
            if seed is not None:
                body["seed"] = _chunk_seed(seed, i)
            path = f"/v1/domains/{domain}/priors/query"
            calls.append(Call("POST", path, _priors, None, _json_bytes(body), JSON_CONTENT))
        return calls

    def _snapshot(
        self,
        domain: str,
        etag: str | None,
        format: Literal["npz", "json"],
        history: LedgerFilter | None = None,
    ) -> Call[Snapshot | None]:
        headers = {"If-None-Match": etag} if etag else {}
        path = f"/v1/domains/{domain}/snapshot"
        params = {"format": format, **(history or LedgerFilter()).wire()}
        return Call("GET", path, _snapshot_parser(domain), params, headers=headers)

    def _health(self, path: str) -> Call[dict[str, Any]]:
        return Call("GET", path, _body)

    def _info(self) -> Call[StoreInfo]:
        return Call("GET", "/v1/info", lambda r: _known_fields(StoreInfo, r))

    def _metrics(self) -> Call[str]:
        return Call("GET", "/metrics", lambda r: r.text, headers={"Accept": "text/plain"})

    def _export_domain(self, name: str) -> Call[dict[str, Any]]:
        return Call("GET", f"/v1/domains/{name}/export", _body)

    def _import_document(self, document: Mapping[str, Any] | bytes) -> Call[ImportResult]:
        """Importing is idempotent by contribution uid, so no Idempotency-Key is needed."""
        content = document if isinstance(document, bytes) else _json_bytes(document)
        return Call(
            "POST",
            "/v1/import",
            lambda r: _known_fields(ImportResult, r),
            None,
            content,
            JSON_CONTENT,
        )

    def _create_key(self, role: str, domain: str | None, label: str) -> Call[ApiKey]:
        body = {"role": role, "domain": domain, "label": label}
        return Call("POST", "/v1/keys", lambda r: _api_key(_body(r)), None, _json_bytes(body), JSON_CONTENT)

    def _list_keys(self) -> Call[list[ApiKey]]:
        return Call("GET", "/v1/keys", lambda r: [_api_key(k) for k in _body(r)["keys"]])

    def _revoke_key(self, prefix: str) -> Call[ApiKey]:
        return Call("DELETE", f"/v1/keys/{prefix}", lambda r: _api_key(_body(r)))


def check_same_actions(domain: Domain, actions: Sequence[str], encoder: str | None = None) -> Domain:
    """`ensure_domain` reuses an existing domain only when its actions are the ones asked for,
    and its encoder too when one is named."""
    if domain.actions != list(actions):
        raise DomainMismatchError(
            f"domain {domain.name!r} exists with actions {domain.actions}, not {list(actions)}",
            status=409,
            type="domain_mismatch",
            details={"domain": domain.name, "existing": domain.actions, "asked": list(actions)},
        )
    if encoder is not None and domain.encoder != encoder:
        raise DomainMismatchError(
            f"domain {domain.name!r} exists with encoder {domain.encoder!r}, not {encoder!r}",
            status=409,
            type="domain_mismatch",
            details={"domain": domain.name, "existing": domain.encoder, "asked": encoder},
        )
    return domain


def _tag_terms(tags: TagTerms | None) -> list[str]:
    if tags is None:
        return []
    if isinstance(tags, Mapping):
        return [f"{key}:{value}" for key, value in tags.items()]
    if isinstance(tags, str):
        raise TypeError("tags must be a mapping or a sequence of 'key:value' strings, not one string")
    return list(tags)


@dataclass(frozen=True)
class LedgerFilter:
    """Which part of the ledger a prior sums: the counts right after `as_of` (default: the
    current version), without the `exclude` ids or anything tagged with one of
    `exclude_tags`, and, when `only_tags` is given, only what carries all of them."""

    as_of: int | None = None
    exclude: tuple[int, ...] = ()
    exclude_tags: tuple[str, ...] = ()
    only_tags: tuple[str, ...] = ()

    @classmethod
    def of(
        cls,
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
    ) -> LedgerFilter:
        return cls(
            as_of,
            tuple(int(i) for i in exclude),
            tuple(_tag_terms(exclude_tags)),
            tuple(_tag_terms(only_tags)),
        )

    def wire(self) -> dict[str, Any]:
        """The request parameters (the same names in a query string and a JSON body)."""
        params: dict[str, Any] = {} if self.as_of is None else {"as_of": int(self.as_of)}
        for name, values in (
            ("exclude", self.exclude),
            ("exclude_tag", self.exclude_tags),
            ("only_tag", self.only_tags),
        ):
            if values:
                params[name] = list(values)
        return params


def _step(step: Step) -> dict[str, Any]:
    if isinstance(step, Mapping):
        obs, action = step["obs"], step.get("action")
    else:
        obs, action = step
    require_string_keys([obs])
    return {"obs": obs, "action": action}


def _chunk_seed(seed: int, chunk: int) -> int:
    """Chunk 0 keeps the caller's seed (an unchunked query is unchanged); later chunks get
    independent streams derived from it, still reproducible."""
    if chunk == 0:
        return seed
    return int(np.random.SeedSequence((seed, chunk)).generate_state(1, np.uint64)[0] >> np.uint64(1))
