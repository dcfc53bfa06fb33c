"""Structured observation keys: an encoder's features, and which of them a prior needs.

A structured key holds one value per feature: ``f"{encoder}:{body}"`` where ``body`` is the
features' values, in the layout's order, joined by its ``separator`` (``""``: each value is
one character, as ``occ8.v1:01100010``). Counts can then be marginalised over a feature (its
counts summed over its values), which gives

- each feature's *importance*: how much the visit-weighted entropy of the prior's mean rises
  when the feature is marginalised out (Rosman and Ramamoorthy, 2014-2015), and a greedy
  ranking of feature subsets by the information they keep (`importance`);
- *back-off*: a key's counts read against those of the keys that agree with it on the most
  important features (`Marginals`), level by level, each blended with the other keys of
  the next coarser one by a strength fitted per level (empirical Bayes), as n-gram models
  smooth.

The store computes the same numbers for `GET /v1/domains/{name}/features` (its
``reads.features``): the client and the service never import each other, so this math is
written once on each side, and a test holds the two to the same answers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

MAX_FEATURES = 256
MAX_VALUES = 1024


@dataclass(frozen=True)
class Feature:
    name: str
    values: tuple[str, ...]


@dataclass(frozen=True)
class FeatureLayout:
    """The features of an encoder's keys, in the order their values appear in a key."""

    features: tuple[Feature, ...]
    separator: str = "."

    def __post_init__(self) -> None:
        if not 1 <= len(self.features) <= MAX_FEATURES:
            raise ValueError(f"a layout has 1 to {MAX_FEATURES} features")
        if len(self.separator) > 1:
            raise ValueError("the separator is one character, or '' for one-character values")
        if len({f.name for f in self.features}) != len(self.features):
            raise ValueError("feature names must be distinct")
        for feature in self.features:
            values = feature.values
            if not 1 <= len(values) <= MAX_VALUES or len(set(values)) != len(values):
                raise ValueError(f"feature {feature.name!r} needs 1 to {MAX_VALUES} distinct values")
            if any(not v or (self.separator and self.separator in v) for v in values):
                raise ValueError(f"feature {feature.name!r}: a value is non-empty, without the separator")
            if not self.separator and any(len(v) != 1 for v in values):
                raise ValueError("with separator '' every value is one character")

    @classmethod
    def of(cls, features: Sequence[tuple[str, Sequence[object]]], separator: str = ".") -> FeatureLayout:
        """From ``(name, values)`` pairs; values are written as ``str(value)`` in keys."""
        return cls(tuple(Feature(name, tuple(map(str, values))) for name, values in features), separator)

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.features]

    def body(self, values: Sequence[object]) -> str:
        """A key's body (after ``"name:"``) for one value per feature."""
        if len(values) != len(self.features):
            raise ValueError(f"a key of this layout has {len(self.features)} values, not {len(values)}")
        return self.separator.join(map(str, values))

    def parse(self, key: str) -> tuple[int, ...] | None:
        """Each feature's value index in ``key`` (``"name:body"``), or None if it is not of this layout."""
        body = key.partition(":")[2]
        parts = body.split(self.separator) if self.separator else list(body)
        if len(parts) != len(self.features):
            return None
        try:
            return tuple(self._index[i][p] for i, p in enumerate(parts))
        except KeyError:
            return None

    @property
    def _index(self) -> list[dict[str, int]]:
        cached: list[dict[str, int]] | None = self.__dict__.get("_value_index")
        if cached is None:
            cached = [{v: j for j, v in enumerate(f.values)} for f in self.features]
            object.__setattr__(self, "_value_index", cached)
        return cached

    def to_wire(self) -> dict[str, Any]:
        """The layout as a domain records it (`POST /v1/domains` ``features``)."""
        return {
            "separator": self.separator,
            "features": [{"name": f.name, "values": list(f.values)} for f in self.features],
        }

    @classmethod
    def from_wire(cls, data: Mapping[str, Any]) -> FeatureLayout:
        features = tuple(Feature(f["name"], tuple(f["values"])) for f in data["features"])
        return cls(features, data.get("separator", "."))


@dataclass(frozen=True)
class Subset:
    """One step of the greedy ranking: the features kept, the visit-weighted entropy (bits)
    of the prior's mean with the others marginalised out, and the information they keep
    (the entropy with every feature marginalised out, minus that)."""

    kept: tuple[str, ...]
    entropy: float
    information: float


@dataclass(frozen=True)
class FeatureImportance:
    """`importance` of a table: per feature (layout order) and the greedy ranking."""

    names: list[str]
    importance: list[float]  # bits: the entropy's rise when that feature alone is marginalised out
    entropy: float  # bits, with every feature kept
    ranking: list[str]  # most important first: the reverse of the greedy drop order
    subsets: list[Subset]  # all features kept, then one fewer each step, down to none
    n_keys: int  # the keys of the layout that have counts
    n_unparsed: int  # keys with counts that are not of the layout (left out)


def parsed_table(
    layout: FeatureLayout, keys: Sequence[str], counts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """The value indices (N x F) and counts of the keys of the layout that have counts, and how
    many keys with counts were not of it."""
    counts = np.asarray(counts, dtype=np.float64)
    codes, rows, unparsed = [], [], 0
    for i, key in enumerate(keys):
        if not counts[i].any():
            continue
        parsed = layout.parse(str(key))
        if parsed is None:
            unparsed += 1
        else:
            codes.append(parsed)
            rows.append(i)
    n_features = len(layout.features)
    value_codes = np.array(codes, dtype=np.int64).reshape(len(codes), n_features)
    return value_codes, counts[rows].reshape(len(rows), counts.shape[1]), unparsed


def group_of(codes: np.ndarray, columns: Sequence[int]) -> tuple[np.ndarray, int]:
    """Each row's group among the rows that agree on ``columns``, and the number of groups."""
    group = np.zeros(codes.shape[0], dtype=np.int64)
    n_groups = 1 if codes.shape[0] else 0
    for column in columns:
        combined = group * (int(codes[:, column].max(initial=0)) + 1) + codes[:, column]
        _, group = np.unique(combined, return_inverse=True)
        group = group.reshape(-1)
        n_groups = int(group.max(initial=-1)) + 1
    return group, n_groups


def weighted_entropy(codes: np.ndarray, counts: np.ndarray, alpha0: np.ndarray, kept: Sequence[int]) -> float:
    """The visit-weighted entropy (bits) of the prior's mean over the keys grouped by ``kept``."""
    group, n_groups = group_of(codes, kept)
    summed = np.zeros((n_groups, counts.shape[1]))
    np.add.at(summed, group, counts)
    weight = summed.sum(axis=1)
    if weight.sum() <= 0:
        return 0.0
    alpha = summed + alpha0
    mean = alpha / alpha.sum(axis=1, keepdims=True)
    entropy = -(mean * np.log2(mean, where=mean > 0, out=np.zeros_like(mean))).sum(axis=1)
    return float((weight * entropy).sum() / weight.sum())


def importance(
    layout: FeatureLayout, keys: Sequence[str], counts: np.ndarray, alpha0: np.ndarray | Sequence[float]
) -> FeatureImportance:
    """Each feature's importance and the greedy ranking, from counts (without alpha0) per key.

    Each step drops the feature whose marginalisation raises the entropy least. A negative
    importance means a feature tells nothing: pooling its values only lets the counts
    outweigh alpha0 more."""
    codes, table, unparsed = parsed_table(layout, keys, counts)
    a0 = np.broadcast_to(np.asarray(alpha0, dtype=np.float64), (table.shape[1],))
    every = list(range(len(layout.features)))
    full = weighted_entropy(codes, table, a0, every)
    rises = [weighted_entropy(codes, table, a0, [c for c in every if c != f]) - full for f in every]
    kept, steps, dropped = list(every), [(tuple(every), full)], []
    while kept:
        trials = [(weighted_entropy(codes, table, a0, [c for c in kept if c != f]), f) for f in kept]
        entropy, least = min(trials)
        kept.remove(least)
        dropped.append(least)
        steps.append((tuple(kept), entropy))
    none = steps[-1][1]
    names = layout.names
    return FeatureImportance(
        names=names,
        importance=rises,
        entropy=full,
        ranking=[names[f] for f in reversed(dropped)],
        subsets=[Subset(tuple(names[c] for c in s), h, none - h) for s, h in steps],
        n_keys=int(codes.shape[0]),
        n_unparsed=unparsed,
    )


def backoff_order(
    layout: FeatureLayout, keys: Sequence[str], counts: np.ndarray, alpha0: np.ndarray | Sequence[float]
) -> list[str]:
    """The features most important first, for back-off: chosen forwards, each step adding
    the feature that, with those already chosen, leaves the lowest visit-weighted entropy.

    `importance`'s ranking drops features backwards from all of them, where a rich layout's
    keys are sparse and alpha0 dominates their means: there pooling any feature lowers the
    entropy by itself, and a cell the moves enter can rank below far ones. Chosen forwards,
    the first features are picked where their groups are full, so the levels back-off
    keeps longest are the ones the counts measure best."""
    codes, table, _ = parsed_table(layout, keys, counts)
    a0 = np.broadcast_to(np.asarray(alpha0, dtype=np.float64), (table.shape[1],))
    chosen: list[int] = []
    rest = list(range(len(layout.features)))
    while rest:
        _, best = min((weighted_entropy(codes, table, a0, [*chosen, f]), f) for f in rest)
        chosen.append(best)
        rest.remove(best)
    return [layout.names[f] for f in chosen]


#: The concentrations `fitted_strength` chooses among: 1/4 to 4096 counts, 4 steps per doubling.
STRENGTHS = np.geomspace(0.25, 4096.0, 57)


def log_gamma(x: np.ndarray) -> np.ndarray:
    """log Gamma(x) for x > 0: Stirling's series after raising x by 8 (error below 1e-10),
    so the client needs no scipy."""
    shift = np.zeros_like(x)
    for i in range(8):
        shift += np.log(x + i)
    z = x + 8.0
    series = 1 / (12 * z) - 1 / (360 * z**3) + 1 / (1260 * z**5)
    return (z - 0.5) * np.log(z) - z + 0.5 * np.log(2 * np.pi) + series - shift


def fitted_strength(counts: np.ndarray, mean: np.ndarray, alpha0: np.ndarray) -> float:
    """The concentration s (of `STRENGTHS`) under which the groups' counts are likeliest when
    each group's are Dirichlet-multinomial with parameters alpha0 + s * its ``mean`` (rows:
    groups; empirical Bayes, as MacKay and Peto fit an n-gram model's back-off weights).

    A large s says the groups follow ``mean`` (the feature that splits them tells nothing),
    a small one that each group's counts are its own. The counts are treated as independent
    draws: those one task contributes to a key are not, so a split a single task explains
    looks more real than it is (the store's snapshot has no per-task counts to tell)."""
    group, action = np.nonzero(counts)  # actions without counts add nothing to the evidence
    a = alpha0[action] + STRENGTHS[:, None] * mean[group, action]  # [strength, (group, action)]
    total = alpha0.sum() + STRENGTHS[:, None] * mean.sum(axis=1)  # [strength, group]
    n = counts.sum(axis=1)
    evidence = (log_gamma(a + counts[group, action]) - log_gamma(a)).sum(axis=1)
    evidence += (log_gamma(total) - log_gamma(total + n)).sum(axis=1)
    return float(STRENGTHS[int(np.argmax(evidence))])


class Marginals:
    """Back-off counts: for each level L (0..F), the counts of the keys summed over the L least
    important features, so a key is answered by the keys that agree with it on the F - L most
    important ones (level 0: the key itself; level F: every key of the layout).

    A group of keys at a level is read against the mean of the other keys of its parent (the
    group one level coarser, which agree with it on one feature fewer), their mean weighted
    as s counts, the group's own counts plus alpha0 on top, and so on up to every key pooled
    (interpolated back-off, as n-gram models smooth). s is fitted per level from the table
    (`fitted_strength`), or given (``strength``): a level whose extra feature says nothing
    about the action gets a large s and answers as its parent, one whose feature decides the
    action a small s and answers from its own counts. With one fixed s for every level, a
    5x5 view's keys split by far cells that did not matter kept too much of their few counts."""

    def __init__(
        self,
        layout: FeatureLayout,
        ranking: Sequence[str],
        keys: Sequence[str],
        counts: np.ndarray,
        alpha0: np.ndarray,
        strength: float | None = None,
    ) -> None:
        if sorted(ranking) != sorted(layout.names):
            raise ValueError("the ranking must name each feature of the layout once")
        self.layout = layout
        position = {name: i for i, name in enumerate(layout.names)}
        order = [position[name] for name in ranking]
        codes, table, _ = parsed_table(layout, keys, counts)
        a0 = np.broadcast_to(np.asarray(alpha0, dtype=np.float64), (table.shape[1],))
        #: Per level 0..F: the strength its groups were blended with (None: the coarsest, or a
        #: level where each group is alone in its parent, so none was blended there).
        self.strengths: list[float | None] = [None] * (len(order) + 1)
        #: Per level 0..F: the layout columns kept, and by their values the blended Dirichlet
        #: parameters and the counts.
        self.levels: list[tuple[list[int], dict[tuple[int, ...], tuple[np.ndarray, float]]]] = []
        parent_alpha: np.ndarray | None = None  # the level just done, and each row's group in it
        parent_group = np.zeros(0, dtype=np.int64)
        for level in range(len(order), -1, -1):  # coarsest first: each level reads its parent
            columns = sorted(order[: len(order) - level])
            group, n_groups = group_of(codes, columns)
            summed = np.zeros((n_groups, table.shape[1]))
            np.add.at(summed, group, table)
            first = np.zeros(n_groups, dtype=np.int64)
            first[group] = np.arange(len(group))  # a row of each group: they agree on `columns`
            if parent_alpha is None:
                alpha = summed + a0
            else:
                parent = parent_group[first]
                others = parent_alpha[parent] - summed  # the parent without the group's counts
                split = np.bincount(parent, minlength=len(parent_alpha))[parent] > 1
                alpha = parent_alpha[parent].copy()  # a group alone in its parent is the parent
                if split.any():
                    mean = others[split] / others[split].sum(axis=1, keepdims=True)
                    s = strength if strength is not None else fitted_strength(summed[split], mean, a0)
                    self.strengths[level] = s
                    alpha[split] = summed[split] + a0 + s * mean
            parent_alpha, parent_group = alpha, group
            by_value = {
                tuple(codes[row, columns].tolist()): (alpha[g], float(summed[g].sum()))
                for g, row in enumerate(first)
            }
            self.levels.insert(0, (columns, by_value))

    def answer(self, key: str, min_counts: float) -> tuple[int, np.ndarray] | None:
        """The finest level whose group of ``key`` has counts totalling at least ``min_counts``
        (a coarser level has at least as many), and its blended Dirichlet parameters. None
        when no level has (or ``key`` is not of the layout): alpha0 answers."""
        parsed = self.layout.parse(key)
        if parsed is None:
            return None
        for level, (columns, by_value) in enumerate(self.levels):
            found = by_value.get(tuple(parsed[c] for c in columns))
            if found is not None and found[1] >= min_counts:
                return level, found[0]
        return None
