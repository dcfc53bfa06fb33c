"""Contribution tags, and the ledger filters built on them: `key:value` terms, checked once."""

import functools
import hashlib
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from ..errors import InvalidInput

#: Contribution tags: at most MAX_TAGS pairs; a key is a word (no ":", which splits "key:value"
#: filters), a value any text without control characters.
MAX_TAGS = 16


TAG_KEY_PATTERN = r"^[A-Za-z0-9_.\-/]{1,64}$"


TAG_VALUE_PATTERN = r"^[^\x00-\x1f\x7f]{1,256}$"


MAX_FILTER_TERMS = 1000  # excluded ids plus tag terms per prior request
_KEY = re.compile(TAG_KEY_PATTERN)
_VALUE = re.compile(TAG_VALUE_PATTERN)
TAG_RULE = "a tag is key:value, the key 1..64 of A-Z a-z 0-9 _ . - /, the value 1..256 printable characters"

Tag = tuple[str, str]


def parse_term(term: str) -> Tag:
    """`key:value` split at its first colon (keys have none), or a 422 naming the rule."""
    key, colon, value = term.partition(":")
    if not colon or not _KEY.fullmatch(key) or not _VALUE.fullmatch(value):  # `$` lets a final \n by
        raise InvalidInput(f"bad tag {term[:80]!r}: {TAG_RULE}", details={"tag": term[:80]})
    return key, value


def tags_from_terms(terms: Sequence[str]) -> dict[str, str]:
    """The tags of an npz Q-function, given as repeated `tag=key:value` query parameters."""
    pairs = [parse_term(term) for term in terms]
    tags = dict(pairs)
    if len(tags) != len(pairs):
        raise InvalidInput("each tag key may be given once", details={"keys": [k for k, _ in pairs]})
    if len(tags) > MAX_TAGS:
        raise InvalidInput(f"at most {MAX_TAGS} tags per contribution", details={"got": len(tags)})
    return tags


@dataclass(frozen=True)
class LedgerFilter:
    """Which contributions a prior sums: those live right after `as_of` (default: the current
    version), minus the `exclude` ids and any carrying an `exclude_tags` tag, and, when
    `only_tags` is given, only those carrying every one of them."""

    as_of: int | None = None
    exclude: frozenset[int] = frozenset()
    exclude_tags: tuple[Tag, ...] = ()
    only_tags: tuple[Tag, ...] = ()

    @property
    def excludes(self) -> bool:
        return bool(self.exclude or self.exclude_tags or self.only_tags)

    def keeps(self, contribution_id: int, tags: Mapping[str, str]) -> bool:
        """By set membership: the cost follows a contribution's few tags, not the terms."""
        if contribution_id in self.exclude:
            return False
        if self.exclude_tags and not self._excluded_tags.isdisjoint(tags.items()):
            return False
        required = self._required_tags
        return required is not None and all(tags.get(key) == value for key, value in required.items())

    @functools.cached_property
    def _excluded_tags(self) -> frozenset[Tag]:
        return frozenset(self.exclude_tags)

    @functools.cached_property
    def _required_tags(self) -> dict[str, str] | None:
        """`only_tags` by key; None when they ask one key for two values (nothing matches)."""
        required = dict(self.only_tags)
        return required if len(required) == len(set(self.only_tags)) else None

    def digest(self) -> str:
        """Names the exclusions in an ETag: equal filters, however spelled, give one tag."""
        text = repr((sorted(self.exclude), sorted(set(self.exclude_tags)), sorted(set(self.only_tags))))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def parse_ledger_filter(
    as_of: int | None, exclude: Sequence[int], exclude_tag: Sequence[str], only_tag: Sequence[str]
) -> LedgerFilter:
    terms = len(exclude) + len(exclude_tag) + len(only_tag)
    if terms > MAX_FILTER_TERMS:
        raise InvalidInput(f"at most {MAX_FILTER_TERMS} exclusions per request", details={"got": terms})
    return LedgerFilter(
        as_of=as_of,
        exclude=frozenset(exclude),
        exclude_tags=tuple(parse_term(t) for t in exclude_tag),
        only_tags=tuple(parse_term(t) for t in only_tag),
    )
