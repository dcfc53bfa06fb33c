"""The dashboard: read-only pages at /ui, served by the store itself.

Each page's URL carries its whole state (domain, version, filters, observation), so a view
can be bookmarked and shared. Pages read through the core functions the API routes call
(domains, contributions, priors, history), never over HTTP, and never write. Access is the
API's: with keys, a page needs one (kept in an HttpOnly, SameSite=Strict cookie by the
sign-in form), and a domain-scoped key sees only its domain; a bad URL gets an error page
with the status the API would give.
"""

import dataclasses
import json
import re
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlencode

import numpy as np
from fastapi import APIRouter, FastAPI, Request, Response
from fastapi.responses import RedirectResponse
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from starlette.concurrency import run_in_threadpool

from ..counting.dirichlet import transform
from ..errors import Forbidden, InvalidInput, NotFound, PriorStoreError, Unauthorized
from ..ops import about
from ..reads import contributions, decay, priors
from ..reads.ledger_filters import MAX_FILTER_TERMS, LedgerFilter, parse_ledger_filter, parse_term
from ..store import domains
from ..store.api_keys import KeyInfo
from ..store.db import make_engine
from ..store.domains import MAX_NAME, NAME_PATTERN
from ..store.ledger import ContributionSummary
from ..store.models import MAX_ID, MAX_VERSION
from ..ui import charts, tables, worlds
from ..ui.keeper import Keeper
from ..ui.tables import TableCache, is_plain
from .payloads import check_query_keys
from .schemas import MAX_SEED

UI = Path(__file__).resolve().parents[1] / "ui"
COOKIE = "priorstore_key"
PAGE_SIZE = 50
ACTIVITY_BARS = 60
MAX_SIGN_IN_BYTES = 4096
#: How long a page waits for a domain's first load before it answers "loading" instead ...
FIRST_VIEW_WAIT = 0.2
#: ... and for a past or filtered read of a domain whose live table is kept.
SLOW_VIEW_WAIT = 1.0
# Only the store's own origin, for everything; no inline script or style anywhere.
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self'; font-src 'self'; "
    "connect-src 'self'; form-action 'self'; frame-ancestors 'none'; base-uri 'none'; object-src 'none'"
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
}

templates = Jinja2Templates(directory=UI / "templates")
templates.env.filters["num"] = lambda x: f"{float(x):.4g}"
templates.env.filters["exact"] = lambda x: repr(float(x))
templates.env.filters["when"] = lambda t: "" if t is None else t.strftime("%Y-%m-%d %H:%M:%S UTC")
router = APIRouter(include_in_schema=False)


def mount(app: FastAPI) -> None:
    """The pages, their static files, and `/` sending a visitor to them."""
    app.state.ui_tables = TableCache()
    inner = app.router.lifespan_context

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[Any]:
        """The app's own lifespan, with the dashboard's keeper running inside it."""
        async with inner(app) as state:
            settings = app.state.settings
            engine = make_engine(settings.database_url, settings.sqlite_busy_timeout_ms, pool_size=1)
            keeper = Keeper(engine, app.state.ui_tables, settings.checkpoint_every, bool(settings.ui_preload))
            keeper.start()
            try:
                yield state
            finally:
                await run_in_threadpool(keeper.stop)
                await run_in_threadpool(app.state.ui_tables.close)
                engine.dispose()

    app.router.lifespan_context = lifespan
    app.mount("/ui/static", StaticFiles(directory=UI / "static"), name="ui-static")
    app.include_router(router)


# -- access -----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Viewer:
    """Who is looking: `key` is None while the store needs no key."""

    key: KeyInfo | None

    def check(self, domain: str) -> None:
        if self.key is not None and not self.key.allows("reader", domain):
            raise Forbidden(f"this key is limited to domain {self.key.domain!r}", details={"domain": domain})

    @property
    def only(self) -> str | None:
        return self.key.domain if self.key is not None else None


def _viewer(request: Request) -> Viewer:
    """The API's rule (`auth.authenticate`), with the key from the sign-in cookie."""
    cache = request.app.state.key_cache
    if not (request.app.state.settings.require_auth or cache.auth_enabled()):
        return Viewer(None)
    key = request.cookies.get(COOKIE)
    if not key:
        raise Unauthorized("this store requires an API key: sign in with one")
    info = cache.lookup(key)
    if info is None:
        raise Unauthorized("the API key is not valid or has been revoked: sign in again")
    return Viewer(info)


# -- reading the URL --------------------------------------------------------------------------


def _int(request: Request, name: str, maximum: int) -> int | None:
    """One integer in 0..maximum, or None when absent or empty (an empty form field); its
    length is checked before `int` (Python refuses 4,301 digits or more)."""
    values = request.query_params.getlist(name)
    if not values or values == [""]:
        return None
    value = values[-1]
    digits = value.isascii() and value.isdigit() and len(value) <= len(str(maximum))
    if len(values) > 1 or not digits or int(value) > maximum:
        raise InvalidInput(f"{name} must be one integer in 0..{maximum}", details={name: value[:40]})
    return int(value)


def _terms(request: Request, name: str) -> list[str]:
    return [t for t in request.query_params.getlist(name)[: MAX_FILTER_TERMS + 1] if t != ""]


def _filter(request: Request) -> LedgerFilter:
    """`as_of`, `exclude_tag` and `only_tag`, checked as the API checks them."""
    return parse_ledger_filter(
        _int(request, "as_of", MAX_VERSION), [], _terms(request, "exclude_tag"), _terms(request, "only_tag")
    )


def _name(request: Request) -> str:
    name: str = request.path_params["name"]
    if len(name) > MAX_NAME or re.fullmatch(NAME_PATTERN, name) is None:
        raise InvalidInput(
            f"a domain name is 1..{MAX_NAME} of [A-Za-z0-9_.-], the first a letter or digit",
            details={"domain": name[:80]},
        )
    return name


def _query(request: Request, **changes: Any) -> str:
    """This page's query string with some parameters changed (None drops one)."""
    params: dict[str, list[str]] = {}
    for key, value in request.query_params.multi_items():
        if value != "":
            params.setdefault(key, []).append(value)
    for key, value in changes.items():
        params.pop(key, None)
        if value is not None:
            params[key] = [str(v) for v in value] if isinstance(value, list) else [str(value)]
    text = urlencode([(k, v) for k, vs in params.items() for v in vs])
    return f"?{text}" if text else ""


def _filter_query(ledger_filter: LedgerFilter) -> str:
    """The query string of a filter, for links to the domain's other pages that keep it."""
    pairs: list[tuple[str, Any]] = [] if ledger_filter.as_of is None else [("as_of", ledger_filter.as_of)]
    pairs += [("exclude_tag", f"{k}:{v}") for k, v in ledger_filter.exclude_tags]
    pairs += [("only_tag", f"{k}:{v}") for k, v in ledger_filter.only_tags]
    return "?" + urlencode(pairs) if pairs else ""


# -- rendering --------------------------------------------------------------------------------


def _render(request: Request, template: str, context: dict[str, Any], status: int = 200) -> Response:
    base = {"viewer": context.pop("viewer", None), "path": request.url.path}
    return templates.TemplateResponse(
        request, template, {**base, **context}, status_code=status, headers=HEADERS
    )


def _error(request: Request, exc: PriorStoreError, viewer: Viewer | None = None) -> Response:
    details = json.dumps(exc.details, indent=1, default=str) if exc.details is not None else ""
    context = {
        "viewer": viewer,
        "status": exc.status_code,
        "error_type": exc.error_type,
        "message": exc.message,
        "details": details,
        "sign_in": exc.status_code == 401,
        "next": request.url.path + (f"?{request.url.query}" if request.url.query else ""),
    }
    return _render(request, "error.html", context, status=exc.status_code)


#: A page's build: its template and the template's context, from the request and its viewer.
Build = Callable[[Request, "Viewer"], tuple[str, dict[str, Any]]]


async def _page(request: Request, build: Any, *args: Any) -> Response:
    """Run a page's reads in the pool; a store error becomes the error page, with its status.
    A form's empty fields are dropped first, by a redirect: the URL to share names only what
    the view sets."""
    pairs = request.query_params.multi_items()
    if any(value == "" for _, value in pairs):
        kept = urlencode([(name, value) for name, value in pairs if value != ""])
        target = request.url.path + (f"?{kept}" if kept else "")
        return RedirectResponse(target, status_code=303, headers=HEADERS)
    viewer = None
    try:
        viewer = await run_in_threadpool(_viewer, request)
        with request.app.state.ui_tables.drawing():
            template, context = await run_in_threadpool(build, request, viewer, *args)
    except PriorStoreError as exc:
        return _error(request, exc, viewer)
    status = context.pop("status", 200)
    return _render(request, template, {"viewer": viewer, **context}, status)


# -- pages ------------------------------------------------------------------------------------


@router.get("/")
async def root() -> Response:
    return RedirectResponse("/ui", status_code=307)


@router.get("/ui")
async def store_page(request: Request) -> Response:
    return await _page(request, _store)


def _store(request: Request, viewer: Viewer) -> tuple[str, dict[str, Any]]:
    state = request.app.state
    search = request.query_params.get("q", "")[:MAX_NAME]
    after = request.query_params.get("after") or None
    if after is not None and (len(after) > MAX_NAME or not after.isprintable()):
        raise InvalidInput("after must be a domain name", details={"after": after[:80]})
    records, next_after = domains.search_page(state.engine, search, after, PAGE_SIZE, viewer.only)
    rows = [
        {"summary": summary, "last_write": last_write}
        for summary, last_write in tables.store_rows(
            state.engine, state.ui_tables, records, state.settings.checkpoint_every
        )
    ]
    facts = about.describe(state.engine, state.settings, state.schema_head)
    return "store.html", {
        "rows": rows,
        "search": search,
        "next": _query(request, after=next_after) if next_after else None,
        "facts": facts,
        "kept_bytes": state.ui_tables.kept_bytes,
        "url": str(request.base_url).rstrip("/"),
    }


@dataclasses.dataclass(frozen=True)
class Current:
    """A domain as it is now: what every domain page's header shows. (Its observations are
    counted by the page's read: counting a million again per version costs a third of a second.)"""

    record: domains.DomainRecord
    n_contributions: int


def _viewed(request: Request, viewer: Viewer) -> tuple[str, LedgerFilter, Current]:
    """The domain a page shows (checked against the viewer's key), its filters, and its record."""
    name = _name(request)
    viewer.check(name)
    return name, _filter(request), _current(request.app.state, name)


def _current(state: Any, name: str) -> Current:
    record = domains.load(state.engine, name)
    _, _, retracted = state.ui_tables.timeline(state.engine, record)
    return Current(record, int(np.count_nonzero(retracted == 0)))


@router.get("/ui/domains/{name}")
async def domain_page(request: Request) -> Response:
    return await _page(request, _loaded, _domain)


def _loaded(request: Request, viewer: Viewer, build: Build) -> tuple[str, dict[str, Any]]:
    """A page whose figures need a big domain's tables: built in the background and, unless
    that is over within FIRST_VIEW_WAIT (the first load of a million observations takes
    seconds) or SLOW_VIEW_WAIT once the live table is kept (a past version whose checkpoints
    are not built yet may take as long), the page says so and reloads itself."""
    name = _name(request)
    viewer.check(name)
    state = request.app.state
    cache: TableCache = state.ui_tables
    record = domains.load(state.engine, name)
    kept = cache.is_kept(record)
    if (kept and is_plain(_filter(request))) or not cache.is_big(state.engine, record):
        return build(request, viewer)
    key = (request.url.path, request.url.query, viewer)
    found = cache.soon(key, lambda: build(request, viewer), SLOW_VIEW_WAIT if kept else FIRST_VIEW_WAIT)
    if found is not None:
        return found
    return "loading.html", {"record": record, "first": not kept, "status": 202}


def _domain(request: Request, viewer: Viewer) -> tuple[str, dict[str, Any]]:
    name, ledger_filter, current = _viewed(request, viewer)
    state = request.app.state
    tables: TableCache = state.ui_tables
    read = tables.figures(state.engine, name, ledger_filter, state.settings.checkpoint_every)
    info = tables.summary(read)
    tag_terms = _terms(request, "tag")
    wanted = [parse_term(t) for t in tag_terms]
    after = _int(request, "after", MAX_ID)
    page = contributions.list_page(state.engine, name, after, PAGE_SIZE, wanted)
    in_read = {c.id: _in_read(c, read.record.version, ledger_filter) for c in page.contributions}
    starts, applied, retracted = _activity(tables, state.engine, current.record)
    entropy_labels = [f"{lo:.1f}" for lo in info.entropy_edges[:-1]]
    count_labels = ["<1"] + [f"{int(lo)}+" for lo in info.count_edges[1:-1]]
    fq = _filter_query(ledger_filter)
    return "domain.html", {
        "domain": current,
        "read": read,
        "ledger_filter": ledger_filter,
        "fq": fq,
        "info": info,
        "ledger": page,
        "in_read": in_read,
        "tag_terms": tag_terms,
        "next": _query(request, after=page.next_after) if page.next_after else None,
        "activity_svg": charts.activity(
            starts, applied, retracted, read.record.version, "contributions per version"
        ),
        "entropy_svg": charts.histogram(
            info.entropy_counts, entropy_labels, "normalised entropy of the means"
        ),
        "counts_svg": charts.histogram(info.count_counts, count_labels, "observations by their total count"),
    }


def _in_read(contribution: ContributionSummary, version: int, ledger_filter: LedgerFilter) -> str:
    """Whether a read at `version` sums the contribution, as `history.read` picks them, or why not."""
    if contribution.version > version:
        return "no: later"
    if contribution.retracted_version is not None and contribution.retracted_version <= version:
        return "no: retracted"
    return "yes" if ledger_filter.keeps(contribution.id, contribution.tags) else "no: filtered out"


def _activity(tables: TableCache, engine: Any, record: domains.DomainRecord) -> tuple[list[int], ...]:
    """Contributions applied and retracted per bucket of versions, from the domain's timeline."""
    bucket = max(1, -(-record.version // ACTIVITY_BARS))
    _, versions, retracted = tables.timeline(engine, record)
    n_bars = -(-record.version // bucket)
    applied = np.bincount((versions - 1) // bucket, minlength=n_bars)
    withdrawn = np.bincount((retracted[retracted > 0] - 1) // bucket, minlength=n_bars)
    starts = list(range(1, record.version + 1, bucket))
    return starts, applied[:n_bars].tolist(), withdrawn[:n_bars].tolist()


def _prior_row(
    request: Request, name: str, ledger_filter: LedgerFilter, key: str, half_life: float | None
) -> tuple[domains.DomainRecord, Any, bool]:
    """One observation's alpha as the API's prior read answers it, and whether it is known
    (decayed by `half_life`: the domain's own for None, as on the API)."""
    state = request.app.state
    every = state.settings.checkpoint_every
    if decay.used_half_life(domains.load(state.engine, name), half_life) is not None:
        read = state.ui_tables.decayed(state.engine, name, ledger_filter, every, half_life)
    elif is_plain(ledger_filter):
        found = priors.query(state.engine, name, [key], "alpha", None)
        return found.record, found.priors[0], bool(found.known[0])
    else:
        read = state.ui_tables.read(state.engine, name, ledger_filter, every)
    counts, known = read.table.lookup([key])
    return read.record, counts[0] + read.record.pseudocount, bool(known[0])


@router.get("/ui/domains/{name}/observations")
async def observation_page(request: Request) -> Response:
    return await _page(request, _observation)


def _observation(request: Request, viewer: Viewer) -> tuple[str, dict[str, Any]]:
    name, ledger_filter, current = _viewed(request, viewer)
    key = request.query_params.get("key")
    seed = _int(request, "seed", MAX_SEED)
    seed = 0 if seed is None else seed
    half_life_text = request.query_params.get("half_life") or None
    half_life = decay.parse_half_life(half_life_text)
    context: dict[str, Any] = {
        "domain": current,
        "ledger_filter": ledger_filter,
        "fq": _filter_query(ledger_filter),
        "key": key,
        "seed": seed,
        "half_life": half_life_text,
        "undecayed": _query(request, half_life="inf"),
    }
    if key is None or key == "":
        return "observation.html", {**context, "row": None}
    check_query_keys([key], request.app.state.limits)  # as the API's prior read checks it
    record, alpha, known = _prior_row(request, name, ledger_filter, key, half_life)
    used = decay.used_half_life(current.record, half_life)
    mean = transform(alpha[None, :], "mean", None)[0]
    sample = transform(alpha[None, :], "sample", seed)[0]
    actions = record.actions
    row = {
        "record": record,
        "known": known,
        "alpha0": record.pseudocount.tolist(),
        "counts": (alpha - record.pseudocount).tolist(),
        "half_life": used,
        "effective": None if used is None else float((alpha - record.pseudocount).sum()),
        "alpha": alpha.tolist(),
        "mean": mean.tolist(),
        "sample": sample.tolist(),
        "mean_svg": charts.bars(mean.tolist(), actions, "mean per action", top=1.0),
        "sample_svg": charts.bars(sample.tolist(), actions, "a Dirichlet sample", top=1.0),
    }
    return "observation.html", {**context, "row": row}


@router.get("/ui/domains/{name}/diff")
async def diff_page(request: Request) -> Response:
    return await _page(request, _loaded, _diff)


def _diff(request: Request, viewer: Viewer) -> tuple[str, dict[str, Any]]:
    name, ledger_filter, current = _viewed(request, viewer)
    state = request.app.state
    tables: TableCache = state.ui_tables
    since = _int(request, "from", MAX_VERSION)
    after_version = ledger_filter.as_of if ledger_filter.as_of is not None else current.record.version
    since = max(0, after_version - 1) if since is None else since
    if since > current.record.version:
        raise InvalidInput(
            f"from {since} is beyond the domain's current version {current.record.version}",
            details={"from": since, "version": current.record.version},
        )
    before_filter = LedgerFilter(as_of=since)
    every = state.settings.checkpoint_every
    before = tables.figures(state.engine, name, before_filter, every)
    after = tables.figures(state.engine, name, ledger_filter, every)
    moved, rows = tables.diff(before, after)
    actions = current.record.actions
    shown = [
        {
            "moved": m,
            "before_svg": charts.bars(m.before, actions, f"mean at version {since}", top=1.0),
            "after_svg": charts.bars(m.after, actions, "mean after", top=1.0),
        }
        for m in rows
    ]
    return "diff.html", {
        "domain": current,
        "ledger_filter": ledger_filter,
        "fq": _filter_query(ledger_filter),
        "since": since,
        "before": before,
        "after": after,
        "n_moved": moved,
        "rows": shown,
    }


@router.get("/ui/domains/{name}/map")
async def map_page(request: Request) -> Response:
    return await _page(request, _map)


def _map(request: Request, viewer: Viewer) -> tuple[str, dict[str, Any]]:
    name, ledger_filter, current = _viewed(request, viewer)
    state = request.app.state
    record = current.record
    ids = worlds.world_ids()
    world_id = request.query_params.get("world") or ids[0]
    seed = _int(request, "seed", 2**32 - 1) or 0
    moves = [a for a in charts.ARROWS if a in record.actions]
    if not moves:
        raise InvalidInput(
            "a map draws the moves N, S, E and W: this domain has none of them",
            details={"actions": record.actions},
        )
    world = worlds.build(world_id, seed, record.encoder or "")
    if is_plain(ledger_filter):
        found = priors.query(state.engine, name, world.keys, "mean", None)
        means, known, version = found.priors, found.known, found.record.version
    else:
        read = state.ui_tables.read(state.engine, name, ledger_filter, state.settings.checkpoint_every)
        counts, known = read.table.lookup(world.keys)
        means, version = transform(counts + read.record.pseudocount, "mean", None), read.record.version
    unseen = {cell for cell, seen in zip(world.cells, known, strict=True) if not seen}
    index = [record.actions.index(m) for m in moves]
    by_cell = {
        cell: {m: float(means[i, j]) for m, j in zip(moves, index, strict=True)}
        for i, cell in enumerate(world.cells)
    }
    return "map.html", {
        "domain": current,
        "ledger_filter": ledger_filter,
        "fq": _filter_query(ledger_filter),
        "world_ids": ids,
        "world": world,
        "version": version,
        "n_known": int(known.sum()),
        "min_arrow": charts.MIN_ARROW,
        "map_svg": charts.grid_map(world.blocked, by_cell, unseen, f"{world_id} seed {seed}"),
    }


# -- signing in -------------------------------------------------------------------------------


def _safe_next(target: str | None) -> str:
    """Only a page of this dashboard: never another site."""
    if target and target.startswith("/ui") and not target.startswith("//"):
        return target
    return "/ui"


@router.get("/ui/sign-in")
async def sign_in_form(request: Request) -> Response:
    return _render(
        request, "sign_in.html", {"next": _safe_next(request.query_params.get("next")), "message": None}
    )


@router.post("/ui/sign-in")
async def sign_in(request: Request) -> Response:
    """Check the key, then keep it in a cookie scripts cannot read and other sites never send."""
    origin = request.headers.get("origin")
    if origin is not None and origin != str(request.base_url).rstrip("/"):
        return _error(
            request, Forbidden("sign in from this store's own pages", details={"origin": origin[:200]})
        )
    body = await request.body()
    if len(body) > MAX_SIGN_IN_BYTES:
        return _error(request, InvalidInput("the sign-in form is too large"))
    form = parse_qs(body.decode("utf-8", errors="replace"))
    key = (form.get("key") or [""])[0].strip()
    target = _safe_next((form.get("next") or [""])[0])
    info = await run_in_threadpool(request.app.state.key_cache.lookup, key) if key else None
    if info is None:
        context = {"next": target, "message": "the API key is not valid or has been revoked"}
        return _render(request, "sign_in.html", context, status=401)
    response = RedirectResponse(target, status_code=303, headers=HEADERS)
    secure = request.url.scheme == "https"
    response.set_cookie(COOKIE, key, httponly=True, samesite="strict", secure=secure, path="/ui")
    return response


@router.post("/ui/sign-out")
async def sign_out(request: Request) -> Response:
    response = RedirectResponse("/ui/sign-in", status_code=303, headers=HEADERS)
    response.delete_cookie(COOKIE, path="/ui", httponly=True, samesite="strict")
    return response


@router.get("/ui/{rest:path}")
async def unknown_page(request: Request) -> Response:
    return _error(
        request, NotFound("no such page of the dashboard", details={"path": request.url.path[:200]})
    )
