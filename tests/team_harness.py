"""A Zenoh team run on a thread and held up while a test looks at it (robots that finish
their task stay up, answering, until the test is done), and a command signalled mid-run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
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


def signalled(args: list[str], after: float, sig: int = signal.SIGTERM,
              timeout: float = 30.0) -> tuple[int, str, str]:
    """Run ``collective ARGS`` in a process group of its own, send ``sig`` to the group
    ``after`` seconds, and return its exit code, stdout and stderr (the group is killed
    if it has not ended within ``timeout`` seconds more)."""
    proc = subprocess.Popen([sys.executable, "-m", "collective", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        time.sleep(after)
        os.killpg(proc.pid, sig)
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, out, err
