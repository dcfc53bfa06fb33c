"""Perception encoders: observation -> stable string key, prefixed by a versioned name.

The name prefix (``"state.v1:"``, ``"occ8.v1:"``) keeps keys from different encoders, or from
a changed encoding, from ever sharing counts in the prior store. A domain records the name
of the encoder its keys came from, and a learner refuses a prior built with another one.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from actionpriors.features import FeatureLayout


class Encoder:
    """Maps one observation to an observation key; ``keys`` maps a batch of them.

    Subclasses set ``name`` (versioned, e.g. ``"occ8.v1"``: bump the version whenever the
    encoding changes) and implement ``key``. A batch is either a sequence of observations
    or, for ``Dict`` observations, a mapping of stacked arrays (one row per observation);
    override ``keys`` when a vectorised batch is faster.

    A structured encoder also sets ``features``: the layout of its keys, one value per
    feature (`actionpriors.features`), which a domain records beside the encoder's name so
    the store can rank the features and a prior can back off over them. ``None``: the keys
    are opaque strings.
    """

    name: str = ""
    features: FeatureLayout | None = None

    def key(self, obs: Any) -> str:
        raise NotImplementedError

    def keys(self, batch: Mapping[str, Any] | Iterable[Any]) -> list[str]:
        if isinstance(batch, Mapping):
            columns = {name: np.asarray(v) for name, v in batch.items()}
            n = len(next(iter(columns.values()))) if columns else 0
            return [self.key({name: v[i] for name, v in columns.items()}) for i in range(n)]
        return [self.key(obs) for obs in batch]


class FunctionEncoder(Encoder):
    """An encoder from a plain function: ``key(obs) = f"{name}:{fn(obs)}"``.

    ``fn`` must return the same string for observations that should share a prior, and
    must be deterministic; ``name`` should carry a version, like ``"lake4.v1"``. With
    ``features`` (a `FeatureLayout`), ``fn`` returns a tuple of one value per feature and the
    key is ``f"{name}:{features.body(fn(obs))}"``: the values joined by the layout's separator.
    """

    def __init__(self, name: str, fn: Callable[[Any], Any], features: FeatureLayout | None = None) -> None:
        _check_name(name)
        self.name = name
        self.fn = fn
        self.features = features

    def key(self, obs: Any) -> str:
        if self.features is not None:
            return f"{self.name}:{self.features.body(self.fn(obs))}"
        return f"{self.name}:{self.fn(obs)}"


class StateEncoder(Encoder):
    """The agent's own state (``"state.v1:137"``): priors over states, i.e. eps-QSAP.

    Works on ``Discrete`` observations (the state index itself) and on the grid worlds'
    ``Dict`` observations (their ``cell``).
    """

    name = "state.v1"

    def key(self, obs: Any) -> str:
        state = obs["cell"] if isinstance(obs, Mapping) else obs
        return f"{self.name}:{int(state)}"

    def keys(self, batch: Mapping[str, Any] | Iterable[Any]) -> list[str]:
        states = batch["cell"] if isinstance(batch, Mapping) else batch
        return [f"{self.name}:{int(c)}" for c in np.asarray(states).tolist()]


class Occupancy8Encoder(Encoder):
    """The paper's perception: the 8 neighbour occupancy bits, N first, clockwise.

    ``"occ8.v1:01100010"`` reads NE, E and W blocked. The key does not depend on where
    the agent is, so it transfers across mazes: eps-QPAP.
    """

    name = "occ8.v1"
    #: One binary cell per neighbour, in the key's order; ``"1"`` is blocked.
    features = FeatureLayout.of([(d, "01") for d in ("N", "NE", "E", "SE", "S", "SW", "W", "NW")], "")

    def __init__(self) -> None:
        self._by_code = [f"{self.name}:{code:08b}" for code in range(256)]
        self._weights = 1 << np.arange(7, -1, -1)

    def key(self, obs: Mapping[str, Any]) -> str:
        return self._by_code[int(np.asarray(obs["surroundings"]) @ self._weights)]

    def keys(self, batch: Mapping[str, Any] | Iterable[Any]) -> list[str]:
        if not isinstance(batch, Mapping):
            return super().keys(batch)
        codes = np.asarray(batch["surroundings"], dtype=np.int64) @ self._weights
        return [self._by_code[c] for c in codes.tolist()]


_REGISTRY: dict[str, Callable[[], Encoder]] = {}


def register_encoder(name: str, factory: Callable[[], Encoder]) -> None:
    """Make ``name`` known to ``get_encoder``; a name can be registered only once."""
    _check_name(name)
    if name in _REGISTRY:
        raise ValueError(f"an encoder named {name!r} is registered already")
    _REGISTRY[name] = factory


def get_encoder(name: str) -> Encoder:
    """A new instance of the registered encoder ``name`` (e.g. the one a domain records)."""
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise KeyError(f"no encoder named {name!r}; registered: {sorted(_REGISTRY)}") from None


def registered_encoders() -> list[str]:
    return sorted(_REGISTRY)


def _check_name(name: str) -> None:
    if not name or ":" in name or len(name) > 128:
        raise ValueError("an encoder name is 1-128 characters without ':' (e.g. 'occ8.v1')")


register_encoder(StateEncoder.name, StateEncoder)
register_encoder(Occupancy8Encoder.name, Occupancy8Encoder)


def observation_rows(
    encoder: Encoder, observations: Mapping[str, np.ndarray], q: np.ndarray, cells: list[int]
) -> tuple[list[str], np.ndarray]:
    """Turn a Q-function over cells into (observation key, q row) pairs for submission.

    ``observations`` is the stacked per-cell observation (``GridWorld.all_observations()``)
    and ``cells`` the cells to submit, usually the free non-goal ones: the goal's row is all
    zeros and would only add ties. Many cells may share a key; each row counts.
    """
    keys = encoder.keys({name: np.asarray(v)[cells] for name, v in observations.items()})
    return keys, np.asarray(q)[cells]
