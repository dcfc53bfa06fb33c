"""The SDK's public types: what the clients return and the filters they take.

They hold data only; the wire codecs that build them from responses are in `wire.py`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Literal, NotRequired, TypedDict, get_args

import numpy as np

from actionpriors.features import FeatureLayout, Subset

#: The server's names, each defined here only: what a prior query answers, how tied maxima
#: of a Q row share its weight, how a trajectory counts, and how a body or snapshot travels.
PriorMode = Literal["mean", "sample", "alpha"]
TiePolicy = Literal["split", "all", "first"]
TrajectoryMode = Literal["presence", "visits"]
Format = Literal["npz", "json"]
FORMATS: tuple[Format, ...] = get_args(Format)
#: A trajectory step, (observation key, action): `(obs, action)` or `{"obs": ..., "action": ...}`
#: as on the wire; action None ends it.
Step = Sequence[Any] | Mapping[str, Any]
#: Tags to filter by: `{"task": "3"}` or `["task:3", "task:4"]` (the wire's `key:value`).
TagTerms = Mapping[str, str] | Sequence[str]


@dataclass(frozen=True)
class Domain:
    name: str
    actions: list[str]
    pseudocount: list[float]
    tie_policy: TiePolicy
    description: str
    version: int
    n_observations: int
    n_contributions: int
    created_at: datetime
    #: The encoder the domain's observation keys come from, when its creator said (a learner checks it).
    encoder: str | None = None
    #: In versions: the domain's prior reads decay by it, unless a read asks otherwise; None: no decay.
    half_life: float | None = None
    #: The feature layout of its structured keys (`actionpriors.features`); None: opaque keys.
    features: FeatureLayout | None = None


@dataclass(frozen=True)
class Contribution:
    """One ledger entry; `replayed` is True when the server answered a retry from its record."""

    id: int
    domain: str
    kind: str
    label: str
    weight: float
    n_rows: int
    n_cells: int
    version: int
    created_at: datetime
    retracted_at: datetime | None
    retracted_version: int | None
    replayed: bool = False
    tags: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class DomainPage:
    domains: list[Domain]
    next_after: str | None


@dataclass(frozen=True)
class ContributionPage:
    contributions: list[Contribution]
    next_after: int | None


@dataclass(frozen=True)
class Priors:
    """Priors for a batch of observation keys: `priors[i]` is the mean, a sample or alpha for
    `observations[i]` (the wire's field names).

    A query split into chunks is not one atomic read; `version` is then the oldest chunk's.
    """

    domain: str
    version: int
    mode: PriorMode
    actions: list[str]
    observations: list[str]
    priors: np.ndarray
    known: np.ndarray
    #: With exclude, exclude_tags or only_tags: the contribution ids the server left out.
    excluded: list[int] | None = None
    #: A decayed read's half-life in versions (None: the counts undecayed).
    half_life: float | None = None
    #: A decayed read's: per observation, its decayed counts summed (None when undecayed).
    effective_counts: np.ndarray | None = None


class Snapshot(TypedDict):
    """Every known observation's alpha (alpha0 included): what `TablePrior.from_snapshot` takes."""

    domain: str
    version: int
    etag: str
    actions: list[str]
    alpha0: np.ndarray
    observations: list[str]
    alpha: np.ndarray
    excluded: NotRequired[list[int] | None]
    encoder: str | None
    #: A decayed snapshot's half-life, and each observation's decayed counts summed.
    half_life: NotRequired[float | None]
    effective_counts: NotRequired[np.ndarray | None]


@dataclass(frozen=True)
class StoreInfo:
    """What the store is (GET /v1/info): the facts `priorstore serve` prints at start-up."""

    url: str
    docs: str
    version: str
    database: str | None  # None when the key is limited to one domain
    schema_revision: str | None
    schema_head: str | None
    auth: bool
    auth_reason: str
    workers: int
    read_replicas: list[str] = field(default_factory=list)  # empty when the key is limited to one domain


@dataclass(frozen=True)
class ApiKey:
    """An API key's record; `key` holds the secret only in the answer that created it."""

    prefix: str
    role: str
    domain: str | None
    label: str
    created_at: datetime
    revoked_at: datetime | None
    key: str | None = None


@dataclass(frozen=True)
class ImportResult:
    domain: str
    imported: int
    already_present: int
    version: int


def tag_terms(tags: TagTerms | None) -> list[str]:
    if tags is None:
        return []
    if isinstance(tags, Mapping):
        return [f"{key}:{value}" for key, value in tags.items()]
    if isinstance(tags, str):
        raise TypeError("tags must be a mapping or a sequence of 'key:value' strings, not one string")
    return list(tags)


@dataclass(frozen=True)
class LedgerFilter:
    """Which part of the ledger a prior sums: the counts right after `as_of` (default: the
    current version), without the `exclude` ids or anything tagged with one of
    `exclude_tags`, and, when `only_tags` is given, only what carries all of them."""

    as_of: int | None = None
    exclude: tuple[int, ...] = ()
    exclude_tags: tuple[str, ...] = ()
    only_tags: tuple[str, ...] = ()

    @classmethod
    def of(
        cls,
        as_of: int | None = None,
        exclude: Sequence[int] = (),
        exclude_tags: TagTerms | None = None,
        only_tags: TagTerms | None = None,
    ) -> LedgerFilter:
        return cls(
            as_of,
            tuple(int(i) for i in exclude),
            tuple(tag_terms(exclude_tags)),
            tuple(tag_terms(only_tags)),
        )

    def wire(self) -> dict[str, Any]:
        """The request parameters (the same names in a query string and a JSON body)."""
        params: dict[str, Any] = {} if self.as_of is None else {"as_of": int(self.as_of)}
        for name, values in (
            ("exclude", self.exclude),
            ("exclude_tag", self.exclude_tags),
            ("only_tag", self.only_tags),
        ):
            if values:
                params[name] = list(values)
        return params


@dataclass(frozen=True)
class DomainFeatures:
    """`PriorClient.features`: which features of a domain's structured keys its counts depend on
    (the definitions: `actionpriors.features`). ``etag`` revalidates it."""

    domain: str
    version: int
    etag: str
    encoder: str | None
    layout: FeatureLayout
    entropy: float  # bits: the visit-weighted entropy of the prior's mean, every feature kept
    importance: dict[str, float]  # bits per feature, in layout order
    ranking: list[str]  # most important first
    subsets: list[Subset]  # every feature kept, then one fewer each step, down to none
    n_observations: int
    n_unparsed: int
    excluded: list[int] | None = None
    half_life: float | None = None
