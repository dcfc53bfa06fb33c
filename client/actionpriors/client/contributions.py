"""Contributions: submit Q-functions and trajectories, page through the ledger, retract.

A large submission is split into chunks of at most ``chunk_rows`` rows (or whole
trajectories): each chunk is its own contribution in the ledger, with its own
Idempotency-Key, and the method returns them all. If a chunk fails after others were
applied, `PartialSubmissionError.applied` lists those, so they can be retracted or the rest
resubmitted.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from actionpriors.client import wire
from actionpriors.client.transport import AsyncAPI, Call, SyncAPI, write_headers
from actionpriors.client.types import (
    FORMATS,
    Contribution,
    ContributionPage,
    Format,
    Step,
    TagTerms,
    TrajectoryMode,
    tag_terms,
)
from actionpriors.client.wire import NPZ_MEDIA_TYPE
from actionpriors.errors import PriorStoreError

#: Bytes of q values per chunk, well under the server's default 64 MiB body limit.
CHUNK_BYTES = 32 * 2**20


class PartialSubmissionError(PriorStoreError):
    """A chunked submission failed after some chunks were applied.

    `applied` lists the contributions already in the ledger, so the caller can retract them
    or resubmit only the rest; the original error is the `__cause__`.
    """

    def __init__(self, cause: PriorStoreError, applied: list[Contribution], n_chunks: int) -> None:
        super().__init__(
            f"{len(applied)} of {n_chunks} chunks were applied before: {cause.type}: {cause.message}",
            status=cause.status,
            type="partial_submission",
            details=cause.details,
        )
        self.applied = applied
        self.n_chunks = n_chunks


def _rows_per_chunk(chunk_rows: int, n_actions: int, bytes_per_value: int) -> int:
    return max(1, min(chunk_rows, CHUNK_BYTES // (bytes_per_value * max(1, n_actions))))


def q_function_calls(
    domain: str,
    q: np.ndarray,
    observations: Sequence[str] | np.ndarray,
    weight: float,
    label: str,
    format: Format,
    tags: Mapping[str, str] | None,
    chunk_rows: int,
) -> tuple[int, Iterator[Call[Contribution]]]:
    """The chunk count and a lazy stream of calls, so only one chunk's body is in memory."""
    values = np.asarray(q)
    if values.dtype.kind != "f":
        values = values.astype(np.float64)
    if values.ndim != 2 or values.shape[0] != len(observations):
        raise ValueError("q must be an S x A matrix with one observation per row")
    if format not in FORMATS:
        raise ValueError(f"format must be {' or '.join(map(repr, FORMATS))}")
    keys, key_index = wire.dictionary_encode(observations)
    size = _rows_per_chunk(chunk_rows, values.shape[1], values.itemsize if format == "npz" else 24)
    starts = range(0, max(1, values.shape[0]), size)

    def calls() -> Iterator[Call[Contribution]]:
        for start in starts:
            rows = slice(start, start + size)
            chunk_keys, chunk_index = keys, key_index[rows]
            if len(starts) > 1:
                used, chunk_index = np.unique(chunk_index, return_inverse=True)
                chunk_keys = keys[used]
            yield _q_function_call(
                domain, chunk_keys, chunk_index, values[rows], weight, label, format, tags or {}
            )

    return len(starts), calls()


def _q_function_call(
    domain: str,
    keys: np.ndarray,
    key_index: np.ndarray,
    q: np.ndarray,
    weight: float,
    label: str,
    format: str,
    tags: Mapping[str, str],
) -> Call[Contribution]:
    path = f"/v1/domains/{domain}/q-functions"
    if format == "npz":
        params = {"weight": repr(float(weight)), "label": label, "tag": tag_terms(tags)}
        content = wire.npz_body(keys, key_index, q)
        return Call("POST", path, wire.parse_written, params, content, write_headers(NPZ_MEDIA_TYPE))
    body = {
        "keys": keys.tolist(),
        "obs_index": key_index,  # v1's name for the key indices
        "q": np.ascontiguousarray(q),
        "weight": float(weight),
        "label": label,
        "tags": dict(tags),
    }
    return Call("POST", path, wire.parse_written, None, wire.json_bytes(body), write_headers())


def trajectory_calls(
    domain: str,
    trajectories: Sequence[Sequence[Step]],
    mode: str,
    weight: float,
    label: str,
    tags: Mapping[str, str] | None,
    chunk_rows: int,
) -> tuple[int, Iterator[Call[Contribution]]]:
    """Chunks of whole trajectories (presence counts once per trajectory) under chunk_rows steps."""
    groups: list[list[Sequence[Step]]] = [[]]
    steps = 0
    for trajectory in trajectories:
        if groups[-1] and steps + len(trajectory) > chunk_rows:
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
            yield Call("POST", path, wire.parse_written, None, wire.json_bytes(body), write_headers())

    return len(groups), calls()


def list_contributions_call(
    domain: str, after: int | None, limit: int, tags: TagTerms | None = None
) -> Call[ContributionPage]:
    params: dict[str, Any] = {"limit": limit, "tag": tag_terms(tags)}
    if after is not None:
        params["after"] = after
    return Call("GET", f"/v1/domains/{domain}/contributions", wire.parse_contribution_page, params)


def retract_call(domain: str, contribution_id: int) -> Call[Contribution]:
    path = f"/v1/domains/{domain}/contributions/{int(contribution_id)}"
    return Call("DELETE", path, wire.parse_written, headers=write_headers(None))


class Contributions(SyncAPI):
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
        """Count each row's argmax action for its observation key; one contribution per chunk,
        each carrying `tags` (a small string map: task id, encoder, run id...)."""
        calls = q_function_calls(domain, q, observations, weight, label, format, tags, self.chunk_rows)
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
        calls = trajectory_calls(domain, trajectories, mode, weight, label, tags, self.chunk_rows)
        return self._send_chunks(*calls)

    def list_contributions(
        self, domain: str, after: int | None = None, limit: int = 100, *, tags: TagTerms | None = None
    ) -> ContributionPage:
        """A page of the ledger; with `tags`, only contributions carrying every one of them."""
        return self._send(list_contributions_call(domain, after, limit, tags))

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
        return self._send(retract_call(domain, contribution_id))


class AsyncContributions(AsyncAPI):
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
        """Count each row's argmax action for its observation key; one contribution per chunk,
        each carrying `tags` (a small string map: task id, encoder, run id...)."""
        calls = q_function_calls(domain, q, observations, weight, label, format, tags, self.chunk_rows)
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
        """Count (observation key, action) steps; chunks hold whole trajectories, one
        contribution each."""
        calls = trajectory_calls(domain, trajectories, mode, weight, label, tags, self.chunk_rows)
        return await self._send_chunks(*calls)

    async def list_contributions(
        self, domain: str, after: int | None = None, limit: int = 100, *, tags: TagTerms | None = None
    ) -> ContributionPage:
        """A page of the ledger; with `tags`, only contributions carrying every one of them."""
        return await self._send(list_contributions_call(domain, after, limit, tags))

    async def iter_contributions(
        self, domain: str, *, page_size: int = 1000, tags: TagTerms | None = None
    ) -> AsyncIterator[Contribution]:
        """Every contribution in ledger order, fetched a page at a time."""
        after = None
        while True:
            page = await self.list_contributions(domain, after=after, limit=page_size, tags=tags)
            for contribution in page.contributions:
                yield contribution
            if page.next_after is None:
                return
            after = page.next_after

    async def retract(self, domain: str, contribution_id: int) -> Contribution:
        """Withdraw a contribution exactly; retracting it again raises ConflictError."""
        return await self._send(retract_call(domain, contribution_id))
