"""A Zenoh team run on a thread and held up while a test looks at it (robots that finish
their task stay up, answering, until the test is done)."""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from typing import Callable, Iterator

from collective.sim.zenoh_team import ZenohTeam


@contextmanager
def held(team: ZenohTeam, ready: Callable[[], bool] | None = None, seconds: float = 60.0) -> Iterator[threading.Thread]:
    """Run ``team`` until the block ends; first wait, ``seconds`` at most, until ``ready()``
    (while the team runs). Yields the thread the team runs on."""
    hold = threading.Event()
    runner = threading.Thread(target=team.run, kwargs={"hold": hold}, daemon=True)
    runner.start()
    try:
        deadline = time.monotonic() + seconds
        while ready is not None and not ready() and runner.is_alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        yield runner
    finally:
        hold.set()
        runner.join(timeout=120)
