"""`GET /v1/domains/{name}/features`: which features of a domain's structured keys matter.

The answer is computed from the counts over the ledger the history parameters pick, as a
prior read's (`reads.features`); it is as immutable as that read, so it is kept by its ETag
(`snapshot_cache`, variant "features") and revalidated with `If-None-Match`.
"""

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

from ..reads import features, priors
from ..reads.inline_reads import small_read
from ..reads.read_lane import ReadLane
from .answers import json_bytes
from .auth import check_role
from .prior_answers import past_headers
from .prior_read_routes import (
    HISTORY_PARAMETERS,
    NAME_PARAMETER,
    _domain_name,
    _half_life,
    _held_tags,
    _parameter,
    _parsed_ledger_filter,
)
from .responses import errors
from .schemas import FeatureScore, FeaturesOut, FeatureSubset

router = APIRouter(prefix="/v1/domains/{name}", tags=["priors"], responses=errors(401, 403))

PARAMETERS = [
    NAME_PARAMETER,
    _parameter(
        "If-None-Match", {"type": "string"}, "ETags the caller holds: 304 if one is current.", "header"
    ),
    *HISTORY_PARAMETERS,
]


@router.get(
    "/features",
    response_model=FeaturesOut,
    responses={
        **errors(404, 409, 422),
        304: {"description": "The answer has not changed since the ETag sent."},
    },
    openapi_extra={"parameters": PARAMETERS},
)
async def get_features(request: Request) -> Response:
    """Each feature's importance (the rise in the visit-weighted entropy of the prior's mean
    when it is marginalised out) and a greedy ranking of feature subsets; a 409 for a domain
    whose keys have no feature layout."""
    name = _domain_name(request)
    check_role(request, "reader")
    params = request.query_params
    ledger_filter, half_life = _parsed_ledger_filter(params), _half_life(params)
    state = request.app.state
    tag = await small_read(state.engine, 1, priors.past_tag, name, ledger_filter, half_life)
    headers = past_headers(ledger_filter, tag)
    held = _held_tags(request.headers.get("if-none-match"))
    if tag in held or "*" in held:
        return Response(status_code=304, headers=headers)
    body = state.snapshot_cache.get(tag, "features")
    if body is None:
        every = state.settings.checkpoint_every
        lane: ReadLane = state.read_lane

        def work() -> features.Importance:
            return features.read(state.engine, name, ledger_filter, every, half_life)

        result = await lane.run(name, ("features", tag), work)
        tag = priors.etag(result.record, result.record.version, ledger_filter, result.half_life)
        headers = past_headers(ledger_filter, tag)
        body = await run_in_threadpool(json_bytes, _answer(result))
        state.snapshot_cache.put(tag, "features", body)
    return Response(body, media_type="application/json", headers=headers)


def _answer(result: features.Importance) -> FeaturesOut:
    record = result.record
    return FeaturesOut(
        domain=record.name,
        version=record.version,
        encoder=record.encoder,
        layout=features.layout_of(record),
        entropy=result.entropy,
        features=[
            FeatureScore(name=n, importance=v) for n, v in zip(result.names, result.importance, strict=True)
        ],
        ranking=result.ranking,
        subsets=[FeatureSubset(kept=k, entropy=h, information=i) for k, h, i in result.subsets],
        n_observations=result.n_keys,
        n_unparsed=result.n_unparsed,
        excluded=result.excluded,
        half_life=result.half_life,
    )
