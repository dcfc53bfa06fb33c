"""Wire codecs: request bodies from arrays and trajectories, public types from responses.

Pure functions of bytes and arrays; the resources' request builders call them. This is the
edge where v1's names (``observations``, ``obs``, ``obs_index``) meet the code's (observation
``keys``, ``key``, ``key_index``).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import fields
from datetime import datetime
from typing import Any, TypeVar

import httpx
import numpy as np
import orjson

from actionpriors.client import npz_members
from actionpriors.client.types import (
    ApiKey,
    Contribution,
    ContributionPage,
    Domain,
    DomainPage,
    Priors,
    Snapshot,
    Step,
)
from actionpriors.features import FeatureLayout

NPZ_MEDIA_TYPE = "application/x-npz"
JSON_MEDIA_TYPE = "application/json"

T = TypeVar("T")


def json_bytes(payload: Any) -> bytes:
    return orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)


def json_body(response: httpx.Response) -> Any:
    return orjson.loads(response.content)


def _time(value: str | None) -> datetime | None:
    return datetime.fromisoformat(value) if value else None


def parse_domain(data: Mapping[str, Any]) -> Domain:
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
        half_life=data.get("half_life"),
        features=FeatureLayout.from_wire(data["features"]) if data.get("features") else None,
    )


def half_life_wire(half_life: float | None) -> dict[str, Any]:
    """A read's `half_life` on the wire: a number of versions, or "inf" (math.inf) for no
    decay; nothing when None (the domain's own). NaN and -inf go as text ("nan"), which the
    store refuses, where JSON would have turned NaN into null."""
    if half_life is None:
        return {}
    value = float(half_life)
    return {"half_life": value if math.isfinite(value) else str(value)}


def _effective(values: Any) -> np.ndarray | None:
    return None if values is None else np.asarray(values, dtype=np.float64)


def parse_domain_response(response: httpx.Response) -> Domain:
    return parse_domain(json_body(response))


def known_fields(cls: type[T], response: httpx.Response) -> T:
    """The dataclass from the fields it knows, so a newer server's extra fields break nothing."""
    data = json_body(response)
    return cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data})  # type: ignore[arg-type]


def parse_api_key(data: Mapping[str, Any]) -> ApiKey:
    return ApiKey(
        prefix=data["prefix"],
        role=data["role"],
        domain=data.get("domain"),
        label=data["label"],
        created_at=datetime.fromisoformat(data["created_at"]),
        revoked_at=_time(data.get("revoked_at")),
        key=data.get("key"),
    )


def parse_api_key_response(response: httpx.Response) -> ApiKey:
    return parse_api_key(json_body(response))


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


def parse_written(response: httpx.Response) -> Contribution:
    return _contribution(json_body(response), response.headers.get("Idempotent-Replayed") == "true")


def parse_domain_page(response: httpx.Response) -> DomainPage:
    data = json_body(response)
    return DomainPage([parse_domain(d) for d in data["domains"]], data.get("next_after"))


def parse_contribution_page(response: httpx.Response) -> ContributionPage:
    data = json_body(response)
    return ContributionPage([_contribution(c) for c in data["contributions"]], data.get("next_after"))


def parse_priors(response: httpx.Response) -> Priors:
    """A prior query's answer, npz (asked for by big queries, `priors.NPZ_ANSWER_KEYS`) or JSON."""
    if response.headers.get("Content-Type", "").startswith(NPZ_MEDIA_TYPE):
        return _npz_priors(response.content)
    data = json_body(response)
    return Priors(
        domain=data["domain"],
        version=int(data["version"]),
        mode=data["mode"],
        actions=list(data["actions"]),
        observations=list(data["observations"]),
        priors=np.asarray(data["priors"], dtype=np.float64).reshape(len(data["observations"]), -1),
        known=np.asarray(data["known"], dtype=bool),
        excluded=data.get("excluded"),
        half_life=data.get("half_life"),
        effective_counts=_effective(data.get("effective_counts")),
    )


def _npz_priors(content: bytes) -> Priors:
    """The npz answer, as `parse_priors` makes the JSON one: the same types, to the bit."""
    data = npz_members.load(content)
    return Priors(
        domain=str(data["domain"]),
        version=int(data["version"]),
        mode=str(data["mode"]),  # type: ignore[arg-type]  # the server's, one of PriorMode
        actions=data["actions"].tolist(),
        observations=_npz_keys(data, "observations"),
        priors=data["priors"],
        known=data["known"],
        excluded=data["excluded"].tolist() if "excluded" in data else None,
        half_life=float(data["half_life"]) if "half_life" in data else None,
        effective_counts=data.get("effective_counts"),
    )


def _npz_keys(data: Mapping[str, np.ndarray], name: str) -> list[str]:
    """Keys sent as one fixed-width array (`name`), or, when one long key would have padded
    all the others, as their UTF-8 bytes back to back (`name`_utf8) and where each ends."""
    if name in data:
        return list(data[name].tolist())
    raw, ends = data[f"{name}_utf8"].tobytes(), data[f"{name}_end"].tolist()
    return [raw[start:end].decode() for start, end in zip([0, *ends[:-1]], ends, strict=True)]


def merge_priors(parts: Sequence[Priors]) -> Priors:
    """One result from the chunks of a large query, in the order the observations were asked."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    return Priors(
        domain=first.domain,
        version=min(p.version for p in parts),
        mode=first.mode,
        actions=first.actions,
        observations=[observation for p in parts for observation in p.observations],
        priors=np.concatenate([p.priors for p in parts]),
        known=np.concatenate([p.known for p in parts]),
        excluded=first.excluded,
        half_life=first.half_life,
        effective_counts=_merged_effective(parts),
    )


def _merged_effective(parts: Sequence[Priors]) -> np.ndarray | None:
    counts = [p.effective_counts for p in parts if p.effective_counts is not None]
    return np.concatenate(counts) if len(counts) == len(parts) else None


def snapshot_parser(domain: str) -> Callable[[httpx.Response], Snapshot | None]:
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
                    half_life=float(data["half_life"]) if "half_life" in data.files else None,
                    effective_counts=data["effective_counts"] if "effective_counts" in data.files else None,
                )
        body = json_body(response)
        return Snapshot(
            domain=body["domain"],
            version=int(body["version"]),
            etag=etag,
            actions=list(body["actions"]),
            alpha0=np.asarray(body["alpha0"], dtype=np.float64),
            observations=list(body["observations"]),
            # The width is the action count: a domain with no counts sends "alpha": [].
            alpha=np.asarray(body["alpha"], dtype=np.float64).reshape(
                len(body["observations"]), len(body["actions"])
            ),
            excluded=body.get("excluded"),
            encoder=body.get("encoder"),
            half_life=body.get("half_life"),
            effective_counts=_effective(body.get("effective_counts")),
        )

    return parse


def require_string_keys(keys: Iterable[Any]) -> None:
    """Observation keys are strings; numpy would quietly turn 5 into "5" and 5.0 into "5.0"."""
    for position, key in enumerate(keys):
        if not isinstance(key, str):
            raise TypeError(
                f"observation keys must be strings, got {type(key).__name__} {key!r} at position {position}"
            )


def dictionary_encode(keys: Sequence[str] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct observation keys in first-seen order and each row's index into them:
    the wire's ``keys`` and ``obs_index``.

    A dict pass is ~4x faster than np.unique's sort on a million strings, and the server
    wants no particular order. Only the distinct keys are type-checked.
    """
    if isinstance(keys, np.ndarray) and keys.dtype.kind != "U":
        raise TypeError(f"observation keys must be strings, got an array of {keys.dtype}")
    index: dict[Any, int] = {}
    try:
        rows = np.fromiter(
            (index.setdefault(key, len(index)) for key in keys), dtype=np.int64, count=len(keys)
        )
    except TypeError:  # an unhashable key, such as a list
        require_string_keys(keys)
        raise
    if not all(isinstance(key, str) for key in index):  # distinct keys only: cheap
        require_string_keys(keys)  # raises, naming the first such row
    return np.asarray(list(index), dtype=str), rows


def _utf8(keys: np.ndarray) -> np.ndarray:
    """ASCII keys (the usual case) cast in C, 2x faster than encoding each key."""
    try:
        return keys.astype(np.bytes_)
    except UnicodeEncodeError:
        return np.char.encode(keys, "utf-8")


def npz_body(keys: np.ndarray, key_index: np.ndarray, q: np.ndarray) -> bytes:
    """Uncompressed: compression saved under 10% on Q-values and cost ~30x the time."""
    buffer = io.BytesIO()
    small = keys.shape[0] < 2**31
    np.savez(
        buffer,
        keys=_utf8(keys),  # UTF-8 bytes are a quarter of numpy's UTF-32
        obs_index=key_index.astype(np.int32 if small else np.int64),  # v1's name
        q=q,
    )
    return buffer.getvalue()


def step_body(step: Step) -> dict[str, Any]:
    """A step as v1 has it, ``{"obs": key, "action": action}``."""
    if isinstance(step, Mapping):
        key, action = step["obs"], step.get("action")
    else:
        key, action = step
    require_string_keys([key])
    return {"obs": key, "action": action}


def chunk_seed(seed: int, chunk: int) -> int:
    """Chunk 0 keeps the caller's seed (an unchunked query is unchanged); later chunks get
    independent streams derived from it, still reproducible."""
    if chunk == 0:
        return seed
    return int(np.random.SeedSequence((seed, chunk)).generate_state(1, np.uint64)[0] >> np.uint64(1))
