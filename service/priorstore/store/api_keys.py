"""API keys: shown once at creation, stored as a SHA-256 hash beside a short visible prefix.

Keys are 256-bit random tokens, so a fast hash is enough: nothing can be guessed from it.
"""

import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Literal, get_args

from sqlalchemy import Connection, Engine, exists, func, insert, select, update
from sqlalchemy.exc import IntegrityError

from ..errors import IdempotencyKeyReused, InvalidInput, NotFound
from .db import write_transaction
from .idempotency import request_digest
from .models import api_keys_table, utcnow

#: Key roles, each allowing what the ones before it do.
Role = Literal["reader", "writer", "admin"]
ROLES: tuple[str, ...] = get_args(Role)
KEY_PREFIX = "ps_"
PREFIX_LENGTH = 8
_PREFIX = re.compile(f"[0-9a-f]{{{PREFIX_LENGTH}}}")
TWIN_ATTEMPTS = 32  # tries of one creation against concurrent twins of its Idempotency-Key


@dataclass(frozen=True)
class KeyInfo:
    prefix: str
    role: str
    domain: str | None
    label: str
    created_at: datetime
    revoked_at: datetime | None

    def allows(self, role: str, domain: str | None) -> bool:
        """Whether this key has at least `role`, on `domain` when the request names one."""
        if ROLES.index(self.role) < ROLES.index(role):
            return False
        return self.domain is None or domain is None or domain == self.domain


def key_hash(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def _info(row: Any) -> KeyInfo:
    return KeyInfo(row.prefix, row.role, row.domain, row.label, row.created_at, row.revoked_at)


def create(
    engine: Engine,
    role: str,
    domain: str | None = None,
    label: str = "",
    idempotency_key: str | None = None,
) -> tuple[str, KeyInfo]:
    """Make a key; the full key is returned here and never again.

    A retry with the same Idempotency-Key cannot be shown the first secret (only its hash is
    kept), so it revokes the key the first attempt made and answers with a new one: a
    retried creation leaves one live key, whose secret the caller has.
    """
    if role not in ROLES:
        raise InvalidInput(f"role must be one of {', '.join(ROLES)}", details={"role": role})
    digest = request_digest(role, domain or "", label) if idempotency_key else None
    prefix = secrets.token_hex(PREFIX_LENGTH // 2)
    key = f"{KEY_PREFIX}{prefix}_{secrets.token_urlsafe(32)}"
    values = {"prefix": prefix, "key_hash": key_hash(key), "role": role, "domain": domain, "label": label}
    values |= {"idempotency_key": idempotency_key, "request_digest": digest}
    for _ in range(TWIN_ATTEMPTS - 1):
        try:
            return key, _insert(engine, values)
        except IntegrityError:
            if not idempotency_key:
                raise
            # A concurrent twin took the Idempotency-Key first: replace its key. On PostgreSQL
            # twins that waited on the same row lock lose to each other one at a time.
    return key, _insert(engine, values)


def _insert(engine: Engine, values: dict[str, Any]) -> KeyInfo:
    with write_transaction(engine) as conn:
        if values["idempotency_key"]:
            _retire_earlier(conn, values["idempotency_key"], values["request_digest"])
        conn.execute(insert(api_keys_table).values(**values))
        return _info(
            conn.execute(select(api_keys_table).where(api_keys_table.c.prefix == values["prefix"])).one()
        )


def _retire_earlier(conn: Connection, idempotency_key: str, digest: str | None) -> None:
    """Revoke the key an earlier attempt of this request made, and take its Idempotency-Key."""
    earlier = api_keys_table.c.idempotency_key == idempotency_key
    row = conn.execute(select(api_keys_table.c.request_digest).where(earlier).with_for_update()).first()
    if row is None:
        return
    if row.request_digest != digest:
        raise IdempotencyKeyReused("this Idempotency-Key was used for a different request")
    revoked = func.coalesce(api_keys_table.c.revoked_at, utcnow())
    conn.execute(update(api_keys_table).where(earlier).values(revoked_at=revoked, idempotency_key=None))


def list_all(engine: Engine) -> list[KeyInfo]:
    with engine.connect() as conn:
        return [_info(row) for row in conn.execute(select(api_keys_table).order_by(api_keys_table.c.id))]


def revoke(engine: Engine, prefix: str) -> KeyInfo:
    if not _PREFIX.fullmatch(prefix):  # not one `create` makes (and PostgreSQL refuses a NUL)
        raise NotFound(f"no key with prefix {prefix[:40]!r}")
    with write_transaction(engine) as conn:
        row = conn.execute(select(api_keys_table).where(api_keys_table.c.prefix == prefix)).first()
        if row is None:
            raise NotFound(f"no key with prefix {prefix!r}")
        if row.revoked_at is None:
            conn.execute(
                update(api_keys_table).where(api_keys_table.c.prefix == prefix).values(revoked_at=utcnow())
            )
        return _info(conn.execute(select(api_keys_table).where(api_keys_table.c.prefix == prefix)).one())


def lookup(engine: Engine, key: str) -> KeyInfo | None:
    """The live key matching `key`, compared in constant time."""
    parts = key.split("_")
    if len(parts) < 3 or not key.startswith(KEY_PREFIX):
        return None
    digest = key_hash(key)
    with engine.connect() as conn:
        rows = conn.execute(
            select(api_keys_table).where(
                api_keys_table.c.prefix == parts[1], api_keys_table.c.revoked_at.is_(None)
            )
        ).all()
    match = None
    for row in rows:
        if hmac.compare_digest(row.key_hash, digest):
            match = _info(row)
    return match


def any_key_created(engine: Engine) -> bool:
    """Auth stays on once a key has existed: revoking the last key must not open the store."""
    with engine.connect() as conn:
        return bool(conn.execute(select(exists().where(api_keys_table.c.id.is_not(None)))).scalar())


def admin_exists(engine: Engine) -> bool:
    """Whether a live admin key for every domain exists: the key that can manage the others."""
    live_admin = (
        (api_keys_table.c.role == "admin")
        & api_keys_table.c.domain.is_(None)
        & api_keys_table.c.revoked_at.is_(None)
    )
    with engine.connect() as conn:
        return bool(conn.execute(select(exists().where(live_admin))).scalar())
