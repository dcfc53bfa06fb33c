"""Request and response bodies of the v1 API; requests are strict and reject unknown fields."""

from datetime import UTC, datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PlainSerializer, StringConstraints

from .deltas import TiePolicy, TrajectoryMode
from .keys import Role


def _storable(text: str) -> str:
    """Both databases must be able to store it: PostgreSQL refuses NUL, neither takes a lone
    surrogate (Python's json module lets one through as "\\ud800")."""
    if "\x00" in text:
        raise ValueError("text must not contain NUL characters")
    if not text.isascii():
        try:
            text.encode("utf-8")
        except UnicodeEncodeError:
            raise ValueError("text must be valid Unicode (no lone surrogates)") from None
    return text


Storable = AfterValidator(_storable)
#: Domain and encoder names: a word that is safe in a URL path and a file name.
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$"
MAX_NAME = 128  # the columns are VARCHAR(128)
DomainName = Annotated[str, StringConstraints(min_length=1, max_length=MAX_NAME, pattern=NAME_PATTERN)]
ActionName = Annotated[str, StringConstraints(min_length=1, max_length=64), Storable]
#: Weights and pseudocounts: positive, finite, and small enough that sums stay finite.
MAX_AMOUNT = 1e12
PositiveFloat = Annotated[float, Field(gt=0, le=MAX_AMOUNT, allow_inf_nan=False)]
Label = Annotated[str, StringConstraints(max_length=256), Storable]
PriorMode = Literal["mean", "sample", "alpha"]
MAX_SEED = 2**63 - 1  # a seed is a signed 64-bit integer
MAX_ID = 2**31 - 1  # ids and indices are SQL INTEGER: 32-bit on PostgreSQL
MAX_VERSION = 2**63 - 1  # versions are BIGINT (revision 0007)
#: Contribution tags: at most MAX_TAGS pairs; a key is a word (no ":", which splits "key:value"
#: filters), a value any text without control characters.
MAX_TAGS = 16
TAG_KEY_PATTERN = r"^[A-Za-z0-9_.\-/]{1,64}$"
TAG_VALUE_PATTERN = r"^[^\x00-\x1f\x7f]{1,256}$"
TagKey = Annotated[str, StringConstraints(pattern=TAG_KEY_PATTERN)]
TagValue = Annotated[str, StringConstraints(pattern=TAG_VALUE_PATTERN)]
Tags = Annotated[dict[TagKey, TagValue], Field(max_length=MAX_TAGS)]
#: A tag filter on the wire: "key:value".
TagFilter = Annotated[str, StringConstraints(min_length=3, max_length=321)]
MAX_FILTER_TERMS = 1000  # excluded ids plus tag terms per prior request


def _as_utc(value: datetime) -> datetime:
    """The database keeps naive UTC; answers carry the offset, as RFC 3339 date-times must."""
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


UtcDatetime = Annotated[datetime, AfterValidator(_as_utc)]


def utc_text(value: datetime) -> str:
    """RFC 3339 with "Z", as every timestamp on the wire is; `value` is naive UTC or aware."""
    return f"{_as_naive_utc(value).isoformat()}Z"


def _as_naive_utc(value: datetime) -> datetime:
    return value.astimezone(UTC).replace(tzinfo=None) if value.tzinfo is not None else value


# For documents that are both read and written (exports): naive UTC inside, like the database,
# whatever offset a document came with; RFC 3339 with "Z" on the way out.
NaiveUtcDatetime = Annotated[
    datetime,
    AfterValidator(_as_naive_utc),
    PlainSerializer(utc_text, return_type=str, when_used="json"),
]


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


#: A versioned encoder name, as the client library's encoders spell it ("occ8.v1").
EncoderName = Annotated[str, StringConstraints(min_length=1, max_length=MAX_NAME, pattern=NAME_PATTERN)]


class DomainIn(StrictModel):
    name: DomainName
    actions: list[ActionName] = Field(min_length=2)
    #: alpha0 per action; with neither this nor `pseudocount_total`, a total of 1 (`domains._alpha0`).
    pseudocount: PositiveFloat | list[PositiveFloat] | None = None
    #: Instead of `pseudocount`: a total pseudo-mass (its relation to alpha0: `domains._alpha0`).
    pseudocount_total: PositiveFloat | None = None
    tie_policy: TiePolicy = "split"
    description: Annotated[str, StringConstraints(max_length=4096), Storable] = ""
    #: The encoder the domain's observation keys come from; learners check it.
    encoder: EncoderName | None = None


class DomainOut(BaseModel):
    name: str
    actions: list[str]
    pseudocount: list[float]
    tie_policy: str
    description: str
    encoder: str | None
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


# Export and import: a domain's ledger as one JSON document.
class ExportedContribution(StrictModel):
    uid: Annotated[str, StringConstraints(min_length=1, max_length=32, pattern=r"^[0-9A-Za-z_-]+$")]
    kind: Literal["q_function", "trajectories"]
    label: Label
    weight: PositiveFloat
    n_rows: Annotated[int, Field(ge=1, le=MAX_ID)]
    created_at: NaiveUtcDatetime
    retracted_at: NaiveUtcDatetime | None
    delta: str  # base64 of the delta's npz
    tags: Tags = Field(default_factory=dict)  # exports written before tags existed have none
    #: The versions it was applied and retracted at; exports written before have none, and
    #: their imports number the contributions anew.
    version: Annotated[int, Field(ge=1, le=MAX_VERSION)] | None = None
    retracted_version: Annotated[int, Field(ge=1, le=MAX_VERSION)] | None = None


class ExportDocument(StrictModel):
    format: str
    domain: DomainIn
    contributions: list[ExportedContribution]


class ImportResult(BaseModel):
    domain: str
    imported: int
    already_present: int
    version: int
