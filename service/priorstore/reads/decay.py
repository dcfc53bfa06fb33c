"""Decay by version: a contribution applied at version v_c counts 2^(-(V - v_c)/H) of its
delta in a prior read as of version V, for a half-life of H versions; alpha0 never decays.

A domain may have its own half-life, and a read may ask for another, or for none (`inf`).
A live read by the domain's own half-life reads the decayed counts its writes keep
(`counting.forward_decay`): a look-up, normalised here. Any other decayed read (as of a past
version, with a filter, or by another half-life) is a weighted sum of the deltas of the
contributions live at V, replayed from the ledger in id order (`history.read`), so, as every
read of the ledger, it is a function of the ledger alone. The two agree to ~1e-10 relative,
and, as the live counts and the ledger do, are tagged apart: an ETag names H beside the
version and how the counts were read.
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


def live_half_life(record: DomainRecord, requested: float | None) -> float | None:
    """The half-life a live read decays by: None (the counts as stored) or the domain's own,
    which its decayed counts are kept for; another raises `DecayedDomain` (the ledger answers)."""
    used = used_half_life(record, requested)
    if used is not None and used != record.half_life:
        raise DecayedDomain(record.name)
    return used


def normalised(decayed: np.ndarray, version: int, base: int, half_life: float) -> np.ndarray:
    """Forward-decayed counts (scaled against version `base`) as of `version`."""
    return decayed * np.exp2(-(version - base) / half_life)


def weights(applied_at: np.ndarray, version: int, half_life: float) -> np.ndarray:
    """Each contribution's share of its delta in a read as of `version`."""
    return np.exp2(-(version - applied_at.astype(np.float64)) / half_life)


def tag_suffix(half_life: float | None) -> str:
    """Names the half-life in an ETag (repr: one float, one spelling)."""
    return "" if half_life is None else f".d{half_life!r}"


class DecayedDomain(ServiceUnavailable):
    """A live read by a half-life the domain keeps no decayed counts for: the prior routes
    catch it and read the ledger instead. Should it escape (the domain was re-created with
    another half-life while the request ran), the caller retries, as after any 503."""

    def __init__(self, name: str) -> None:
        super().__init__(f"domain {name!r} changed while the request ran; retry", details={"domain": name})
