"""Action priors: where a learner's exploration actions come from.

A prior holds a Dirichlet ``alpha_o`` per observation key ``o``. Exploring draws
``theta ~ Dir(alpha_o)`` and then ``a ~ theta``. For one draw that marginal is exactly
``a ~ alpha_o / sum(alpha_o)``, so implementations sample from the mean directly.

``alpha0`` is the pseudocount: ``alpha_o = alpha0 + counts_o``, and an unseen key gets
``alpha0`` alone. It is given per action (a domain's ``pseudocount``), or as a total spread
evenly over the actions, ``alpha0 = pseudocount_total / |A|`` each (`pseudocount_from_total`).
The SDK states this here only; elsewhere "pseudocount" and "alpha0" refer to it.
"""

from __future__ import annotations

import random
from bisect import bisect_right
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from actionpriors.features import FeatureLayout, Marginals, backoff_order

#: Where a sample's one uniform float comes from: numpy's Generator, or (in the learner's
#: inner loop, 8x cheaper per call) a stdlib ``random.Random`` seeded from one.
Uniforms = np.random.Generator | random.Random


def pseudocount_from_total(pseudocount_total: float, n_actions: int) -> float:
    """Each action's pseudocount when ``pseudocount_total`` is spread evenly over ``n_actions``."""
    return pseudocount_total / n_actions


def pseudocount_of(
    pseudocount: float | Sequence[float] | None, pseudocount_total: float | None, n_actions: int
) -> float | Sequence[float]:
    """The per-action pseudocount (alpha0) from exactly one of ``pseudocount`` and ``pseudocount_total``."""
    if pseudocount is not None and pseudocount_total is None:
        return pseudocount
    if pseudocount is None and pseudocount_total is not None:
        return pseudocount_from_total(pseudocount_total, n_actions)
    raise ValueError("give alpha0 (per action) or pseudocount_total, one of them")


class Coverage(NamedTuple):
    """Look-ups a prior answered from its table (hits), from the counts of similar keys
    (``backoff``: a back-off prior's keys with too few counts of their own), or with alpha0
    (misses)."""

    hits: int
    misses: int
    backoff: int = 0

    @property
    def share(self) -> float:
        """The share of look-ups that found their observation key (1.0 before any look-up)."""
        total = self.hits + self.misses + self.backoff
        return self.hits / total if total else 1.0

    @property
    def answered(self) -> float:
        """The share of look-ups answered by counts, exact or backed off (1.0 before any)."""
        total = self.hits + self.misses + self.backoff
        return (self.hits + self.backoff) / total if total else 1.0


def supported(mean: np.ndarray, support: float) -> np.ndarray:
    """The actions a prior's mean supports, per row: mean >= support / |A|, or every action
    of a row where it supports none (no learner is left without a move)."""
    kept = np.asarray(mean) >= support / np.shape(mean)[-1]
    return kept | ~kept.any(axis=-1, keepdims=True)


@contextmanager
def uncounted(prior: Any) -> Iterator[None]:
    """Look-ups inside leave a table's coverage counts (``hits``, ``misses``) as they were."""
    table = getattr(prior, "table", prior)
    saved = getattr(table, "hits", 0), getattr(table, "misses", 0), getattr(table, "backoff_hits", 0)
    levels = Counter(getattr(table, "backoff_levels", ()))
    try:
        yield
    finally:
        if isinstance(table, TablePrior):
            table.hits, table.misses, table.backoff_hits = saved
            table.backoff_levels = levels


class ActionPrior(Protocol):
    """What a learner explores with. Per-step calls must be cheap: no I/O, no network."""

    n_actions: int

    def probs(self, key: str) -> np.ndarray:
        """The Dirichlet mean ``alpha / sum(alpha)`` for this observation key."""
        ...

    def sample(self, key: str, rng: Uniforms) -> int:
        """An exploration action for this observation key, from one ``rng.random()`` draw."""
        ...


@runtime_checkable
class TableBacked(Protocol):
    """A prior whose calls a fixed `TablePrior` answers, so code that reads a prior in bulk
    (the compiled learner loop) can read the table instead of calling it per step."""

    def table_view(self) -> TablePrior | None:
        """The table answering every ``probs``/``sample`` call unchanged, or None while the
        answers may change (a prior that refreshes itself)."""
        ...


class UniformPrior:
    """Every action equally likely: a learner exploring with it is plain Q-learning."""

    def __init__(self, n_actions: int) -> None:
        if n_actions < 1:
            raise ValueError("n_actions must be >= 1")
        self.n_actions = n_actions
        self._probs = np.full(n_actions, 1.0 / n_actions)
        self._probs.setflags(write=False)

    def probs(self, key: str) -> np.ndarray:
        return self._probs

    def sample(self, key: str, rng: Uniforms) -> int:
        # One uniform float is cheaper than rng.integers; the floor of u * n is uniform.
        return min(int(rng.random() * self.n_actions), self.n_actions - 1)


class TablePrior:
    """A local, in-memory Dirichlet table; observation keys it has never seen get ``alpha0``.

    ``sample`` draws ``theta ~ Dir(alpha)`` then ``a ~ theta``, which for a single draw is
    the same distribution as ``a ~ mean(alpha)``; it is implemented as one uniform float
    and a bisection into cumulative mean probabilities precomputed per observation key.

    Give ``alpha0`` or ``pseudocount_total`` (see the module docstring). ``encoder`` names
    the encoder the observation keys came from (a learner refuses a prior built with
    another), and ``coverage()`` counts how many look-ups found their observation key: a
    wrong encoder shows as all misses, not as a uniform prior.

    ``backoff=True`` (structured keys: ``features``, the encoder's layout) reads each key
    against the keys that agree with it on the most important features, level by level:
    level L drops the L least important (``ranking``, most important first; by default
    chosen forwards from this table, `actionpriors.features.backoff_order`), down to every key
    pooled, then alpha0. A key's counts plus alpha0 are blended with the mean of the other
    keys of its next coarser level, weighted as s counts, and that level's with the next
    (`features.Marginals`); s is fitted per level from the table by empirical Bayes (a level
    whose feature tells nothing answers as its parent), or fixed by ``strength``.
    A key with fewer than ``min_counts`` counts of its own is answered by the finest level
    that has them. `level` says which level answers a key (0: its own counts, blended), and
    ``coverage().backoff`` counts the look-ups a coarser level answered.
    """

    def __init__(
        self,
        alpha: Mapping[str, Sequence[float] | np.ndarray],
        alpha0: float | Sequence[float] | None = None,
        *,
        pseudocount_total: float | None = None,
        encoder: str | None = None,
        backoff: bool = False,
        features: FeatureLayout | None = None,
        ranking: Sequence[str] | None = None,
        min_counts: float = 1.0,
        strength: float | None = None,
    ) -> None:
        if backoff and features is None:
            raise ValueError("back-off needs the keys' feature layout (features=encoder.features)")
        if not min_counts > 0:
            raise ValueError("min_counts must be > 0")
        if strength is not None and not strength > 0:
            raise ValueError("strength must be > 0")
        first = next(iter(alpha.values()), None)
        if first is None and (alpha0 is None or np.ndim(alpha0) == 0):
            raise ValueError("an empty table needs a per-action alpha0 to know n_actions")
        self.n_actions = len(first) if first is not None else int(np.size(alpha0))  # type: ignore[arg-type]
        alpha0 = pseudocount_of(alpha0, pseudocount_total, self.n_actions)
        #: The server's snapshot version and action names, when built from a snapshot.
        self.version: int | None = None
        self.actions: list[str] | None = None
        self.encoder = encoder
        self.hits = self.misses = self.backoff_hits = 0
        #: Look-ups each back-off level answered.
        self.backoff_levels: Counter[int] = Counter()
        self.features = features if backoff else None
        self.min_counts = min_counts
        self.strength = strength
        self._ranking = list(ranking) if ranking is not None else None
        self.update(list(alpha.keys()), list(alpha.values()), alpha0)

    @classmethod
    def from_counts(
        cls,
        keys: Sequence[str],
        counts: np.ndarray,
        alpha0: float | Sequence[float] | None = None,
        *,
        pseudocount_total: float | None = None,
        encoder: str | None = None,
        **backoff: Any,
    ) -> TablePrior:
        """``alpha = alpha0 + counts`` per observation key; a repeated key has its counts summed.
        ``backoff``: the constructor's back-off options."""
        counts = np.asarray(counts, dtype=np.float64)
        if counts.ndim != 2 or counts.shape[0] != len(keys):
            raise ValueError("counts must be a [len(keys), n_actions] matrix")
        unique, inverse = np.unique(np.asarray(keys, dtype=str), return_inverse=True)
        summed = np.zeros((len(unique), counts.shape[1]))
        np.add.at(summed, inverse, counts)
        alpha0 = pseudocount_of(alpha0, pseudocount_total, counts.shape[1])
        a0 = np.broadcast_to(np.asarray(alpha0, dtype=np.float64), (counts.shape[1],))
        alpha = dict(zip(unique.tolist(), summed + a0, strict=True))
        return cls(alpha, a0.tolist(), encoder=encoder, **backoff)

    @classmethod
    def from_snapshot(cls, snapshot: Mapping[str, Any], **backoff: Any) -> TablePrior:
        """Build from a `PriorClient.snapshot` (npz or JSON); its ``alpha`` already includes
        ``alpha0``. ``backoff``: the constructor's back-off options."""
        prior = cls({}, snapshot["alpha0"], **backoff)
        prior.update(snapshot["observations"], snapshot["alpha"], snapshot["alpha0"])
        prior.version = int(snapshot["version"])
        prior.actions = list(snapshot["actions"])
        prior.encoder = snapshot.get("encoder")
        return prior

    def update(
        self,
        keys: Sequence[str],
        alpha: Sequence[Sequence[float] | np.ndarray] | np.ndarray,
        alpha0: float | Sequence[float],
    ) -> None:
        """Replace the whole table in place, e.g. when a remote snapshot changed."""
        a = np.asarray(alpha, dtype=np.float64).reshape(len(keys), self.n_actions)
        a0 = np.broadcast_to(np.asarray(alpha0, dtype=np.float64), (self.n_actions,))
        if np.any(a <= 0) or np.any(a0 <= 0):
            raise ValueError("alpha and alpha0 must be > 0")
        if len(set(keys)) != len(keys):
            raise ValueError("observation keys must be unique")
        means = a / a.sum(axis=1, keepdims=True)
        a.setflags(write=False)
        means.setflags(write=False)
        cdfs = np.cumsum(means, axis=1).tolist()
        self.alpha0 = a0.copy()
        self.alpha0.setflags(write=False)
        self._alpha = dict(zip(keys, a, strict=True))
        self._mean = dict(zip(keys, means, strict=True))
        self._cdf = dict(zip(keys, cdfs, strict=True))
        self._mean0 = a0 / a0.sum()
        self._mean0.setflags(write=False)
        self._cdf0 = np.cumsum(self._mean0).tolist()
        self._backed: dict[str, tuple[int | None, np.ndarray, np.ndarray, list[float]]] = {}
        self._marginals: Marginals | None = None
        if self.features is not None:
            self._set_backoff(list(keys), a - a0)

    def _set_backoff(self, keys: list[str], counts: np.ndarray) -> None:
        """The back-off levels of this table. A key of the layout with counts enough of its
        own stays on the exact path with its blended answer; one with too few leaves it (it
        is answered as unseen keys are). Keys not of the layout keep their own counts."""
        assert self.features is not None
        ranking = self._ranking or backoff_order(self.features, keys, counts, self.alpha0)
        #: The features, most important first, that back-off drops from the end.
        self.ranking = list(ranking)
        self._marginals = Marginals(self.features, self.ranking, keys, counts, self.alpha0, self.strength)
        #: Per level 0..F, the strength its keys were blended with (`Marginals.strengths`).
        self.strengths = self._marginals.strengths
        for key in keys:
            if self.features.parse(key) is None:
                continue
            level, alpha, mean, cdf = self._fallback(key)
            if level == 0:
                self._alpha[key], self._mean[key], self._cdf[key] = alpha, mean, cdf
            else:
                del self._mean[key], self._cdf[key]
        self._backed = {}

    def level(self, key: str) -> int | None:
        """Which level answers ``key``: 0 its own counts (blended with its coarser levels),
        L >= 1 those of the keys that agree on all but the L least important features (and
        the coarser ones), None alpha0 (not counted in ``coverage``)."""
        return 0 if key in self._mean else self._fallback(key)[0]

    def _fallback(self, key: str) -> tuple[int | None, np.ndarray, np.ndarray, list[float]]:
        """(level, alpha, mean, cdf) of a key's back-off answer, cached per key."""
        found = self._backed.get(key)
        if found is None:
            answer = self._marginals.answer(key, self.min_counts) if self._marginals is not None else None
            if answer is None:
                found = (None, self.alpha0, self._mean0, self._cdf0)
            else:
                alpha = answer[1]
                mean = alpha / alpha.sum()
                alpha.setflags(write=False)
                mean.setflags(write=False)
                found = (answer[0], alpha, mean, np.cumsum(mean).tolist())
            self._backed[key] = found
        return found

    def _missed(self, key: str) -> tuple[int | None, np.ndarray, np.ndarray, list[float]]:
        """A look-up off the exact path, counted: back-off or a miss."""
        found = (
            self._fallback(key)
            if self._marginals is not None
            else (None, self.alpha0, self._mean0, self._cdf0)
        )
        if found[0] is None:
            self.misses += 1
        else:
            self.backoff_hits += 1
            self.backoff_levels[found[0]] += 1
        return found

    def add_lookups(self, keys: Sequence[str], calls: np.ndarray) -> None:
        """Count ``calls[i]`` look-ups of ``keys[i]`` as ``probs``/``sample`` would (the
        compiled learner's, made off the table)."""
        for key, n in zip(keys, np.asarray(calls).tolist(), strict=True):
            if not n:
                continue
            level = self.level(key)
            if level == 0:
                self.hits += n
            elif level is None:
                self.misses += n
            else:
                self.backoff_hits += n
                self.backoff_levels[level] += n

    def __contains__(self, key: object) -> bool:
        return key in self._alpha

    def __len__(self) -> int:
        return len(self._alpha)

    def known_keys(self) -> list[str]:
        """The observation keys the table knows."""
        return list(self._alpha)

    def alpha(self, key: str) -> np.ndarray:
        """The raw Dirichlet parameters (``alpha0`` for an unseen observation key; with
        back-off, those of the level that answers it)."""
        if self._marginals is not None and key not in self._mean:
            return self._fallback(key)[1]
        return self._alpha.get(key, self.alpha0)

    def table_view(self) -> TablePrior:
        """The table itself (`TableBacked`)."""
        return self

    def coverage(self) -> Coverage:
        """Hits, misses and back-off answers of ``probs`` and ``sample`` so far."""
        return Coverage(self.hits, self.misses, self.backoff_hits)

    def probs(self, key: str) -> np.ndarray:
        mean = self._mean.get(key)
        if mean is None:
            return self._missed(key)[2]
        self.hits += 1
        return mean

    def sample(self, key: str, rng: Uniforms) -> int:
        cdf = self._cdf.get(key)
        if cdf is None:
            cdf = self._missed(key)[3]
        else:
            self.hits += 1
        # min() guards against the last cumulative value rounding to just below 1.
        return min(bisect_right(cdf, rng.random()), self.n_actions - 1)
