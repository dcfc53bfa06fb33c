"""Feature importance of a domain's structured keys, from its counts over any part of the ledger.

A domain may record the feature layout of its keys (`{separator, features: [{name, values}]}`):
a key is `f"{encoder}:{body}"`, the body the features' values in order, joined by the
separator (`""`: one character each). A feature's importance is how much the visit-weighted
entropy (bits) of the prior's mean, alpha0 + counts normalised per key, weighted by the key's
counts, rises when that feature is marginalised out (the counts of the keys that differ only
in it summed); the ranking drops, greedily, the feature whose loss raises the entropy least,
and lists each subset kept with the information it keeps (the entropy with every feature
marginalised out, minus its own).

The client library computes the same for a local table (`actionpriors.features`); the two
packages never import each other, so the few lines of math are written on each side, and a
test holds them to the same answers.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import Engine

from ..errors import Conflict
from ..store import domains
from ..store.domains import DomainRecord
from . import decay, history
from .ledger_filters import LedgerFilter

MAX_FEATURES = 256
MAX_VALUES = 1024


class NotStructured(Conflict):
    """The domain records no feature layout: its keys are opaque strings."""

    error_type = "not_structured"


def check_layout(separator: str, names: Sequence[str], values: Sequence[Sequence[str]]) -> None:
    """A layout's rules (a ValueError names the first broken one): distinct feature names,
    distinct non-empty values without the separator, one character each with separator ''."""
    if len(set(names)) != len(names):
        raise ValueError("feature names must be distinct")
    for name, options in zip(names, values, strict=True):
        if len(set(options)) != len(options):
            raise ValueError(f"feature {name!r}: values must be distinct")
        if separator and any(separator in v for v in options):
            raise ValueError(f"feature {name!r}: a value contains the separator {separator!r}")
        if not separator and any(len(v) != 1 for v in options):
            raise ValueError(f"feature {name!r}: with separator '' every value is one character")


@dataclass(frozen=True)
class Importance:
    record: DomainRecord  # as of the read, version included
    names: list[str]
    importance: list[float]
    entropy: float
    ranking: list[str]  # most important first
    subsets: list[tuple[list[str], float, float]]  # (kept, entropy, information), all kept first
    n_keys: int
    n_unparsed: int
    excluded: list[int] | None
    half_life: float | None


def read(
    engine: Engine,
    domain_name: str,
    ledger_filter: LedgerFilter,
    every: int,
    half_life: float | None = decay.NO_DECAY,
) -> Importance:
    """The importance of each feature of the domain's layout in its counts over the ledger
    the filter picks (`history.read`), decayed as a prior read would be."""
    layout_of(domains.load(engine, domain_name))  # refused before any replay
    past = history.read(engine, domain_name, ledger_filter, every, half_life)
    layout = layout_of(past.record)
    names = [feature["name"] for feature in layout["features"]]
    codes, counts, unparsed = _parsed(layout, past.table.keys.tolist(), past.table.counts)
    alpha0 = past.record.pseudocount
    every_column = list(range(len(names)))
    full = _entropy(codes, counts, alpha0, every_column)
    rises = [
        _entropy(codes, counts, alpha0, [c for c in every_column if c != f]) - full for f in every_column
    ]
    kept, steps, dropped = list(every_column), [(list(every_column), full)], []
    while kept:
        entropy, least = min((_entropy(codes, counts, alpha0, [c for c in kept if c != f]), f) for f in kept)
        kept.remove(least)
        dropped.append(least)
        steps.append((list(kept), entropy))
    none = steps[-1][1]
    return Importance(
        record=past.record,
        names=names,
        importance=rises,
        entropy=full,
        ranking=[names[f] for f in reversed(dropped)],
        subsets=[([names[c] for c in s], h, none - h) for s, h in steps],
        n_keys=int(codes.shape[0]),
        n_unparsed=unparsed,
        excluded=past.excluded,
        half_life=past.half_life,
    )


def layout_of(record: DomainRecord) -> dict[str, Any]:
    if record.features is None:
        raise NotStructured(
            f"domain {record.name!r} records no feature layout (it was created without `features`): "
            "its keys cannot be split into features",
            details={"domain": record.name, "encoder": record.encoder},
        )
    return record.features


def _parsed(
    layout: dict[str, Any], keys: list[str], counts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Value indices (N x F) and counts of the keys of the layout; how many were not of it."""
    separator = layout["separator"]
    index = [{v: j for j, v in enumerate(f["values"])} for f in layout["features"]]
    codes, rows, unparsed = [], [], 0
    for i, key in enumerate(keys):
        body = key.partition(":")[2]
        parts = body.split(separator) if separator else list(body)
        try:
            if len(parts) != len(index):
                raise KeyError(key)
            codes.append([index[f][p] for f, p in enumerate(parts)])
            rows.append(i)
        except KeyError:
            unparsed += 1
    return np.array(codes, dtype=np.int64).reshape(len(rows), len(index)), counts[rows], unparsed


def _entropy(codes: np.ndarray, counts: np.ndarray, alpha0: np.ndarray, kept: list[int]) -> float:
    """The visit-weighted entropy (bits) of the prior's mean over the keys grouped by `kept`."""
    group = np.zeros(codes.shape[0], dtype=np.int64)
    for column in kept:
        _, group = np.unique(
            group * (int(codes[:, column].max(initial=0)) + 1) + codes[:, column], return_inverse=True
        )
        group = group.reshape(-1)
    summed = np.zeros((int(group.max(initial=-1)) + 1, counts.shape[1]))
    np.add.at(summed, group, counts)
    weight = summed.sum(axis=1)
    if weight.sum() <= 0:
        return 0.0
    mean = (summed + alpha0) / (summed + alpha0).sum(axis=1, keepdims=True)
    entropy = -(mean * np.log2(mean, where=mean > 0, out=np.zeros_like(mean))).sum(axis=1)
    return float((weight * entropy).sum() / weight.sum())
