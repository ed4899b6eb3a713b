"""What the mapping task declares to the runtime: its board's paths and its merge rules' names.

Kept apart from the numpy-backed machinery so that naming the task (``collective sim
--help`` lists its options) costs no more than this module.
"""

from __future__ import annotations

from typing import Any

from collective.task import BoardPath, Schema

#: The values of :class:`collective.teammap.MergeRule`, the thesis's own-copy-wins first
#: (spelled out here so that the option's choices cost no numpy import; a test keeps
#: them equal).
MERGE_RULES = ("master-copy", "latest")

#: The mapping task's own board paths (the runtime's pose, track, done ... come on top).
SCHEMA = Schema((
    BoardPath("map/*/*", "this robot's observations: a map tile of int8 cells (checked by the board)"),
    BoardPath("sonar/*", "the side's sonar in inches this cycle (None: no echo)"),
    BoardPath("light/*", "the side's light sensor this cycle"),
    BoardPath("compass", "the compass bearing in degrees"),
    BoardPath("heading", "the cardinal heading the compass says"),
    BoardPath("mode", "perimeter, explore or done"),
    BoardPath("met", "whether the robot met a teammate on the perimeter"),
    BoardPath("hand", "which hand follows the wall on the perimeter pass"),
    BoardPath("anchor", "the object that measures the robot's progress"),
    BoardPath("motion", "the motion behaviors ask actuator management for"),
    BoardPath("last_motion", "how the last motion went"),
    BoardPath("claim", "the frontier stand exploration goes for and the steps still to go: [x, y, steps], "
                       "or none (see collective.mapping.coordination)", lambda v: is_claim(v)),
    BoardPath("make_room", "the teammate asked to step out of the way (or none)",
              lambda v: None if v is None or isinstance(v, str) else f"{v!r} is not a robot name"),
    BoardPath("status", "a few words on what the robot is doing"),
    BoardPath("error", "the latest thing that went wrong"),
))


def is_claim(value: Any, bound: int = 1 << 20) -> str | None:
    """Why ``value`` is not a claim (``[x, y, steps]`` within ``±bound``, or ``None``)."""
    if value is None:
        return None
    if isinstance(value, list) and len(value) == 3 and all(type(v) is int for v in value) \
            and max(abs(value[0]), abs(value[1])) <= bound and 0 <= value[2] <= 16 * bound * bound:
        return None
    return f"{value!r} is not [x, y, steps] within ±{bound}"
