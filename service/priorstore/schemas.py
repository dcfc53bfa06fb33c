"""Request and response bodies of the v1 API; requests are strict and reject unknown fields."""

from datetime import UTC, datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PlainSerializer, StringConstraints

DomainName = Annotated[
    str, StringConstraints(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
]
ActionName = Annotated[str, StringConstraints(min_length=1, max_length=64)]
#: Weights and pseudocounts: positive, finite, and small enough that sums stay finite.
MAX_AMOUNT = 1e12
PositiveFloat = Annotated[float, Field(gt=0, le=MAX_AMOUNT, allow_inf_nan=False)]
Label = Annotated[str, StringConstraints(max_length=256)]
PriorMode = Literal["mean", "sample", "alpha"]
MAX_ID = 2**31 - 1  # ids and indices are SQL INTEGER: 32-bit on PostgreSQL


def _as_utc(value: datetime) -> datetime:
    """The database keeps naive UTC; answers carry the offset, as RFC 3339 date-times must."""
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


UtcDatetime = Annotated[datetime, AfterValidator(_as_utc)]


def _as_naive_utc(value: datetime) -> datetime:
    return value.astimezone(UTC).replace(tzinfo=None) if value.tzinfo is not None else value


# For documents that are both read and written (exports): naive UTC inside, like the database,
# whatever offset a document came with; RFC 3339 with "Z" on the way out.
NaiveUtcDatetime = Annotated[
    datetime,
    AfterValidator(_as_naive_utc),
    PlainSerializer(lambda value: f"{value.isoformat()}Z", return_type=str, when_used="json"),
]


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


#: A versioned encoder name, as the client library's encoders spell it ("occ8.v1").
EncoderName = Annotated[
    str, StringConstraints(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
]


class DomainIn(StrictModel):
    name: DomainName
    actions: list[ActionName] = Field(min_length=2)
    pseudocount: PositiveFloat | list[PositiveFloat] = 1.0
    #: Instead of `pseudocount`: a total pseudo-mass, stored as total / A per action.
    pseudocount_total: PositiveFloat | None = None
    tie_policy: Literal["split", "all", "first"] = "split"
    description: Annotated[str, StringConstraints(max_length=4096)] = ""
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


class QFunctionIn(StrictModel):
    """A Q-function as columns: `observations` (one key per row) or `keys` + `obs_index`."""

    observations: list[str] | None = None
    keys: list[str] | None = None
    obs_index: list[Annotated[int, Field(ge=0, le=MAX_ID)]] | None = None
    q: list[list[float]]
    weight: PositiveFloat = 1.0
    label: Label = ""


class Step(StrictModel):
    obs: str
    action: int | str | None


class TrajectoriesIn(StrictModel):
    trajectories: list[list[Step]]
    mode: Literal["presence", "visits"] = "presence"
    weight: PositiveFloat = 1.0
    label: Label = ""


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


class ContributionList(BaseModel):
    contributions: list[ContributionOut]
    next_after: int | None = Field(
        None, description="Pass as `after` to get the next page; null on the last page."
    )


class PriorQueryIn(StrictModel):
    observations: list[str] = Field(min_length=1)
    mode: PriorMode = "mean"
    seed: Annotated[int, Field(ge=0, lt=2**63)] | None = None


class PriorsOut(BaseModel):
    domain: str
    version: int
    mode: str
    actions: list[str]
    observations: list[str]
    priors: list[list[float]]
    known: list[bool]


class SnapshotOut(BaseModel):
    domain: str
    version: int
    actions: list[str]
    alpha0: list[float]
    encoder: str | None
    observations: list[str]
    alpha: list[list[float]]


class ErrorBody(BaseModel):
    type: str
    message: str
    details: object | None = None


class ErrorOut(BaseModel):
    error: ErrorBody


class Health(BaseModel):
    status: str
    detail: str | None = None


class KeyIn(StrictModel):
    role: Literal["reader", "writer", "admin"]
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
