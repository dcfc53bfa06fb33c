"""The schema, as typed SQLAlchemy models; Alembic revisions are generated against it."""

from datetime import UTC, datetime
from typing import Any, cast

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Table,
    Text,
    UniqueConstraint,
    false,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    return datetime.now(UTC).replace(tzinfo=None)


MAX_ID = 2**31 - 1  # ids and indices are SQL INTEGER: 32-bit on PostgreSQL


MAX_VERSION = 2**63 - 1  # versions are BIGINT (revision 0007)


def utc_text(value: datetime) -> str:
    """RFC 3339 with "Z", as every timestamp on the wire is; `value` is naive UTC or aware."""
    return f"{as_naive_utc(value).isoformat()}Z"


def as_naive_utc(value: datetime) -> datetime:
    return value.astimezone(UTC).replace(tzinfo=None) if value.tzinfo is not None else value


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Domain(Base):
    """A set of tasks sharing one action set; its counts form one prior."""

    __tablename__ = "domains"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(128), unique=True)
    actions: Mapped[list[str]] = mapped_column(JSON)
    pseudocount: Mapped[list[float]] = mapped_column(JSON)  # alpha0, per action (domains._pseudocount)
    tie_policy: Mapped[str] = mapped_column(String(16))
    description: Mapped[str] = mapped_column(Text, default="")
    encoder: Mapped[str | None] = mapped_column(String(128))  # revision 0004
    # Revision 0009: the half-life in versions its prior reads decay by; NULL: no decay.
    half_life: Mapped[float | None] = mapped_column(Float(precision=53))
    # Revision 0010: the feature layout of its structured keys ({separator, features}); NULL: opaque keys.
    features: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    # Revision 0011: the base version B of its forward-decayed counts (`counts.decayed`), for
    # a domain with a half-life; NULL for one without.
    decay_base: Mapped[int | None] = mapped_column(BigInteger)
    # Revision 0013: whether its writes record their keys (`decay_keys`) and how far back
    # rows may be missing: NULL: not recorded; N: contributions with ids <= N may lack them;
    # 0: complete (always, for a domain with a half-life).
    keys_pending: Mapped[int | None] = mapped_column(BigInteger)
    version: Mapped[int] = mapped_column(BigInteger, default=0)  # revision 0007: BIGINT
    idempotency_key: Mapped[str | None] = mapped_column(String(256), unique=True)
    request_digest: Mapped[str | None] = mapped_column(String(64))
    # Revision 0008: the body a create with an Idempotency-Key answered, which its replays
    # return (`answers`); NULL without a key, and for domains made before 0008.
    answer: Mapped[bytes | None] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    # Revision 0007: the identity of the domain's history, in every ETag and cache key. New
    # with the domain, and whenever its history is rewritten (a restore, an import that keeps
    # an export's versions, a repair of its checkpoints), so no tag ever names two bodies.
    epoch: Mapped[str] = mapped_column(String(32))
    # Revision 0007: an import that keeps an export's versions is under way (or was cut off):
    # the version is already the export's, the ledger not yet complete, so reads refuse.
    importing: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())


class Count(Base):
    """Sparse Dirichlet counts: only non-zero (observation, action) rows are kept."""

    __tablename__ = "counts"
    # Revision 0003: on SQLite the primary key's B-tree is the whole table, and there is no
    # foreign key to domains (checking it per row cost 40% of the insert rate); writes and
    # domains.remove lock the domain row instead, so no count outlives its domain.
    __table_args__ = {"sqlite_with_rowid": False}  # noqa: RUF012

    domain_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    obs_key: Mapped[str] = mapped_column(String(512), primary_key=True)  # the observation key
    action: Mapped[int] = mapped_column(Integer, primary_key=True)
    count: Mapped[float] = mapped_column(Float(precision=53))
    # Revision 0011, for a domain with a half-life H only (NULL otherwise): the forward-decayed
    # count, sum of delta * 2^((v - B)/H) over its live contributions, and a bound on its
    # rounding error (`counting.forward_decay`).
    decayed: Mapped[float | None] = mapped_column(Float(precision=53))
    decayed_slack: Mapped[float | None] = mapped_column(Float(precision=53))


class DecayKey(Base):
    """Revision 0011, for a domain with a half-life (and, since 0013, one a decayed look-up
    asked to index, `Domain.keys_pending`): which contributions (live or retracted) touched
    each observation key, so a decayed read of a few keys that replays the ledger decodes
    only their deltas. Like counts, no foreign key (checked per row); writes
    and `domains.remove` lock the domain row instead."""

    __tablename__ = "decay_keys"
    __table_args__ = {"sqlite_with_rowid": False}  # noqa: RUF012

    domain_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    obs_key: Mapped[str] = mapped_column(String(512), primary_key=True)
    contribution_id: Mapped[int] = mapped_column(Integer, primary_key=True)


class Contribution(Base):
    """The ledger: each applied contribution with the exact delta it added."""

    __tablename__ = "contributions"
    __table_args__ = (
        UniqueConstraint("domain_id", "idempotency_key", name="uq_contributions_domain_key"),
        UniqueConstraint("domain_id", "uid", name="uq_contributions_domain_uid"),
        Index("ix_contributions_domain_id", "domain_id", "id"),
        # Revision 0012: what changed between versions, how many are live, the last write
        # (`ledger.changes`, `n_live`, `last_write`), without a scan of the deltas' rows.
        Index("ix_contributions_domain_version", "domain_id", "version"),
        Index("ix_contributions_domain_retracted_version", "domain_id", "retracted_version"),
        Index("ix_contributions_domain_created_at", "domain_id", "created_at"),
        Index("ix_contributions_domain_retracted_at", "domain_id", "retracted_at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    uid: Mapped[str] = mapped_column(String(32))  # identity across stores: export/import key
    domain_id: Mapped[int] = mapped_column(ForeignKey("domains.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(32))
    label: Mapped[str] = mapped_column(String(256), default="")
    weight: Mapped[float] = mapped_column(Float(precision=53))
    n_rows: Mapped[int] = mapped_column(Integer)
    n_cells: Mapped[int] = mapped_column(Integer)
    idempotency_key: Mapped[str | None] = mapped_column(String(256))
    request_digest: Mapped[str] = mapped_column(String(64))
    delta: Mapped[bytes] = mapped_column(LargeBinary)
    version: Mapped[int] = mapped_column(BigInteger)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    retracted_at: Mapped[datetime | None] = mapped_column(default=None)
    retraction_key: Mapped[str | None] = mapped_column(String(256))
    retracted_version: Mapped[int | None] = mapped_column(BigInteger)
    # Revision 0008: the bodies the contribution and its retraction answered when they carried
    # an Idempotency-Key, which their replays return (`answers`); NULL otherwise.
    answer: Mapped[bytes | None] = mapped_column(LargeBinary)
    retraction_answer: Mapped[bytes | None] = mapped_column(LargeBinary)
    # Revision 0005: a small string-to-string map (task id, encoder, run id...) to filter on.
    tags: Mapped[dict[str, str]] = mapped_column(JSON, default=dict, server_default="{}")


class Checkpoint(Base):
    """The counts of a domain right after one version: where replaying the ledger starts."""

    __tablename__ = "checkpoints"

    domain_id: Mapped[int] = mapped_column(ForeignKey("domains.id", ondelete="CASCADE"), primary_key=True)
    version: Mapped[int] = mapped_column(BigInteger, primary_key=True)
    counts: Mapped[bytes] = mapped_column(LargeBinary)  # a Delta holding every non-zero count
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class ApiKey(Base):
    """An API key: only its hash and a short visible prefix are stored."""

    __tablename__ = "api_keys"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    prefix: Mapped[str] = mapped_column(String(16), index=True)
    key_hash: Mapped[str] = mapped_column(String(128), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    domain: Mapped[str | None] = mapped_column(String(128))
    label: Mapped[str] = mapped_column(String(256), default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(default=None)
    #: The Idempotency-Key of the request that made this key: a retry replaces it.
    idempotency_key: Mapped[str | None] = mapped_column(String(256), unique=True)
    request_digest: Mapped[str | None] = mapped_column(String(64))


# Table handles for Core queries, each used by the one module that owns its table (domains,
# ledger, checkpoints, keys); `counts` owns the counts table with SQL of its own.
domains_table = cast(Table, Domain.__table__)
contributions_table = cast(Table, Contribution.__table__)
api_keys_table = cast(Table, ApiKey.__table__)
checkpoints_table = cast(Table, Checkpoint.__table__)
