"""The lane that past and filtered reads run in: bounded, shared, and apart from cheap requests.

A read as of a past version (or without some contributions) replays part of the ledger: it
takes a thread and a pooled connection for as long as that lasts. Unbounded, a burst of
them takes every thread and connection, and then cheap requests (a look-up, `/healthz`, a
key check) queue behind them. So they run at most `total` at once and `per_domain` per
domain; one more is answered 503 with `Retry-After` at once instead of waiting. Concurrent
requests for the same answer (one key) share one computation: the ones that come while it
runs wait for it without taking a place in the lane.
"""

import asyncio
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import anyio.to_thread

from ..errors import ServiceUnavailable

T = TypeVar("T")


@dataclass
class _Shared:
    done: asyncio.Event = field(default_factory=asyncio.Event)
    result: Any = None
    error: BaseException | None = None


class LaneFull(ServiceUnavailable):
    """Too many expensive reads are running: retry after a moment (the answer has `Retry-After`)."""


class ReadLane:
    """Counts the expensive reads running in this process (one event loop: no lock needed)."""

    def __init__(self, total: int, per_domain: int) -> None:
        self.total = total
        self.per_domain = per_domain
        self._running = 0
        self._by_domain: dict[str, int] = {}
        self._shared: dict[Hashable, _Shared] = {}

    @property
    def running(self) -> int:
        return self._running

    def _enter(self, domain: str) -> None:
        in_domain = self._by_domain.get(domain, 0)
        if self._running >= self.total or in_domain >= self.per_domain:
            raise LaneFull(
                "too many past or filtered reads are running; retry shortly",
                details={
                    "running": self._running,
                    "limit": self.total,
                    "running_in_domain": in_domain,
                    "limit_per_domain": self.per_domain,
                },
            )
        self._running += 1
        self._by_domain[domain] = in_domain + 1

    def _leave(self, domain: str) -> None:
        self._running -= 1
        left = self._by_domain[domain] - 1
        if left:
            self._by_domain[domain] = left
        else:
            del self._by_domain[domain]

    async def run(self, domain: str, key: Hashable, work: Callable[[], T]) -> T:
        """`work()` in the thread pool, or the result of the same key's run in progress."""
        shared = self._shared.get(key)
        if shared is not None:
            await shared.done.wait()
            if shared.error is not None:
                raise shared.error
            return shared.result
        self._enter(domain)
        shared = self._shared[key] = _Shared()
        try:
            shared.result = await anyio.to_thread.run_sync(work)
            return shared.result
        except BaseException as exc:
            shared.error = exc
            raise
        finally:
            del self._shared[key]
            self._leave(domain)
            shared.done.set()
