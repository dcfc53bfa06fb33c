"""Decay by version: a contribution applied at version v_c counts 2^(-(V - v_c)/H) of its
delta in a prior read as of version V, for a half-life of H versions; alpha0 never decays.

A domain may have its own half-life, and a read may ask for another, or for none (`inf`).
A decayed read is a weighted sum of the deltas of the contributions live at V, replayed from
the ledger in id order (`history.read`), so, as every read of the ledger, it is a function of
the ledger alone, and its ETag names H beside the version and the filter.
"""

import math

import numpy as np

from ..errors import InvalidInput, ServiceUnavailable
from ..store.domains import DomainRecord

#: Asks a read of a domain with a half-life not to decay (`half_life=inf`).
NO_DECAY = math.inf
#: The largest finite half-life, as the bound on weights and pseudocounts.
MAX_HALF_LIFE = 1e12
HALF_LIFE_RULE = f"half_life is a number of versions > 0 and <= {MAX_HALF_LIFE:g}, or inf for no decay"


def parse_half_life(value: str | float | None) -> float | None:
    """A read's `half_life` (query text or a JSON number, or "inf"): None when not given (the
    domain's own), `NO_DECAY` for inf, or a finite number of versions > 0; else a 422."""
    if value is None:
        return None
    if isinstance(value, str):
        text = value.strip().lower()
        if text in ("inf", "infinity", "+inf"):
            return NO_DECAY
        try:
            number = float(text)
        except ValueError:
            raise _bad(value) from None
    else:
        number = float(value)
    if not (0 < number <= MAX_HALF_LIFE):  # NaN and inf (spelled otherwise) fail too
        raise _bad(value)
    return number


def _bad(value: str | float) -> InvalidInput:
    return InvalidInput(HALF_LIFE_RULE, details={"half_life": str(value)[:40]})


def used_half_life(record: DomainRecord, requested: float | None) -> float | None:
    """The half-life a read decays by: the one asked for, or the domain's for None (the prior
    routes pass the request's `half_life`; other readers, such as the dashboard, default to
    `NO_DECAY`, the counts as stored); None: no decay."""
    half_life = record.half_life if requested is None else requested
    return None if half_life is None or half_life == NO_DECAY else half_life


def asks_decay(requested: float | None) -> bool:
    """Whether the request itself asks for a decayed read (a finite `half_life`)."""
    return requested is not None and requested != NO_DECAY


def weights(applied_at: np.ndarray, version: int, half_life: float) -> np.ndarray:
    """Each contribution's share of its delta in a read as of `version`."""
    return np.exp2(-(version - applied_at.astype(np.float64)) / half_life)


def tag_suffix(half_life: float | None) -> str:
    """Names the half-life in an ETag (repr: one float, one spelling)."""
    return "" if half_life is None else f".d{half_life!r}"


class DecayedDomain(ServiceUnavailable):
    """A live read of a domain that decays by default: the prior routes catch it and read the
    ledger instead. Should it escape (the domain was re-created with a half-life while the
    request ran), the caller retries, as after any 503."""

    def __init__(self, name: str) -> None:
        super().__init__(f"domain {name!r} changed while the request ran; retry", details={"domain": name})
