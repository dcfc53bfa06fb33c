"""API keys as the request path checks them: answers remembered for a moment, looked up off
the event loop."""

import asyncio
import time
from concurrent.futures import ThreadPoolExecutor
from threading import Lock
from typing import Any

from sqlalchemy import Engine

from ..store.api_keys import KeyInfo, any_key_created, key_hash, lookup


class KeyCache:
    """Remembers answers for a second, so auth costs no query on most requests.

    A key revoked from another process stops working within `ttl` seconds; this process's
    own key changes `forget` what it remembered, so they take effect at once. The event
    loop asks through the `_async` methods: what the cache cannot answer is looked up on the
    cache's own thread, through an engine of its own, so a check never blocks the loop nor
    waits for a connection behind long reads that hold the main pool.
    """

    def __init__(self, engine: Engine, ttl: float) -> None:
        self._engine = engine
        self._ttl = ttl
        self._lock = Lock()
        self._keys: dict[str, tuple[float, KeyInfo | None]] = {}
        self._enabled: tuple[float, bool] | None = None
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="priorstore-keys")

    def _fresh(self, cached: tuple[float, Any] | None) -> bool:
        return cached is not None and time.monotonic() - cached[0] <= self._ttl

    def auth_enabled(self) -> bool:
        cached = self._enabled
        if cached is None or not self._fresh(cached):
            cached = (time.monotonic(), any_key_created(self._engine))
            self._enabled = cached
        return cached[1]

    def lookup(self, key: str) -> KeyInfo | None:
        now = time.monotonic()
        digest = key_hash(key)
        with self._lock:
            cached = self._keys.get(digest)
        if cached is not None and self._fresh(cached):
            return cached[1]
        info = lookup(self._engine, key)
        with self._lock:
            if len(self._keys) > 10_000:
                self._keys.clear()
            self._keys[digest] = (now, info)
        return info

    async def auth_enabled_async(self) -> bool:
        cached = self._enabled
        if cached is not None and self._fresh(cached):
            return cached[1]
        return await asyncio.get_running_loop().run_in_executor(self._executor, self.auth_enabled)

    async def lookup_async(self, key: str) -> KeyInfo | None:
        with self._lock:
            cached = self._keys.get(key_hash(key))
        if cached is not None and self._fresh(cached):
            return cached[1]
        return await asyncio.get_running_loop().run_in_executor(self._executor, self.lookup, key)

    def forget(self) -> None:
        with self._lock:
            self._keys.clear()
            self._enabled = None

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
        self._engine.dispose()
