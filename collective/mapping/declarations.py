"""What the mapping task declares to the runtime: its board's paths and its merge rules' names.

Kept apart from the numpy-backed machinery so that naming the task (``collective sim
--help`` lists its options) costs no more than this module.
"""

from __future__ import annotations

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
    BoardPath("target", "the cell exploration is heading for"),
    BoardPath("status", "a few words on what the robot is doing"),
    BoardPath("error", "the latest thing that went wrong"),
))
