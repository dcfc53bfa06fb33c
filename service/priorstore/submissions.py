"""From a request body to an applied contribution: parse, count in numpy, apply once."""

from sqlalchemy import Engine

from . import domains, ledger, payloads
from .deltas import q_function_delta, trajectory_delta
from .digest import request_digest
from .errors import InvalidInput
from .payloads import NPZ_MEDIA_TYPE, Limits
from .schemas import ContributionOut


def submit_q_function(
    engine: Engine,
    domain_name: str,
    body: bytes,
    media_type: str,
    weight: float,
    label: str,
    limits: Limits,
    idempotency_key: str | None,
    tags: dict[str, str] | None = None,
) -> tuple[ContributionOut, bool]:
    """Count the argmax action of each row; JSON carries weight, label and tags, npz the query
    string (`tags` here)."""
    record = domains.load(engine, domain_name)
    if media_type == NPZ_MEDIA_TYPE:
        rows = payloads.q_function_from_npz(body, weight, label, record.n_actions, limits)
    elif tags:
        raise InvalidInput("a JSON body carries its tags in the body, not in the query string")
    else:
        rows = payloads.q_function_from_json(body, record.n_actions, limits)
    delta = q_function_delta(rows.keys, rows.obs_index, rows.q, rows.weight, record.tie_policy)
    query_tags = [repr(sorted(tags.items()))] if tags else []  # unchanged digests without tags
    submission = ledger.Submission(
        kind="q_function",
        delta=delta,
        weight=rows.weight,
        label=rows.label,
        n_rows=int(rows.q.shape[0]),
        digest=request_digest("q_function", media_type, body, repr(weight), label, *query_tags),
        idempotency_key=idempotency_key,
        tags=rows.tags if media_type != NPZ_MEDIA_TYPE else tags or {},
    )
    return ledger.apply(engine, record, submission)


def submit_trajectories(
    engine: Engine, domain_name: str, body: bytes, limits: Limits, idempotency_key: str | None
) -> tuple[ContributionOut, bool]:
    """Count (observation, action) pairs by presence per trajectory, or by visits."""
    record = domains.load(engine, domain_name)
    steps = payloads.trajectories_from_json(body, record.actions, limits)
    delta = trajectory_delta(
        steps.keys,
        steps.trajectory_id,
        steps.obs_index,
        steps.action,
        steps.weight,
        steps.mode,
        record.n_actions,
    )
    submission = ledger.Submission(
        kind="trajectories",
        delta=delta,
        weight=steps.weight,
        label=steps.label,
        n_rows=int(steps.action.shape[0]),
        digest=request_digest("trajectories", body),
        idempotency_key=idempotency_key,
        tags=steps.tags,
    )
    return ledger.apply(engine, record, submission)
