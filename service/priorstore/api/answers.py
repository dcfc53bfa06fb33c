"""The bytes of JSON answers, and a write's first answer as it is kept with its Idempotency-Key.

A replayed write returns the bytes its first attempt answered, not the row as it reads now
(as Stripe keeps the first response with the key): a domain created at version 0 replays at
version 0 after later writes, a contribution replays without the retraction that came after
it. Only a write that succeeded keeps its answer: a refused one changed nothing, and its
retry runs afresh. Each write route has one success status, so the body is the whole answer.
The store keeps the bytes these functions make (`store.idempotency`).
"""

import dataclasses
from typing import Any

import orjson
from pydantic import BaseModel

from ..store.domains import DomainSummary
from ..store.ledger import ContributionSummary
from .schemas import ContributionOut, DomainOut


def json_bytes(payload: BaseModel | dict[str, Any] | list[Any]) -> bytes:
    """A JSON body, numpy arrays included, ending in one newline (so that shell tools such as
    curl print one answer per line)."""
    data = payload.model_dump(mode="json") if isinstance(payload, BaseModel) else payload
    return orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_APPEND_NEWLINE)


def domain_out(summary: DomainSummary) -> DomainOut:
    record = summary.record
    return DomainOut(
        name=record.name,
        actions=record.actions,
        pseudocount=record.pseudocount.tolist(),
        tie_policy=record.tie_policy,
        description=record.description,
        encoder=record.encoder,
        half_life=record.half_life,
        features=record.features,
        version=record.version,
        n_observations=summary.n_observations,
        n_contributions=summary.n_contributions,
        created_at=record.created_at,
    )


def contribution_out(record: ContributionSummary) -> ContributionOut:
    return ContributionOut(**dataclasses.asdict(record))


def domain_answer(summary: DomainSummary) -> bytes:
    return json_bytes(domain_out(summary))


def contribution_answer(record: ContributionSummary) -> bytes:
    return json_bytes(contribution_out(record))
