"""The export file: a domain's ledger as one JSON document, what `priorstore export` writes,
`priorstore import` and `POST /v1/import` read, and `GET .../export` answers.

A file format the store owns, validated with pydantic; its domain (`DomainIn`, the body of
`POST /v1/domains` too) and the field rules it shares with the API's request bodies (names,
labels, tags, amounts) live here, and `api.schemas` builds on them.
"""

from datetime import datetime
from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    StringConstraints,
    model_validator,
)

from ..counting.deltas import MAX_AMOUNT, TiePolicy
from ..reads.decay import MAX_HALF_LIFE
from ..reads.features import MAX_FEATURES, MAX_VALUES, check_layout
from ..reads.ledger_filters import MAX_TAGS, TAG_KEY_PATTERN, TAG_VALUE_PATTERN
from ..store.domains import MAX_NAME, NAME_PATTERN, DomainSpec
from ..store.models import MAX_ID, MAX_VERSION, as_naive_utc, utc_text

EXPORT_FORMAT = "priorstore-export/1"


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


DomainName = Annotated[str, StringConstraints(min_length=1, max_length=MAX_NAME, pattern=NAME_PATTERN)]


ActionName = Annotated[str, StringConstraints(min_length=1, max_length=64), Storable]


PositiveFloat = Annotated[float, Field(gt=0, le=MAX_AMOUNT, allow_inf_nan=False)]


HalfLife = Annotated[float, Field(gt=0, le=MAX_HALF_LIFE, allow_inf_nan=False)]


Label = Annotated[str, StringConstraints(max_length=256), Storable]


TagKey = Annotated[str, StringConstraints(pattern=TAG_KEY_PATTERN)]


TagValue = Annotated[str, StringConstraints(pattern=TAG_VALUE_PATTERN)]


Tags = Annotated[dict[TagKey, TagValue], Field(max_length=MAX_TAGS)]


# For documents that are both read and written (exports): naive UTC inside, like the database,
# whatever offset a document came with; RFC 3339 with "Z" on the way out.
NaiveUtcDatetime = Annotated[
    datetime,
    AfterValidator(as_naive_utc),
    PlainSerializer(utc_text, return_type=str, when_used="json"),
]


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


#: A versioned encoder name, as the client library's encoders spell it ("occ8.v1").
EncoderName = Annotated[str, StringConstraints(min_length=1, max_length=MAX_NAME, pattern=NAME_PATTERN)]


FeatureText = Annotated[str, StringConstraints(min_length=1, max_length=64), Storable]


class FeatureIn(StrictModel):
    name: FeatureText
    values: list[FeatureText] = Field(min_length=1, max_length=MAX_VALUES)


class FeatureLayoutIn(StrictModel):
    """The layout of a structured encoder's keys (`reads.features`): one value per feature,
    in this order, joined by `separator` ("": one character each)."""

    separator: Annotated[str, StringConstraints(max_length=1), Storable] = "."
    features: list[FeatureIn] = Field(min_length=1, max_length=MAX_FEATURES)

    @model_validator(mode="after")
    def _rules(self) -> "FeatureLayoutIn":
        check_layout(self.separator, [f.name for f in self.features], [f.values for f in self.features])
        return self


class DomainIn(StrictModel):
    name: DomainName
    actions: list[ActionName] = Field(min_length=2)
    #: The pseudocount per action; with neither this nor `pseudocount_total`, a total of 1
    #: (`domains._pseudocount`).
    pseudocount: PositiveFloat | list[PositiveFloat] | None = None
    #: Instead of `pseudocount`: a total pseudo-mass (its relation to alpha0: `domains._pseudocount`).
    pseudocount_total: PositiveFloat | None = None
    tie_policy: TiePolicy = "split"
    description: Annotated[str, StringConstraints(max_length=4096), Storable] = ""
    #: The encoder the domain's observation keys come from; learners check it.
    encoder: EncoderName | None = None
    #: In versions: the domain's prior reads decay by it (`reads.decay`); none by default.
    half_life: HalfLife | None = None
    #: The feature layout of the encoder's keys (structured keys); none: opaque keys.
    features: FeatureLayoutIn | None = None

    @model_validator(mode="after")
    def _features_need_an_encoder(self) -> "DomainIn":
        if self.features is not None and self.encoder is None:
            raise ValueError("a feature layout describes an encoder's keys: give the encoder too")
        return self

    def spec(self) -> DomainSpec:
        return DomainSpec(**self.model_dump())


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
