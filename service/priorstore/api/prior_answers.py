"""What the prior routes share: the answer to a look-up of a few keys, live or past, and the
caching headers of past answers (`prior_routes` has the batched query, `prior_read_routes`
the hot GET reads)."""

import functools

from fastapi import Response
from sqlalchemy import Engine
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import State

from ..reads import decay, history, priors
from ..reads.inline_reads import INLINE_KEYS, inline_only, small_read
from ..reads.ledger_filters import LedgerFilter
from ..reads.read_lane import ReadLane
from ..reads.replica_reads import Needed, check_reached, routed
from .payloads import check_query_keys
from .responses import priors_response

#: A prior as of a version never changes: caches may keep it as long as they like.
IMMUTABLE = "max-age=31536000, immutable"


def plain(ledger_filter: LedgerFilter) -> bool:
    """Whether the live counts table may answer: no as-of and no exclusion. A half-life other
    than the domain's own is found on reading its row (`DecayedDomain`): the ledger answers."""
    return ledger_filter.as_of is None and not ledger_filter.excludes


def past_headers(ledger_filter: LedgerFilter, tag: str | None = None) -> dict[str, str]:
    """As-of answers are immutable; a filtered one without as_of follows the domain."""
    headers = {"ETag": tag} if tag else {}
    return headers if ledger_filter.as_of is None else {**headers, "Cache-Control": IMMUTABLE}


async def answer_query(
    state: State,
    name: str,
    keys: list[str],
    mode: str,
    seed: int | None,
    ledger_filter: LedgerFilter,
    half_life: float | None = None,
    min_version: int | None = None,
    format: str = "json",
) -> Response:
    """A look-up of a few keys, on a replica that has replayed `min_version` and `as_of`, or
    on the primary (`replica_reads`). `half_life`: the request's (None: the domain's own,
    `decay.NO_DECAY`: none); `format`: the answer's, "json" or "npz" (`media.answer_format`)."""
    check_query_keys(keys, state.limits)
    needed = Needed(min_version, ledger_filter.as_of or 0)

    async def read(engine: Engine, at_least: int | None) -> Response:
        return await _answer(
            state, engine, at_least, name, keys, mode, seed, ledger_filter, half_life, format
        )

    return await routed(state.read_engines, name, needed, read)


async def _answer(
    state: State,
    engine: Engine,
    at_least: int | None,
    name: str,
    keys: list[str],
    mode: str,
    seed: int | None,
    ledger_filter: LedgerFilter,
    half_life: float | None,
    format: str,
) -> Response:
    """The look-up on one engine, refused if older than `at_least`; a past, filtered or decayed
    one replays in the read lane, where concurrent reads of the same past (one ETag) share the replay."""
    if plain(ledger_filter):
        try:
            query = (name, keys, mode, seed, half_life, state.hot_tables)
            result = await small_read(engine, len(keys), priors.query, *query)
            check_reached(result.record.version, at_least)
            return priors_response(result, mode, format)
        except decay.DecayedDomain:
            pass  # no decayed counts are kept for this half-life: its prior comes from the ledger
    # One read of the domain's row gives the tag and checks min_version (`check_reached`).
    reached = functools.partial(check_reached, min_version=at_least)
    tag, decays = await small_read(engine, 1, priors.past_read, name, ledger_filter, half_life, reached)
    every = state.settings.checkpoint_every
    lane: ReadLane = state.read_lane
    primary = state.engine
    # A decayed read replays only the deltas that touched these keys (`history.read`): it is
    # shared with concurrent reads of the same keys only.
    wanted = None if decays is None else keys
    # A decayed look-up that few small deltas answer is bounded in cost: it is answered inline.
    past = None
    if wanted is not None:
        look_up = history.few_deltas_look_up
        past = inline_only(engine, len(keys), look_up, name, ledger_filter, half_life, keys)
    if past is None:
        past = await lane.run(
            name,
            ("past", tag, None if wanted is None else tuple(wanted)),
            lambda: history.read(engine, name, ledger_filter, every, half_life, wanted, primary),
        )
    if len(keys) <= INLINE_KEYS:
        result = priors.past_priors(past, keys, mode, seed)
    else:
        result = await run_in_threadpool(priors.past_priors, past, keys, mode, seed)
    return priors_response(result, mode, format, **past_headers(ledger_filter))
