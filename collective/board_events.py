"""Blackboard changes for asyncio code: a queue fed by the board's listener.

The board is synchronous and may be written from any thread (Zenoh callbacks run on
Zenoh's own threads), so entries are handed to the loop with ``call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
from types import TracebackType

from collective.blackboard import Blackboard, Entry


class AsyncChanges:
    """Every change under ``prefix`` on a board, as an awaitable stream of entries."""

    def __init__(self, board: Blackboard, prefix: str = "",
                 loop: asyncio.AbstractEventLoop | None = None) -> None:
        self._loop = loop or asyncio.get_running_loop()
        self._prefix = prefix
        self._queue: asyncio.Queue[Entry] = asyncio.Queue()
        self._unsubscribe = board.subscribe(self._on_entry)

    def _on_entry(self, entry: Entry) -> None:
        if entry.path.startswith(self._prefix):
            self._loop.call_soon_threadsafe(self._queue.put_nowait, entry)

    async def get(self) -> Entry:
        """The next change, waiting for one if need be."""
        return await self._queue.get()

    def pending(self) -> int:
        """How many changes wait in the queue."""
        return self._queue.qsize()

    def close(self) -> None:
        """Stop listening to the board."""
        self._unsubscribe()

    def __enter__(self) -> AsyncChanges:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
