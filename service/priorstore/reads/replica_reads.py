"""Which engine answers a prior, snapshot or history read: a replica that has replayed what the
caller needs, else the primary.

A read needs a version when the caller says so (`min_version`, which the SDK sends after its
own writes: read-your-writes), or implies it (`as_of`, or the ETag of a copy it holds: a
replica behind either would answer 422, or hand back an older snapshot than the caller's).
A replica that has not replayed that version is skipped, not waited for; one that fails
(refused or broken connection, a query cancelled by replay) is marked down and the read
goes on to the next, and in the end to the primary. An error a replica gives from the data
(404, 409, 422) may be its lag: the primary answers instead. So a replica never answers older
than asked and never fails a read the primary could answer; the primary alone refuses a
`min_version` it has not reached, with a 409.
"""

from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TypeVar

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError

from ..errors import Conflict, InvalidInput, NotFound
from ..store import domains
from ..store.db import Reader, dbapi_read
from ..store.replicas import ReadEngines
from .inline_reads import small_read

T = TypeVar("T")
#: What a replica may answer only because it is behind: an unknown domain or contribution, an
#: as_of beyond its version, an import it has not seen finish. (A 503, the history lane full,
#: is this process's own and stands.)
LAG_ERRORS = (NotFound, InvalidInput, Conflict)


class VersionNotReached(Conflict):
    """min_version is beyond the domain's version on the primary: the caller counts on a
    write this store does not have (the domain was deleted and re-created, or restored)."""

    error_type = "version_not_reached"


@dataclass(frozen=True)
class Needed:
    """The version a read must see: `min_version` as the caller asked (the primary refuses it
    when beyond its own), and `implied` by the request (a replica behind it is skipped, and the
    primary answers as it would have without replicas)."""

    min_version: int | None = None
    implied: int = 0

    @property
    def version(self) -> int:
        return max(self.min_version or 0, self.implied)


def domain_version(engine: Engine, name: str, reader: Reader = dbapi_read) -> int:
    """The domain's version as this database has it (a replica: as replayed so far)."""
    with reader(engine) as cursor:
        return domains.current_record(engine, cursor, name).version


def check_reached(version: int, min_version: int | None) -> None:
    """Refuse an answer from the primary older than `min_version`: the caller's writes are not here."""
    if min_version is not None and version < min_version:
        raise VersionNotReached(
            f"min_version {min_version} is beyond the domain's version {version}: "
            "was it deleted and re-created, or restored?",
            details={"min_version": min_version, "version": version},
        )


async def check_version(engine: Engine, name: str, min_version: int | None) -> None:
    """`check_reached` for a read whose answer does not show the domain's current version
    (as of a version, filtered, decayed): one more small read."""
    if min_version is not None:
        check_reached(await small_read(engine, 1, domain_version, name), min_version)


async def routed(
    engines: ReadEngines, name: str, needed: Needed, read: Callable[[Engine, int | None], Awaitable[T]]
) -> T:
    """`read(engine, min_version)` on the first replica in turn that is up and has replayed
    `needed`, else on the primary. Only the primary's read is given `min_version`, to check
    against the version it reads (`check_reached`): the live reads see it anyway, so a read
    on the primary costs no extra query."""
    for replica in engines.in_turn():
        try:
            if needed.version and await small_read(replica, 1, domain_version, name) < needed.version:
                continue
            return await read(replica, None)
        except SQLAlchemyError:
            engines.mark_down(replica)
        except LAG_ERRORS:
            break  # maybe the replica's lag (a domain it has not seen yet): the primary decides
    return await read(engines.primary, needed.min_version)
