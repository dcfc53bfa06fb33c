"""The two hottest reads, `GET .../priors` and `GET .../snapshot`, as plain Starlette routes.

FastAPI's routing and dependency solving were half of a one-key look-up's server time, so
these endpoints take the request and read their parameters themselves, as strictly as
FastAPI would, with the same 422 in the one error shape. Everything around a route stays:
the limits layer (and its key look-up), the access log, metrics and request ids, and the
app's error handlers. `described` carries their OpenAPI description (the parameters are
declared by hand, as the endpoints read them); the app mounts the Starlette routes
`ROUTES`, ahead of every other route.
"""

import functools
import re
from typing import Any, get_args

from fastapi import APIRouter, Request, Response
from sqlalchemy import Engine
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import QueryParams, State
from starlette.routing import Match, Route
from starlette.types import ASGIApp, Receive, Scope, Send

from ..errors import InvalidInput
from ..reads import decay, priors
from ..reads.inline_reads import small_read
from ..reads.ledger_filters import MAX_FILTER_TERMS, LedgerFilter, parse_ledger_filter
from ..reads.read_lane import ReadLane
from ..reads.replica_reads import Needed, check_reached, check_version, routed
from ..store.domains import MAX_NAME, NAME_PATTERN
from ..store.models import MAX_ID, MAX_VERSION
from .auth import check_role
from .payloads import NPZ_MEDIA_TYPE
from .prior_answers import answer_query, past_headers, plain
from .responses import errors, json_snapshot, npz_snapshot
from .schemas import MAX_SEED, PriorMode, PriorsOut, SnapshotOut

PREFIX = "/v1/domains/{name}"
MODES: tuple[str, ...] = get_args(PriorMode)
FORMATS = {"json": "application/json", "npz": NPZ_MEDIA_TYPE}
HISTORY_KEYS = ("as_of", "exclude", "exclude_tag", "only_tag")
PLAIN = LedgerFilter()
_name = re.compile(NAME_PATTERN)


def _parameter(name: str, schema: dict[str, Any], description: str, where: str = "query") -> dict[str, Any]:
    return {"name": name, "in": where, "required": False, "schema": schema, "description": description}


NAME_PARAMETER = {
    **_parameter(
        "name",
        {"type": "string", "minLength": 1, "maxLength": MAX_NAME, "pattern": NAME_PATTERN},
        "The domain.",
        "path",
    ),
    "required": True,
}
#: The history parameters of both GET routes, read by `_parsed_ledger_filter`: declared as FastAPI
#: parameters they cost every look-up about 50 us of CPU, a sixth of it.
HISTORY_PARAMETERS = [
    _parameter(
        "as_of",
        {"type": "integer", "minimum": 0, "maximum": MAX_VERSION},
        "The counts right after this version (default: the current one).",
    ),
    _parameter(
        "exclude",
        {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": MAX_ID}},
        "Leave out these contribution ids; repeatable.",
    ),
    _parameter(
        "exclude_tag",
        {"type": "array", "items": {"type": "string"}},
        "Leave out contributions tagged `key:value`; repeatable (any matches).",
    ),
    _parameter(
        "only_tag",
        {"type": "array", "items": {"type": "string"}},
        "Only contributions tagged `key:value`; repeatable (all must match).",
    ),
    _parameter(
        "half_life",
        {"type": "string", "examples": ["100", "inf"]},
        "Decay each contribution by 2^(-age/H), its age in versions (default: the domain's "
        "half_life); `inf`: no decay.",
    ),
]
MIN_VERSION_PARAMETER = _parameter(
    "min_version",
    {"type": "integer", "minimum": 0, "maximum": MAX_VERSION},
    "Answer from counts at this version or newer (the version a write of yours answered): a "
    "replica that has not replayed it leaves the read to the primary; 409 if the domain is older.",
)
PRIORS_PARAMETERS = [
    NAME_PARAMETER,
    {
        **_parameter(
            "obs",
            {"type": "array", "items": {"type": "string"}, "minItems": 1},
            "Observation keys; repeat for several.",
        ),
        "required": True,
    },
    _parameter("mode", {"type": "string", "enum": list(MODES), "default": "mean"}, "What to return."),
    _parameter(
        "seed", {"type": "integer", "minimum": 0, "maximum": MAX_SEED}, "Makes mode=sample reproducible."
    ),
    *HISTORY_PARAMETERS,
    MIN_VERSION_PARAMETER,
]
SNAPSHOT_PARAMETERS = [
    NAME_PARAMETER,
    _parameter("format", {"type": "string", "enum": list(FORMATS), "default": "json"}, "JSON or npz."),
    _parameter(
        "If-None-Match", {"type": "string"}, "ETags the caller holds: 304 if one is current.", "header"
    ),
    *HISTORY_PARAMETERS,
    MIN_VERSION_PARAMETER,
]

described = APIRouter(prefix=PREFIX, tags=["priors"], responses=errors(401, 403))


def _invalid(location: str, name: str, message: str, error_type: str) -> InvalidInput:
    """The 422 FastAPI gives for a bad parameter, in the one error shape."""
    return InvalidInput(
        "the request does not match the schema",
        details=[{"loc": [location, name], "msg": message, "type": error_type}],
    )


def _domain_name(request: Request) -> str:
    name: str = request.path_params["name"]
    if len(name) > MAX_NAME or _name.fullmatch(name) is None:
        raise _invalid(
            "path",
            "name",
            f"a domain name is 1..{MAX_NAME} of [A-Za-z0-9_.-], the first a letter or digit",
            "string_pattern_mismatch",
        )
    return name


def _choice(params: QueryParams, name: str, choices: tuple[str, ...] | dict[str, str]) -> str:
    value = params.get(name)  # the last one, as FastAPI reads a repeated scalar
    if value is None:
        return next(iter(choices))
    if value not in choices:
        raise _invalid("query", name, f"Input should be one of {', '.join(choices)}", "literal_error")
    return value


def _bounded_int(value: str, maximum: int) -> int | None:
    """`value` as an integer in 0..maximum, or None; its length is checked before `int`
    (Python refuses to convert 4,301 digits or more, with a ValueError)."""
    if not (value.isascii() and value.isdigit()) or len(value) > len(str(maximum)) or int(value) > maximum:
        return None
    return int(value)


def _seed(params: QueryParams) -> int | None:
    value = params.get("seed")
    if value is None:
        return None
    seed = _bounded_int(value, MAX_SEED)
    if seed is None:
        raise _invalid("query", "seed", f"Input should be an integer in 0..{MAX_SEED}", "int_parsing")
    return seed


def _id(value: str, name: str, maximum: int = MAX_ID) -> int:
    number = _bounded_int(value, maximum)
    if number is None:
        raise InvalidInput(f"{name} must be an integer in 0..{maximum}", details={name: value[:40]})
    return number


def _half_life(params: QueryParams) -> float | None:
    values = params.getlist("half_life")
    if len(values) > 1:
        raise InvalidInput("give half_life once", details={"half_life": values[:10]})
    return decay.parse_half_life(values[0]) if values else None


def _min_version(params: QueryParams) -> int | None:
    values = params.getlist("min_version")
    if len(values) > 1:
        raise InvalidInput("give min_version once", details={"min_version": values[:10]})
    return _id(values[0], "min_version", MAX_VERSION) if values else None


def _parsed_ledger_filter(params: QueryParams) -> LedgerFilter:
    """The history parameters, checked as strictly as a body would be."""
    if not any(key in params for key in HISTORY_KEYS):
        return PLAIN
    as_of = params.getlist("as_of")
    if len(as_of) > 1:
        raise InvalidInput("give as_of once", details={"as_of": as_of[:10]})
    return parse_ledger_filter(
        _id(as_of[0], "as_of", MAX_VERSION) if as_of else None,
        [_id(value, "exclude") for value in params.getlist("exclude")[: MAX_FILTER_TERMS + 1]],
        params.getlist("exclude_tag"),
        params.getlist("only_tag"),
    )


@described.get(
    "/priors",
    response_model=PriorsOut,
    responses=errors(404, 409, 422),
    openapi_extra={"parameters": PRIORS_PARAMETERS},
)
async def get_priors(request: Request) -> Response:
    """Priors for a few observation keys: mean, a Dirichlet sample, or alpha."""
    name = _domain_name(request)
    check_role(request, "reader")
    params = request.query_params
    keys = params.getlist("obs")
    if not keys:
        raise _invalid("query", "obs", "Field required", "missing")
    mode, seed, ledger_filter = _choice(params, "mode", MODES), _seed(params), _parsed_ledger_filter(params)
    half_life, min_version = _half_life(params), _min_version(params)
    return await answer_query(
        request.app.state, name, keys, mode, seed, ledger_filter, half_life, min_version
    )


ENCODERS = {"json": json_snapshot, "npz": npz_snapshot}


@described.get(
    "/snapshot",
    response_model=SnapshotOut,
    responses={
        **errors(404, 409, 422),
        200: {"content": {NPZ_MEDIA_TYPE: {}}, "description": "JSON, or npz with format=npz"},
        304: {"description": "The snapshot has not changed since the ETag sent."},
    },
    openapi_extra={"parameters": SNAPSHOT_PARAMETERS},
)
async def get_snapshot(request: Request) -> Response:
    """Every known observation's alpha, with its ETag; `If-None-Match` revalidates a copy.

    The current tag is one cheap read of the domain row; an encoded body is kept by its tag
    (`snapshot_cache`), so learners fetching the same version share one encoding."""
    name = _domain_name(request)
    check_role(request, "reader")
    params = request.query_params
    format = _choice(params, "format", FORMATS)
    ledger_filter, half_life = _parsed_ledger_filter(params), _half_life(params)
    held = _held_tags(request.headers.get("if-none-match"))
    # A replica behind the caller's own copy would hand it an older snapshot than it holds.
    held_versions = [version for version in map(priors.tag_version, held) if version is not None]
    needed = Needed(_min_version(params), max([ledger_filter.as_of or 0, *held_versions]))
    state = request.app.state

    async def read(engine: Engine, at_least: int | None) -> Response:
        return await _snapshot(state, engine, at_least, name, format, ledger_filter, half_life, held)

    return await routed(state.read_engines, name, needed, read)


async def _snapshot(
    state: State,
    engine: Engine,
    at_least: int | None,
    name: str,
    format: str,
    ledger_filter: LedgerFilter,
    half_life: float | None,
    held: list[str],
) -> Response:
    """The snapshot read on one engine, refused if older than `at_least`. The cache is keyed by
    ETag, which names the version: a replica's body for a version is the primary's, and an
    older one has an older tag."""
    live = plain(ledger_filter)
    if live:
        try:
            tag = await small_read(engine, 1, priors.current_tag, name, half_life)
            check_reached(priors.tag_version(tag) or 0, at_least)
        except decay.DecayedDomain:
            live = False  # no decayed counts for this half-life: the snapshot comes from the ledger
    if not live:
        await check_version(engine, name, at_least)
        tag = await small_read(engine, 1, priors.past_tag, name, ledger_filter, half_life)
    headers = past_headers(ledger_filter, tag)
    if tag in held or "*" in held:  # `*`: any current copy (the domain exists: the read found it)
        return Response(status_code=304, headers=headers)
    media_type = FORMATS[format]
    # The live table and a replay of the ledger agree only to rounding at one version (see
    # `history`), and a replayed answer must reproduce to the bit: they are kept apart.
    variant = f"{format}.{'live' if live else 'ledger'}"
    body = state.snapshot_cache.get(tag, variant)
    if body is None:
        if live:
            tag, snapshot = await run_in_threadpool(priors.snapshot, engine, name, held, half_life)
            headers = past_headers(ledger_filter, tag)  # a write may have landed since the first read
            if snapshot is None:
                return Response(status_code=304, headers=headers)
            # Encoding a million observations takes a while: in the pool, so small reads go on.
            body = await run_in_threadpool(ENCODERS[format], snapshot)
        else:
            every = state.settings.checkpoint_every
            lane: ReadLane = state.read_lane
            work = functools.partial(
                _encoded_past, engine, name, ledger_filter, every, format, half_life, state.engine
            )
            tag, body = await lane.run(name, ("snapshot", tag, variant), work)
            headers = past_headers(ledger_filter, tag)
            if tag in held:  # the domain was re-created since the first read, as the caller's copy
                return Response(status_code=304, headers=headers)
        state.snapshot_cache.put(tag, variant, body)
    return Response(body, media_type=media_type, headers=headers)


def _encoded_past(
    engine: Engine,
    name: str,
    ledger_filter: LedgerFilter,
    every: int,
    format: str,
    half_life: float | None,
    primary: Engine,
) -> tuple[str, bytes]:
    """A past, filtered or decayed snapshot, encoded: the work concurrent requests for it share."""
    tag, snapshot = priors.snapshot_past(engine, name, ledger_filter, every, half_life, primary)
    return tag, ENCODERS[format](snapshot)


def _held_tags(header: str | None) -> list[str]:
    """The tags of an If-None-Match header, compared weakly (RFC 9110): a proxy that marks
    ours weak (`W/"..."`, as compressing ones do) still gets its 304."""
    return [tag.strip().removeprefix("W/") for tag in header.split(",")] if header else []


class HotRoute(Route):
    """A GET-only Starlette route that names itself in the scope, as FastAPI's routes do, so
    the access log and metrics see its path template. (Starlette would add HEAD, which the
    OpenAPI description does not list.)"""

    def __init__(self, path: str, endpoint: Any) -> None:
        super().__init__(path, endpoint, methods=["GET"])
        self.methods = {"GET"}

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        match, child_scope = super().matches(scope)
        if match != Match.NONE:
            child_scope["route"] = self
        return match, child_scope


ROUTES = [HotRoute(route.path, route.endpoint) for route in described.routes if isinstance(route, Route)]
_BY_LEAF = {route.path.rsplit("/", 1)[1]: route for route in ROUTES}
_DOMAINS = "/v1/domains/"


class HotReads:
    """Answers the GETs of `ROUTES` in front of FastAPI's exception layer, router and route
    wrapper (a sixth of a one-key look-up's server time), inside the limits layer and the
    access log; errors go through the app's own exception handlers, in the one shape. Other
    methods on these paths go on to the router, where `ROUTES` are mounted too (a 405)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    @staticmethod
    def _route(scope: Scope) -> tuple[HotRoute, str] | None:
        path: str = scope.get("path", "")
        if scope["type"] != "http" or scope["method"] != "GET" or not path.startswith(_DOMAINS):
            return None
        name, _, leaf = path[len(_DOMAINS) :].partition("/")
        route = _BY_LEAF.get(leaf)
        return (route, name) if route is not None and name else None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        found = self._route(scope)
        if found is None:
            await self.app(scope, receive, send)
            return
        scope["route"], scope["path_params"] = found[0], {"name": found[1]}
        request = Request(scope, receive, send)
        try:
            response = await found[0].endpoint(request)
        except Exception as exc:
            response = await _handled(request, exc)
        await response(scope, receive, send)


async def _handled(request: Request, exc: Exception) -> Response:
    """The app's handler for this exception (the nearest class registered)."""
    handlers = request.app.exception_handlers
    handler = next(handlers[cls] for cls in type(exc).__mro__ if cls in handlers)
    return await handler(request, exc)
