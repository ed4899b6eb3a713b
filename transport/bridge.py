"""From Zenoh's threads to an asyncio loop: a deque and one wake-up per burst.

Zenoh has no asyncio API; its callbacks run on its own threads. Each callback appends
to a deque (thread-safe for append/popleft) and schedules a wake-up only if none is
pending, so a burst of a thousand samples costs the loop one wake-up, not a thousand.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from typing import Generic, TypeVar

T = TypeVar("T")


#: How many samples an inbox holds before it drops the oldest. A robot drains its inbox
#: every few milliseconds, so only a flood (a rogue peer) reaches this; what is dropped is
#: counted, and the ring's digests fetch back any entry a teammate really published.
INBOX_LIMIT = 20_000


class Inbox(Generic[T]):
    """Items pushed from any thread, drained in batches by one asyncio task; bounded."""

    def __init__(self, loop: asyncio.AbstractEventLoop, limit: int = INBOX_LIMIT) -> None:
        self._loop = loop
        self._items: deque[T] = deque(maxlen=limit)
        #: Items dropped because the inbox was full (oldest first).
        self.dropped = 0
        self._event = asyncio.Event()
        self._lock = threading.Lock()
        self._wake_pending = False
        self.wakeups = 0

    def push(self, item: T) -> None:
        """Add an item (from any thread); when full, the oldest item is dropped and counted."""
        with self._lock:
            if len(self._items) == self._items.maxlen:
                self.dropped += 1
            self._items.append(item)
            if self._wake_pending:
                return
            self._wake_pending = True
        try:
            self._loop.call_soon_threadsafe(self._wake)
        except RuntimeError:
            pass  # the loop is closing; nobody is left to read the item

    def _wake(self) -> None:
        with self._lock:
            self._wake_pending = False
        self.wakeups += 1
        self._event.set()

    def drain(self) -> list[T]:
        """Everything pushed so far, oldest first, without waiting."""
        items = []
        while self._items:
            items.append(self._items.popleft())
        return items

    async def batch(self, timeout: float | None = None) -> list[T]:
        """Wait (at most ``timeout`` seconds) until something is pushed, then drain."""
        if not self._items:
            self._event.clear()
            try:
                await asyncio.wait_for(self._event.wait(), timeout)
            except asyncio.TimeoutError:
                return []
        return self.drain()
