"""What a bystander can know of a team from its key space: its board, poses, the token.

A :class:`TeamObserver` is fed raw samples (key, payload, kind) from a live
subscription or a recording. Samples go through the same :class:`~collective.member.Intake`
a robot uses, entries are validated by the team's task schema and merged into one
board, and per robot it keeps the pose, track, last arbitration, whether it is done and
whether it is alive, how much it reported rejecting, plus who holds the token. What the
map or marks look like is the task's business (:meth:`collective.task.Task.draw`). It
never writes to the team. Pure: no Zenoh here, so live views and recordings share it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from collective.blackboard import Blackboard, Entry
from collective.display import Display
from collective.grid import UNKNOWN
from collective.heading import Heading
from collective.member import Heard, HeardAlive, HeardEntry, HeardOther, HeardRing, Intake
from collective.render import MapPicture
from collective.ring import Taken
from collective.task import CORE_SCHEMA, Drawing, Task, TeamView
from collective.transport.codec import CodecError, decode
from collective.transport.keys import TeamKeys

Pose = tuple[int, int, Heading]


@dataclass
class RobotView:
    """What is known of one robot."""

    pose: Pose | None = None
    path: list[tuple[int, int]] = field(default_factory=list)   # poses as they were seen
    track: dict[int, list[tuple[int, int]]] = field(default_factory=dict)  # first visits, by chunk
    winner: str | None = None
    ratings: dict[str, float] = field(default_factory=dict)
    #: Why the robot finished its task (``None`` while it works).
    done: str | None = None
    fault: str | None = None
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
    """A team's state, from its samples, as its task sees it."""

    def __init__(self, team: str, members: list[str] | None = None, task: Task | None = None) -> None:
        if task is None:
            from collective.tasks import DEFAULT_TASK, load_task

            task = load_task(DEFAULT_TASK)
        self.task = task
        self.display = Display(task)
        self.keys = TeamKeys(team)
        self.members = list(members or [])
        self.intake = Intake(self.keys, members)
        schema = CORE_SCHEMA + task.schema
        self.board = Blackboard("observer", validator=schema.check)
        self.robots: dict[str, RobotView] = {m: RobotView() for m in self.members}
        self.holder: str | None = None
        self.epoch = 0
        self.samples = 0
        #: The latest entry the task's schema refused (a team running another task, say).
        self.schema_refused = ""

    @property
    def rejected(self) -> int:
        """Samples that could not be used: malformed, not the team's, or refused by the schema."""
        return self.intake.rejected

    def robot(self, name: str) -> RobotView:
        view = self.robots.get(name)
        if view is None:
            view = self.robots[name] = RobotView()
        return view

    def take(self, key: str, payload: bytes, kind: str = "put") -> Heard | None:
        """One sample (``kind``: ``put``, ``delete``, ``alive`` or ``gone``); returns what it
        was, ``None`` when rejected."""
        self.samples += 1
        heard = self.intake.take(key, payload, kind)
        if isinstance(heard, HeardAlive):
            self.robot(heard.robot).alive = heard.alive
        elif isinstance(heard, HeardEntry):
            self.merge([heard.entry])
        elif isinstance(heard, HeardRing):
            message = heard.message
            if message.epoch >= self.epoch:
                self.epoch = message.epoch
                if isinstance(message, Taken):
                    self.holder = message.by
        elif isinstance(heard, HeardOther) and heard.kind == "log":
            try:
                event = decode(payload)
            except CodecError:
                event = None
            if isinstance(event, dict) and event.get("kind") == "rejected":
                self.robot(heard.robot).rejections += 1
        return heard

    def merge(self, entries: list[Entry]) -> None:
        """Entries from anywhere (samples, or the team's queryables): keep the newest of each."""
        result = self.board.merge(entries)
        for _, why in result.rejected:
            self.intake.reject(why)  # every reason names its entry
            self.schema_refused = why
        for e in result.accepted:
            self._note(e)

    def _note(self, e: Entry) -> None:
        view = self.robot(e.owner)
        if e.deleted:
            if e.path in ("done", "fault"):  # taken back: working again, or the body answers again
                setattr(view, e.path, None)
            return
        v = e.value
        if e.path == "pose":
            view.pose = (v[0], v[1], Heading(v[2]))
            if not view.path or view.path[-1] != (v[0], v[1]):
                view.path.append((v[0], v[1]))
        elif e.path.startswith("track/") and e.path[6:].isdigit():
            view.track[int(e.path[6:])] = list(zip(v[::2], v[1::2]))
        elif e.path == "winner":
            view.winner = v
        elif e.path.startswith("attention/"):
            view.ratings[e.path.split("/", 1)[1]] = float(v)
        elif e.path == "done":
            view.done = v
        elif e.path == "fault":
            view.fault = v

    # -- the team as its task sees it -------------------------------------------------------------
    def view(self, world: object = None, starts: list[Pose] | None = None,
             options: dict[str, object] | None = None) -> TeamView:
        """The team as heard so far (with the world, starts and task options when the
        caller knows them: a simulation's world process does)."""
        members = self.members or sorted(self.robots)
        return TeamView.of(members, self.board.snapshot(), world, starts or [], options)

    def drawing(self) -> Drawing:
        return self.display.draw(self.view())

    def extent(self, drawing: Drawing) -> tuple[int, int, int, int]:
        """(x0, y0, width, height) of everything known, with a one-cell margin."""
        boxes = []
        if drawing.cells is not None:
            known = np.argwhere(drawing.cells != UNKNOWN)
            if len(known):
                (i0, j0), (i1, j1) = known.min(axis=0), known.max(axis=0)
                ox, oy = drawing.origin
                boxes.append((ox + j0, oy + i0, ox + j1, oy + i1))
        for cells in drawing.marks.values():
            boxes += [(x, y, x, y) for x, y in cells]
        for view in self.robots.values():
            boxes += [(x, y, x, y) for x, y in view.route()]
        if not boxes:
            return 0, 0, 1, 1
        x0, y0 = min(b[0] for b in boxes) - 1, min(b[1] for b in boxes) - 1
        x1, y1 = max(b[2] for b in boxes) + 1, max(b[3] for b in boxes) + 1
        return x0, y0, x1 - x0 + 1, y1 - y0 + 1

    def grid(self) -> tuple[np.ndarray, int, int]:
        """The task's cells over :meth:`extent`, and the team-frame cell of its [0, 0]."""
        drawing = self.drawing()
        x0, y0, w, h = self.extent(drawing)
        return drawing.window(x0, y0, w, h), x0, y0

    def picture(self, title: str = "") -> MapPicture:
        drawing = self.drawing()
        x0, y0, w, h = self.extent(drawing)
        cells = drawing.window(x0, y0, w, h)
        poses = {r: (v.pose[0] - x0, v.pose[1] - y0, v.pose[2]) for r, v in self.robots.items() if v.pose}
        tracks = {r: [(x - x0, y - y0) for x, y in v.route()] for r, v in self.robots.items()}
        marks = {label: [(x - x0, y - y0) for x, y in at] for label, at in drawing.marks.items()}
        return MapPicture(cells, poses, tracks, title, marks)

