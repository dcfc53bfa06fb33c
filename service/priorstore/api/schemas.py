"""Request and response bodies of the v1 API; requests are strict and reject unknown fields."""

from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, Field, StringConstraints

from ..counting.deltas import TrajectoryMode
from ..ops.export_format import DomainName, Label, PositiveFloat, StrictModel, Tags
from ..store.api_keys import Role
from ..store.models import MAX_ID, MAX_VERSION

PriorMode = Literal["mean", "sample", "alpha"]
MAX_SEED = 2**63 - 1  # a seed is a signed 64-bit integer
#: A tag filter on the wire: "key:value".
TagFilter = Annotated[str, StringConstraints(min_length=3, max_length=321)]


def _as_utc(value: datetime) -> datetime:
    """The database keeps naive UTC; answers carry the offset, as RFC 3339 date-times must."""
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


UtcDatetime = Annotated[datetime, AfterValidator(_as_utc)]


class DomainOut(BaseModel):
    name: str
    actions: list[str]
    pseudocount: list[float]
    tie_policy: str
    description: str
    encoder: str | None
    half_life: float | None = Field(description="In versions: its prior reads decay by it; null: none.")
    features: dict[str, Any] | None = Field(
        None,
        description="The feature layout of its structured keys ({separator, features}); null: opaque keys.",
    )
    version: int
    n_observations: int
    n_contributions: int
    created_at: UtcDatetime


class DomainList(BaseModel):
    domains: list[DomainOut]
    next_after: str | None = Field(
        None, description="Pass as `after` to get the next page; null on the last page."
    )


class QFunctionIn(StrictModel):
    """A Q-function as columns: `observations` (one key per row) or `keys` + `obs_index`."""

    observations: list[str] | None = None
    keys: list[str] | None = None
    obs_index: list[Annotated[int, Field(ge=0, le=MAX_ID)]] | None = None
    q: list[list[float]]
    weight: PositiveFloat = 1.0
    label: Label = ""
    tags: Tags = Field(default_factory=dict)


class Step(StrictModel):
    obs: str
    action: int | str | None


class TrajectoriesIn(StrictModel):
    trajectories: list[list[Step]]
    mode: TrajectoryMode = "presence"
    weight: PositiveFloat = 1.0
    label: Label = ""
    tags: Tags = Field(default_factory=dict)


class ContributionOut(BaseModel):
    id: int
    domain: str
    kind: str
    label: str
    weight: float
    n_rows: int
    n_cells: int
    version: int
    created_at: UtcDatetime
    retracted_at: UtcDatetime | None
    retracted_version: int | None
    tags: dict[str, str]


class ContributionList(BaseModel):
    contributions: list[ContributionOut]
    next_after: int | None = Field(
        None, description="Pass as `after` to get the next page; null on the last page."
    )


class LedgerFilterIn(StrictModel):
    """Which part of the ledger a prior sums: as of a version, without some contributions."""

    as_of: Annotated[int, Field(ge=0, le=MAX_VERSION)] | None = None
    exclude: list[Annotated[int, Field(ge=0, le=MAX_ID)]] = Field(default_factory=list)
    exclude_tag: list[TagFilter] = Field(default_factory=list)
    only_tag: list[TagFilter] = Field(default_factory=list)


class PriorQueryIn(LedgerFilterIn):
    observations: list[str] = Field(min_length=1)
    mode: PriorMode = "mean"
    seed: Annotated[int, Field(ge=0, lt=MAX_SEED + 1)] | None = None
    #: Checked by `decay.parse_half_life` (so a bad one is refused as the query string's is).
    half_life: float | Literal["inf"] | None = Field(
        None, description='Decay by 2^(-age/H), age in versions (default: the domain\'s); "inf": none.'
    )


class PriorsOut(BaseModel):
    domain: str
    version: int
    mode: str
    actions: list[str]
    observations: list[str]
    priors: list[list[float]]
    known: list[bool]
    excluded: list[int] | None = Field(
        None, description="With exclude, exclude_tag or only_tag: the contributions left out."
    )
    half_life: float | None = Field(None, description="A decayed read's half-life, in versions.")
    effective_counts: list[float] | None = Field(
        None, description="A decayed read's: per observation, its decayed counts summed."
    )


class SnapshotOut(BaseModel):
    domain: str
    version: int
    actions: list[str]
    alpha0: list[float]
    encoder: str | None
    observations: list[str]
    alpha: list[list[float]]
    excluded: list[int] | None = Field(
        None, description="With exclude, exclude_tag or only_tag: the contributions left out."
    )
    half_life: float | None = Field(None, description="A decayed read's half-life, in versions.")
    effective_counts: list[float] | None = Field(
        None, description="A decayed read's: per observation, its decayed counts summed."
    )


class ErrorBody(BaseModel):
    type: str
    message: str
    details: object | None = None


class ErrorOut(BaseModel):
    error: ErrorBody


class Health(BaseModel):
    status: str


class KeyIn(StrictModel):
    role: Role
    domain: DomainName | None = None
    label: Label = ""


class KeyOut(BaseModel):
    prefix: str
    role: str
    domain: str | None
    label: str
    created_at: UtcDatetime
    revoked_at: UtcDatetime | None


class KeyCreated(KeyOut):
    key: str = Field(description="The full key. It is shown once and cannot be recovered.")


class KeyList(BaseModel):
    keys: list[KeyOut]


class InfoOut(BaseModel):
    """What this store is; the same facts `priorstore serve` prints at start-up, no secrets."""

    url: str = Field(description="The base URL this request reached the store at.")
    docs: str = Field(description="The interactive API docs (Swagger UI).")
    version: str = Field(description="The action-priors package version the server runs.")
    database: str | None = Field(
        description="An absolute SQLite path, or postgresql://user@host:port/db; null to a key limited "
        "to one domain."
    )
    schema_revision: str | None = Field(description="The Alembic revision the database is at.")
    schema_head: str | None = Field(description="The newest revision this server knows.")
    auth: bool = Field(description="Whether callers must send an API key.")
    auth_reason: str
    workers: int = Field(description="uvicorn worker processes serving this store.")
    read_replicas: list[str] = Field(
        description="The PostgreSQL streaming replicas reads go to (READ_DATABASE_URL), labelled as "
        "`database` is; empty to a key limited to one domain."
    )


class ImportResult(BaseModel):
    domain: str
    imported: int
    already_present: int
    version: int


class FeatureScore(BaseModel):
    name: str
    importance: float = Field(
        description="Bits: the entropy's rise when this feature alone is marginalised out."
    )


class FeatureSubset(BaseModel):
    kept: list[str]
    entropy: float = Field(
        description="Bits: the visit-weighted entropy of the prior's mean over these features."
    )
    information: float = Field(description="Bits kept: the entropy with no feature, minus this one.")


class FeaturesOut(BaseModel):
    """Which features of a domain's structured keys its counts depend on."""

    domain: str
    version: int
    encoder: str | None
    layout: dict[str, Any]
    entropy: float = Field(
        description="Bits: the visit-weighted entropy of the prior's mean, every feature kept."
    )
    features: list[FeatureScore]
    ranking: list[str] = Field(description="The features, most important first (greedy).")
    subsets: list[FeatureSubset] = Field(
        description="The greedy ranking: every feature kept, then one fewer each."
    )
    n_observations: int = Field(description="Observation keys of the layout with counts.")
    n_unparsed: int = Field(description="Observation keys with counts that are not of the layout (left out).")
    excluded: list[int] | None = None
    half_life: float | None = None
