"""Thread scheduling priorities: work that can wait gives way to the team's network.

Several robot processes and their world share a few cores in simulation; a token's
hop waits for whatever else is running (``collective bench ring``). Threads whose
work can wait (a simulated body's thinking, the world's watching of the key space)
run at a lower priority than the threads that carry the ring.
"""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger(__name__)

#: How much lower (a nice increment, Linux) a thread whose work can wait runs than the
#: network's: a token's arrival preempts it, and it still gets most of the processor
#: when nothing else wants it.
BACKGROUND_NICE = 10


def lower_priority(increment: int = BACKGROUND_NICE) -> None:
    """Lower the calling thread's scheduling priority by ``increment`` (Linux: a thread has
    a nice value of its own; elsewhere nothing changes)."""
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + increment)
    except (AttributeError, OSError) as err:
        log.info("could not lower a thread's priority: %s", err)
