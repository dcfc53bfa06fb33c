"""From request bodies to the core's writes: parse them into numpy, count them, and answer in
the v1 shape.

Each write's digest (what makes a retry under one Idempotency-Key the same request) is taken
of the request as it came, here at the edge; the core keeps it, and the answer, as bytes.
"""

from sqlalchemy import Engine

from ..counting import apply
from ..counting.apply import Contribution
from ..counting.deltas import q_function_delta, trajectory_delta
from ..errors import InvalidInput
from ..ops.export_format import DomainIn
from ..settings import Limits
from ..store import domains
from ..store.idempotency import Written, request_digest
from . import payloads, write_process
from .answers import contribution_answer, domain_answer
from .payloads import NPZ_MEDIA_TYPE


def create_domain(engine: Engine, body: DomainIn, max_actions: int, idempotency_key: str | None) -> Written:
    """Create a domain; a replay of an earlier identical call returns its first answer."""
    # Without a half-life or features, the digest a create made before they existed.
    new_fields = {name for name in ("half_life", "features") if getattr(body, name) is None}
    digest = request_digest(body.model_dump_json(exclude=new_fields or None))
    return domains.create(engine, body.spec(), max_actions, idempotency_key, digest, domain_answer)


def submit_q_function(
    engine: Engine,
    domain_name: str,
    body: write_process.Body,
    media_type: str,
    weight: float,
    label: str,
    limits: Limits,
    idempotency_key: str | None,
    tags: dict[str, str] | None = None,
) -> Written:
    """Count the argmax action of each row; JSON carries weight, label and tags, npz the query
    string (`tags` here). A big body is written by the write process (`write_process`)."""
    args = (domain_name, media_type, weight, label, limits, idempotency_key, tags)
    return write_process.run(engine, body, _submit_q_function, *args)


def _submit_q_function(
    engine: Engine,
    body: bytes,
    domain_name: str,
    media_type: str,
    weight: float,
    label: str,
    limits: Limits,
    idempotency_key: str | None,
    tags: dict[str, str] | None,
) -> Written:
    record = domains.load(engine, domain_name)
    if media_type == NPZ_MEDIA_TYPE:
        rows = payloads.q_function_from_npz(body, weight, label, record.n_actions, limits)
    elif tags:
        raise InvalidInput("a JSON body carries its tags in the body, not in the query string")
    else:
        rows = payloads.q_function_from_json(body, record.n_actions, limits)
    delta = q_function_delta(rows.keys, rows.key_index, rows.q, rows.weight, record.tie_policy)
    query_tags = [repr(sorted(tags.items()))] if tags else []  # unchanged digests without tags
    contribution = Contribution(
        kind="q_function",
        delta=delta,
        weight=rows.weight,
        label=rows.label,
        n_rows=int(rows.q.shape[0]),
        digest=request_digest("q_function", media_type, body, repr(weight), label, *query_tags),
        idempotency_key=idempotency_key,
        tags=rows.tags if media_type != NPZ_MEDIA_TYPE else tags or {},
    )
    return apply.apply(engine, record, contribution, contribution_answer)


def submit_trajectories(
    engine: Engine, domain_name: str, body: write_process.Body, limits: Limits, idempotency_key: str | None
) -> Written:
    """Count (observation, action) pairs by presence per trajectory, or by visits; a big body
    in the write process."""
    return write_process.run(engine, body, _submit_trajectories, domain_name, limits, idempotency_key)


def _submit_trajectories(
    engine: Engine, body: bytes, domain_name: str, limits: Limits, idempotency_key: str | None
) -> Written:
    record = domains.load(engine, domain_name)
    steps = payloads.trajectories_from_json(body, record.actions, limits)
    delta = trajectory_delta(
        steps.keys,
        steps.trajectory_id,
        steps.key_index,
        steps.action,
        steps.weight,
        steps.mode,
        record.n_actions,
    )
    contribution = Contribution(
        kind="trajectories",
        delta=delta,
        weight=steps.weight,
        label=steps.label,
        n_rows=int(steps.action.shape[0]),
        digest=request_digest("trajectories", body),
        idempotency_key=idempotency_key,
        tags=steps.tags,
    )
    return apply.apply(engine, record, contribution, contribution_answer)


def retract(engine: Engine, domain_name: str, contribution_id: int, idempotency_key: str | None) -> Written:
    """Retract a contribution (`apply.retract`), answering with it as it reads after."""
    return apply.retract(engine, domain_name, contribution_id, idempotency_key, contribution_answer)
