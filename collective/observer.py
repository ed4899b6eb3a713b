"""What a bystander can know of a team from its key space: the map, poses, the token.

A :class:`TeamObserver` is fed raw samples (key, payload, kind) from a live
subscription or a recording, and keeps the team's composed map, each robot's pose and
track, who holds the token, each robot's last arbitration, who is alive and how much
each robot reported rejecting. It never writes to the team. Pure: no Zenoh here, so
live views and recordings share it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from collective.blackboard import Entry
from collective.grid import UNKNOWN, OccupancyGrid
from collective.heading import Heading
from collective.render import MapPicture
from collective.ring import RingError, Taken, Token, message_from_wire
from collective.sim.report import compose
from collective.teammap import TeamMap
from collective.transport.codec import CodecError, decode, decode_entry
from collective.transport.keys import KeySpaceError, TeamKeys

Pose = tuple[int, int, Heading]


@dataclass
class RobotView:
    """What is known of one robot."""

    pose: Pose | None = None
    path: list[tuple[int, int]] = field(default_factory=list)   # poses as they were seen
    track: dict[int, list[tuple[int, int]]] = field(default_factory=dict)  # first visits, by chunk
    winner: str | None = None
    ratings: dict[str, float] = field(default_factory=dict)
    mode: str = ""
    status: str = ""
    met: bool = False
    alive: bool = False
    rejections: int = 0   # what the robot said it rejected, on its log key

    def route(self) -> list[tuple[int, int]]:
        """The cells the robot went through, in order: its track (every first visit; a
        pose is only published at token turns), ending where it is now."""
        cells = [c for k in sorted(self.track) for c in self.track[k]]
        if self.pose is not None and (not cells or cells[-1] != self.pose[:2]):
            cells.append(self.pose[:2])
        return cells or list(self.path)


class TeamObserver:
    """A team's state, from its samples."""

    def __init__(self, team: str, members: list[str] | None = None) -> None:
        self.keys = TeamKeys(team)
        self.map = TeamMap("observer", list(members or []))
        self.robots: dict[str, RobotView] = {m: RobotView() for m in members or []}
        self.holder: str | None = None
        self.epoch = 0
        self.samples = 0
        self.rejected = 0

    def robot(self, name: str) -> RobotView:
        view = self.robots.get(name)
        if view is None:
            view = self.robots[name] = RobotView()
        return view

    def take(self, key: str, payload: bytes, kind: str = "put") -> None:
        """One sample: ``kind`` is ``put``, ``delete``, ``alive`` or ``gone``."""
        self.samples += 1
        try:
            robot, what, rest = self.keys.parse(key)
        except KeySpaceError:
            self.rejected += 1
            return
        if what == "alive":
            self.robot(robot).alive = kind == "alive"
            return
        if kind != "put":
            return
        try:
            if what == "bb":
                self._entry(decode_entry(robot, rest, payload))
            elif what == "ring":
                self._ring(message_from_wire(decode(payload)))
            elif what == "log":
                event = decode(payload)
                if isinstance(event, dict) and event.get("kind") == "rejected":
                    self.robot(robot).rejections += 1
        except (CodecError, RingError):
            self.rejected += 1

    def _entry(self, e: Entry) -> None:
        view = self.robot(e.owner)
        if e.deleted:
            return
        if e.path.startswith("map/"):
            if not self.map.accept(e):
                self.rejected += 1
        elif e.path == "pose":
            v = e.value
            if isinstance(v, list) and len(v) == 3 and all(type(i) is int for i in v):
                view.pose = (v[0], v[1], Heading(v[2] % 4))
                if not view.path or view.path[-1] != (v[0], v[1]):
                    view.path.append((v[0], v[1]))
        elif e.path.startswith("track/") and e.path[6:].isdigit() and isinstance(e.value, list) \
                and len(e.value) % 2 == 0 and all(type(v) is int for v in e.value):
            view.track[int(e.path[6:])] = list(zip(e.value[::2], e.value[1::2]))
        elif e.path == "winner":
            view.winner = e.value if isinstance(e.value, str) else None
        elif e.path.startswith("attention/") and isinstance(e.value, (int, float)):
            view.ratings[e.path.split("/", 1)[1]] = float(e.value)
        elif e.path == "mode" and isinstance(e.value, str):
            view.mode = e.value
        elif e.path == "met":
            view.met = bool(e.value)
        elif e.path == "status" and isinstance(e.value, str):
            view.status = e.value

    def _ring(self, message: Token | Taken) -> None:
        if message.epoch < self.epoch:
            return
        self.epoch = message.epoch
        self.holder = message.by if isinstance(message, Taken) else self.holder

    # -- pictures -------------------------------------------------------------------------
    def layers(self) -> list[OccupancyGrid]:
        return [self.map.layers[r] for r in self.map.order if r in self.map.layers]

    def extent(self) -> tuple[int, int, int, int]:
        """(x0, y0, width, height) of everything known, with a one-cell margin."""
        boxes = []
        for layer in self.layers():
            known = np.argwhere(layer.cells != UNKNOWN)
            if len(known):
                (i0, j0), (i1, j1) = known.min(axis=0), known.max(axis=0)
                ox, oy = layer.origin
                boxes.append((ox + j0, oy + i0, ox + j1, oy + i1))
        for view in self.robots.values():
            if view.pose is not None:
                boxes.append((view.pose[0], view.pose[1], view.pose[0], view.pose[1]))
        if not boxes:
            return 0, 0, 1, 1
        x0, y0 = min(b[0] for b in boxes) - 1, min(b[1] for b in boxes) - 1
        x1, y1 = max(b[2] for b in boxes) + 1, max(b[3] for b in boxes) + 1
        return x0, y0, x1 - x0 + 1, y1 - y0 + 1

    def grid(self) -> tuple[np.ndarray, int, int]:
        """The composed map over :meth:`extent`, and the team-frame cell of its [0, 0]."""
        x0, y0, w, h = self.extent()
        layers = [g.window(x0, y0, w, h) for g in self.layers()]
        cells = compose(layers) if layers else np.full((h, w), UNKNOWN, dtype=np.int8)
        return cells, x0, y0

    def picture(self, title: str = "") -> MapPicture:
        cells, x0, y0 = self.grid()
        poses = {r: (v.pose[0] - x0, v.pose[1] - y0, v.pose[2]) for r, v in self.robots.items() if v.pose}
        tracks = {r: [(x - x0, y - y0) for x, y in v.route()] for r, v in self.robots.items()}
        return MapPicture(cells, poses, tracks, title)
