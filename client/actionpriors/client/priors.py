"""Priors: query observation keys in batches, or download a domain's whole snapshot.

Both read the ledger through a `LedgerFilter` (``as_of`` and the exclusions), so an old or
partial prior can be asked for again exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import httpx

from actionpriors.client import wire
from actionpriors.client.transport import JSON_CONTENT, AsyncAPI, Call, SyncAPI
from actionpriors.client.types import (
    DomainFeatures,
    Format,
    LedgerFilter,
    PriorMode,
    Priors,
    Snapshot,
    TagTerms,
)
from actionpriors.features import FeatureLayout, Subset

#: Keys per POST /priors/query; the server refuses more than 100k by default.
QUERY_CHUNK_KEYS = 50_000
#: From this many keys a query asks for its answer as npz: the JSON of 10,000 rows took 7 ms
#: to parse, the npz 1.6 ms; below about 2,000 keys, JSON encodes and parses faster (unpacking
#: an npz's ten members costs about 0.6 ms, whatever their size).
NPZ_ANSWER_KEYS = 2_000
#: npz first; an older server that answers only JSON is still understood (`wire.parse_priors`).
NPZ_ANSWER = {**JSON_CONTENT, "Accept": f"{wire.NPZ_MEDIA_TYPE}, {wire.JSON_MEDIA_TYPE};q=0.5"}


def priors_calls(
    domain: str,
    observations: Sequence[str],
    mode: PriorMode,
    seed: int | None,
    ledger_filter: LedgerFilter | None = None,
    half_life: float | None = None,
) -> list[Call[Priors]]:
    if set(map(type, observations)) <= {str}:  # the usual case, checked in C (10,000 keys: 0.4 ms, not 1.3)
        keys = list(observations)
    else:
        wire.require_string_keys(observations)
        keys = [str(key) for key in observations]  # plain str, numpy's str_ included
    if not keys:
        raise ValueError("ask for at least one observation")
    calls = []
    for i, start in enumerate(range(0, len(keys), QUERY_CHUNK_KEYS)):
        body: dict[str, Any] = {
            "observations": keys[start : start + QUERY_CHUNK_KEYS],
            "mode": mode,
            **(ledger_filter or LedgerFilter()).wire(),
            **wire.half_life_wire(half_life),
        }
        if seed is not None:
            body["seed"] = wire.chunk_seed(seed, i)
        path = f"/v1/domains/{domain}/priors/query"
        content = wire.json_bytes(body)
        headers = NPZ_ANSWER if len(body["observations"]) >= NPZ_ANSWER_KEYS else JSON_CONTENT
        calls.append(Call("POST", path, wire.parse_priors, None, content, headers, reads_domain=domain))
    return calls


def snapshot_call(
    domain: str,
    etag: str | None,
    format: Format,
    ledger_filter: LedgerFilter | None = None,
    half_life: float | None = None,
) -> Call[Snapshot | None]:
    headers = {"If-None-Match": etag} if etag else {}
    path = f"/v1/domains/{domain}/snapshot"
    params = {"format": format, **(ledger_filter or LedgerFilter()).wire(), **wire.half_life_wire(half_life)}
    return Call("GET", path, wire.snapshot_parser(domain), params, headers=headers, reads_domain=domain)


def features_call(
    domain: str, etag: str | None, ledger_filter: LedgerFilter | None = None, half_life: float | None = None
) -> Call[DomainFeatures | None]:
    headers = {"If-None-Match": etag} if etag else {}
    params = {**(ledger_filter or LedgerFilter()).wire(), **wire.half_life_wire(half_life)}
    return Call("GET", f"/v1/domains/{domain}/features", _parse_features, params, headers=headers)


def _parse_features(response: httpx.Response) -> DomainFeatures | None:
    if response.status_code == 304:
        return None
    body = wire.json_body(response)
    return DomainFeatures(
        domain=body["domain"],
        version=int(body["version"]),
        etag=response.headers.get("ETag", ""),
        encoder=body.get("encoder"),
        layout=FeatureLayout.from_wire(body["layout"]),
        entropy=float(body["entropy"]),
        importance={f["name"]: float(f["importance"]) for f in body["features"]},
        ranking=list(body["ranking"]),
        subsets=[
            Subset(tuple(s["kept"]), float(s["entropy"]), float(s["information"])) for s in body["subsets"]
        ],
        n_observations=int(body["n_observations"]),
        n_unparsed=int(body["n_unparsed"]),
        excluded=body.get("excluded"),
        half_life=body.get("half_life"),
    )


class PriorReads(SyncAPI):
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
        half_life: float | None = None,
    ) -> Priors:
        """Priors for these observation keys; `as_of` and the exclusions pick part of the ledger (see
        `LedgerFilter`), and `Priors.excluded` names what was left out. `half_life` (in versions)
        decays each contribution by 2^(-age/half_life), overriding the domain's own; `math.inf`
        reads without decay; `Priors.half_life` and `Priors.effective_counts` say what was used."""
        ledger_filter = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        calls = priors_calls(domain, observations, mode, seed, ledger_filter, half_life)
        return wire.merge_priors([self._send(c) for c in calls])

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
        half_life: float | None = None,
    ) -> Snapshot | None:
        """Every known observation key's alpha, or None when `etag` is still current (a 304);
        `as_of`, the exclusions and `half_life` pick part of the ledger and its decay, as in `priors`."""
        ledger_filter = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        return self._send(snapshot_call(domain, etag, format, ledger_filter, half_life))

    def features(
        self,
        domain: str,
        etag: str | None = None,
        *,
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
        half_life: float | None = None,
    ) -> DomainFeatures | None:
        """Each feature's importance and the greedy ranking of a domain with structured keys
        (a `ConflictError` for one without a feature layout), over the part of the ledger
        `as_of`, the exclusions and `half_life` pick, as in `priors`; None when `etag` is current."""
        ledger_filter = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        return self._send(features_call(domain, etag, ledger_filter, half_life))


class AsyncPriorReads(AsyncAPI):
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
        half_life: float | None = None,
    ) -> Priors:
        """Priors for these observation keys; `as_of` and the exclusions pick part of the ledger (see
        `LedgerFilter`), and `Priors.excluded` names what was left out. `half_life` (in versions)
        decays each contribution by 2^(-age/half_life), overriding the domain's own; `math.inf`
        reads without decay; `Priors.half_life` and `Priors.effective_counts` say what was used."""
        ledger_filter = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        calls = priors_calls(domain, observations, mode, seed, ledger_filter, half_life)
        return wire.merge_priors([await self._send(c) for c in calls])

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
        half_life: float | None = None,
    ) -> Snapshot | None:
        """Every known observation key's alpha, or None when `etag` is still current (a 304);
        `as_of`, the exclusions and `half_life` pick part of the ledger and its decay, as in `priors`."""
        ledger_filter = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        return await self._send(snapshot_call(domain, etag, format, ledger_filter, half_life))

    async def features(
        self,
        domain: str,
        etag: str | None = None,
        *,
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
        half_life: float | None = None,
    ) -> DomainFeatures | None:
        """Each feature's importance and the greedy ranking of a domain with structured keys
        (a `ConflictError` for one without a feature layout), over the part of the ledger
        `as_of`, the exclusions and `half_life` pick, as in `priors`; None when `etag` is current."""
        ledger_filter = LedgerFilter.of(as_of, exclude, exclude_tags, only_tags)
        return await self._send(features_call(domain, etag, ledger_filter, half_life))
