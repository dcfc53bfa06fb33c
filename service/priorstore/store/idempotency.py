"""Idempotency-Key writes: what makes two writes under one key "the same" (their digest), and
what a write answers (its first answer, kept with the key for its replays).

The bytes of an answer are made by the caller (`api.answers`, in the v1 shape): the store
keeps and replays them as they are.
"""

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

T = TypeVar("T")
#: Makes a write's answer from what it wrote (a domain's summary, a ledger entry).
AnswerOf = Callable[[T], bytes]


@dataclass(frozen=True)
class Written:
    """A write's answer: the body to send, and whether it replays an earlier identical write."""

    body: bytes
    replayed: bool


def request_digest(*parts: bytes | str) -> str:
    hasher = hashlib.sha256()
    for part in parts:
        data = part.encode() if isinstance(part, str) else part
        hasher.update(len(data).to_bytes(8, "big"))
        hasher.update(data)
    return hasher.hexdigest()
