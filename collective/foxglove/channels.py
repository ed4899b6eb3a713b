"""A team's samples as Foxglove messages: every sample as it came, and views derived from it.

Sans-I/O: a :class:`TeamChannels` is fed the samples a monitor sees (or a recording
holds) and answers with :class:`Out` messages, one topic each; ``sink`` logs them to an
MCAP file or a live server. The topics are listed in the README ("Watch in Foxglove").

Frames: ``map`` is Foxglove's (x east, y north, z up). ``team`` is the team frame of the
README (x east, y south, so z points down): a half turn about x from ``map``, which keeps
a grid's rows in the order of the world files'. Each robot has a frame of its own in
``team``, turned to its heading.
"""

from __future__ import annotations

import base64
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    Grid,
    LinePrimitive,
    LinePrimitiveLineType,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from collective.grid import EMPTY, FULL, UNKNOWN
from collective.heading import Heading
from collective.member import HeardEntry
from collective.observer import RobotView, TeamObserver
from collective.recording import KINDS, Record
from collective.render import COLOURS, ROBOT_COLOURS, axis_aligned
from collective.task import Task, TeamView
from collective.transport.codec import CodecError, decode
from collective.transport.keys import KeySpaceError, TeamKeys

#: A cell of the project's worlds is 16 inches (README, "Worlds"); Foxglove works in metres.
CELL_M = 16 * 0.0254
#: Grids are the heavy messages: a new set at most this often (seconds), and one at the end.
GRID_PERIOD = 0.5
#: Coverage (cells the drawings know) is counted at most this often.
DRAW_PERIOD = 0.1
MAP_FRAME, TEAM_FRAME = "map", "team"
SAMPLE, TEAM_STATE, ROBOT_STATE, ATTENTION = (
    "collective.Sample", "collective.TeamState", "collective.RobotState", "collective.Attention")
_S, _I, _B = {"type": "string"}, {"type": "integer"}, {"type": "boolean"}
#: JSON Schemas, in the subset Foxglove parses (every property typed). ``None`` marks
#: schemaless JSON, for messages whose keys are only known as they come (behaviors).
SCHEMAS: dict[str, dict[str, Any] | None] = {
    SAMPLE: {"type": "object", "title": SAMPLE,
             "description": "one sample of the key space; `value` is its payload decoded, unless a map tile",
             "properties": {"key": _S, "kind": _S,
                            "t": {"type": "number", "description": "seconds since the recording began"},
                            "payload": {"type": "string", "contentEncoding": "base64",
                                        "description": "the payload as it came (msgpack)"}}},
    TEAM_STATE: {"type": "object", "title": TEAM_STATE,
                 "properties": {"holder": {**_S, "description": "who holds the token"}, "epoch": _I,
                                "cells": {**_I, "description": "cells the task's drawing knows (coverage)"},
                                "robots": _I,
                                "rejected": {**_I, "description": "samples this monitor could not read"}}},
    ROBOT_STATE: {"type": "object", "title": ROBOT_STATE,
                  "properties": {"alive": _B,
                                 "winner": {**_S, "description": "the behavior that won the last arbitration"},
                                 "done": {**_S, "description": "why it finished its task (empty while it works)"},
                                 "fault": {**_S, "description": "a body or task failure it could not recover from"},
                                 "cells": {**_I, "description": "cells its own entries draw (its map layer)"},
                                 "rejections": {**_I, "description": "what the robot reported rejecting"},
                                 "x": _I, "y": _I, "heading": _S}},
    ATTENTION: None,
}
#: Each grid cell: the map value (-1 unknown, 0 empty, 1 full), then its colour, so the 3D
#: panel draws it in the PNG map's colours ("RGBA (separate fields)").
_FIELDS = [PackedElementField(name="occupancy", offset=0, type=PackedElementFieldNumericType.Int8)] + [
    PackedElementField(name=n, offset=1 + i, type=PackedElementFieldNumericType.Uint8)
    for i, n in enumerate(("red", "green", "blue", "alpha"))]
#: RGBA by cell value + 1 (unknown, empty, full).
_TEAM_PALETTE = np.array([[*COLOURS[v], 255] for v in (UNKNOWN, EMPTY, FULL)], dtype=np.uint8)


@dataclass(frozen=True)
class Out:
    """One message for one topic: a Foxglove message, or a JSON object whose schema is
    ``SCHEMAS[schema]``."""

    topic: str
    message: Any
    log_time: int   # nanoseconds since the epoch
    schema: str | None = None


def sample_topic(keys: TeamKeys, key: str) -> str:
    """The raw channel of a key: ``/<robot>/<kind>``, plus the first segment of an entry's
    path (``/r1/bb/pose``, ``/r1/bb/map``) or a body operation's."""
    try:
        robot, what, rest = keys.parse(key)
    except KeySpaceError:
        return "/unparsed"
    family = rest.split("/", 1)[0]
    return f"/{robot}/{what}/{family}" if family else f"/{robot}/{what}"


def holds_bytes(value: Any) -> bool:
    """Whether a decoded value carries raw bytes anywhere (a map tile's cells, say)."""
    if isinstance(value, (bytes, bytearray)):
        return True
    if isinstance(value, dict):
        return any(holds_bytes(v) for v in value.values())
    return isinstance(value, (list, tuple)) and any(holds_bytes(v) for v in value)


def jsonable(value: Any) -> Any:
    """A decoded msgpack value without bytes as JSON can hold it: odd floats as text."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return repr(value)  # msgpack extension types


def sample_message(t: float, kind: str, key: str, payload: bytes) -> dict[str, Any]:
    """The JSON of one raw sample (schema ``collective.Sample``). Binary values (map tiles)
    get no decoded view: the payload holds them already."""
    message: dict[str, Any] = {"key": key, "kind": kind, "t": t,
                               "payload": base64.b64encode(payload).decode()}
    if payload:
        try:
            value = decode(payload)
        except CodecError:
            return message  # kept as it came, in the payload; the monitor counts it as rejected
        if not holds_bytes(value):
            message["value"] = jsonable(value)
    return message


def sample_from_message(message: Any) -> Record:
    """The sample a ``collective.Sample`` message holds; ValueError if it holds none."""
    if not isinstance(message, dict) or message.get("kind") not in KINDS:
        raise ValueError("not a collective.Sample")
    t, key, payload = message.get("t"), message.get("key"), message.get("payload")
    if not isinstance(t, (int, float)) or not isinstance(key, str) or not isinstance(payload, str):
        raise ValueError("a collective.Sample needs t, key and payload")
    return Record(float(t), message["kind"], key, base64.b64decode(payload, validate=True))


def _colour(rgb: tuple[int, int, int], alpha: float = 1.0) -> Color:
    return Color(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=alpha)


def _yaw(heading: Heading) -> Quaternion:
    """A heading as a turn about the team frame's z (down): east is 0, south a quarter."""
    angle = (heading.value - 1) * math.pi / 2
    return Quaternion(x=0.0, y=0.0, z=math.sin(angle / 2), w=math.cos(angle / 2))


def _key(name: str) -> str:
    """A behavior's name as a Foxglove message path can name a field."""
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


class TeamChannels:
    """The Foxglove channels of one team, from its samples; ``started`` is the Unix time
    that sample times count from. What the grids show is what the team's task draws
    (:meth:`collective.task.Task.draw`): the team's drawing, and each robot's from its
    own entries alone."""

    def __init__(self, team: str, started: float, task: Task | None = None, grid_period: float = GRID_PERIOD,
                 draw_period: float = DRAW_PERIOD, cell_m: float = CELL_M) -> None:
        self.observer = TeamObserver(team, task=task)
        self.started = started
        self.grid_period, self.draw_period, self.cell_m = grid_period, draw_period, cell_m
        #: The last message of every derived topic (a live server sends it to a newcomer).
        self.latest: dict[str, Out] = {}
        self._sent: dict[str, Any] = {}
        self._cells: dict[str, int] = {}
        self._team_cells = 0
        #: The last drawings: the team's window (x0, y0, cells) and each robot's cells over it.
        self._drawn: tuple[int, int, np.ndarray, dict[str, np.ndarray]] | None = None
        self._dirty = False    # entries came since the last drawing
        self._stale = False    # the drawings changed since the last grids
        self._drawn_at = self._grids_at = -math.inf

    def take(self, t: float, kind: str, key: str, payload: bytes) -> list[Out]:
        """One sample at ``t`` seconds: its raw message, then every derived one it changed."""
        out = [Out(sample_topic(self.observer.keys, key), sample_message(t, kind, key, payload), self._ns(t), SAMPLE)]
        if isinstance(self.observer.take(key, payload, kind), HeardEntry):
            self._dirty = True
        out += self._changes(t)
        return out + self.due(t)

    def due(self, t: float) -> list[Out]:
        """Coverage, if entries came and the last drawing is ``draw_period`` old; the grids,
        if the drawings changed and the last grids are ``grid_period`` old."""
        out = self._redraw(t) if self._dirty and t - self._drawn_at >= self.draw_period else []
        return out + (self._grids(t) if self._stale and t - self._grids_at >= self.grid_period else [])

    def flush(self, t: float) -> list[Out]:
        """Everything not yet sent, now (at the end of a recording)."""
        out = self._redraw(t) if self._dirty else []
        return out + (self._grids(t) if self._stale else [])

    # -- derived messages ------------------------------------------------------------------
    def _ns(self, t: float) -> int:
        return int(round((self.started + t) * 1e9))

    def _out(self, topic: str, message: Any, t: float, schema: str | None = None) -> Out:
        out = self.latest[topic] = Out(topic, message, self._ns(t), schema)
        return out

    def _changed(self, topic: str, content: Any) -> bool:
        if self._sent.get(topic) == content:
            return False
        self._sent[topic] = content
        return True

    def _changes(self, t: float) -> list[Out]:
        o = self.observer
        out = []
        team = {"holder": o.holder or "", "epoch": o.epoch, "cells": self._team_cells,
                "robots": len(o.robots), "rejected": o.rejected}
        if self._changed("/team/state", team):
            out.append(self._out("/team/state", team, t, TEAM_STATE))
        for robot, v in sorted(o.robots.items()):
            state = self._robot_state(robot, v)
            if self._changed(f"/{robot}/state", state):
                out.append(self._out(f"/{robot}/state", state, t, ROBOT_STATE))
            ratings = {_key(b): r for b, r in sorted(v.ratings.items())}
            if ratings and self._changed(f"/{robot}/attention", ratings):
                out.append(self._out(f"/{robot}/attention", ratings, t, ATTENTION))
        # Poses and tracks: what the scene and the frames are drawn from.
        moved = tuple((r, v.pose, len(v.path), sum(map(len, v.track.values()))) for r, v in sorted(o.robots.items()))
        if any(v.pose for v in o.robots.values()) and self._changed("/scene", moved):
            out.append(self._out("/scene", self._scene(t), t))
            out.append(self._out("/tf", self._frames(t), t))
        return out

    def _robot_state(self, robot: str, v: RobotView) -> dict[str, Any]:
        state: dict[str, Any] = {"alive": v.alive, "winner": v.winner or "", "done": v.done or "",
                                 "fault": v.fault or "", "cells": self._cells.get(robot, 0),
                                 "rejections": v.rejections}
        if v.pose is not None:
            state.update(x=v.pose[0], y=v.pose[1], heading=v.pose[2].name.lower())
        return state

    def _redraw(self, t: float) -> list[Out]:
        o = self.observer
        view = o.view()
        team = o.display.draw(view)
        x0, y0, w, h = o.extent(team)
        cells = team.window(x0, y0, w, h)
        own = {r: o.display.draw(TeamView(view.members, {r: view.entries.get(r, [])})).window(x0, y0, w, h)
               for r in sorted(o.robots)}
        self._team_cells = int((cells != UNKNOWN).sum())
        self._cells = {r: int((c != UNKNOWN).sum()) for r, c in own.items()}
        last = self._drawn
        if last is None or last[:2] != (x0, y0) or not np.array_equal(last[2], cells) or last[3].keys() != own.keys() \
                or not all(np.array_equal(last[3][r], c) for r, c in own.items()):
            self._stale = True
        self._drawn, self._dirty, self._drawn_at = (x0, y0, cells, own), False, t
        return self._changes(t)

    def _grids(self, t: float) -> list[Out]:
        assert self._drawn is not None  # stale only after a drawing
        x0, y0, cells, own = self._drawn
        self._stale, self._grids_at = False, t
        out = [self._out("/map", self._grid(cells, x0, y0, t, _TEAM_PALETTE, 0.0), t)]
        for i, (robot, layer) in enumerate(own.items()):
            r, g, b = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
            # A robot's own drawing over the team's: what it knows tinted its colour, the rest clear.
            palette = np.array([[0, 0, 0, 0], [r, g, b, 120], [*COLOURS[FULL], 255]], dtype=np.uint8)
            out.append(self._out(f"/{robot}/map", self._grid(layer, x0, y0, t, palette, -0.01 * (i + 1)), t))
        return out

    def _grid(self, cells: np.ndarray, x0: int, y0: int, t: float, palette: np.ndarray, z: float) -> Grid:
        h, w = cells.shape
        data = np.empty((h, w, 5), dtype=np.uint8)
        data[..., 0] = cells.astype(np.int8).view(np.uint8)
        data[..., 1:] = palette[cells.astype(np.int16) + 1]
        m = self.cell_m
        return Grid(timestamp=Timestamp.from_epoch_secs(self.started + t), frame_id=TEAM_FRAME,
                    pose=Pose(position=Vector3(x=x0 * m, y=y0 * m, z=z), orientation=Quaternion(w=1.0)),
                    column_count=w, cell_size=Vector2(x=m, y=m), row_stride=5 * w, cell_stride=5,
                    fields=_FIELDS, data=data.tobytes())

    def _centre(self, x: int, y: int, z: float = 0.0) -> Vector3:
        return Vector3(x=(x + 0.5) * self.cell_m, y=(y + 0.5) * self.cell_m, z=z * self.cell_m)

    def _scene(self, t: float) -> SceneUpdate:
        stamp, m = Timestamp.from_epoch_secs(self.started + t), self.cell_m
        entities = []
        for i, (robot, v) in enumerate(sorted(self.observer.robots.items())):
            rgb = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
            route = axis_aligned(v.route())
            lines = [LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.12 * m, color=_colour(rgb, 0.8),
                                   points=[Point3(x=(x + 0.5) * m, y=(y + 0.5) * m, z=-0.02 * m) for x, y in route])
                     ] if len(route) > 1 else []
            if v.pose is None:
                entities.append(SceneEntity(timestamp=stamp, frame_id=TEAM_FRAME, id=f"robot/{robot}", lines=lines))
                continue
            x, y, heading = v.pose
            # The robot is drawn standing on the floor: up is -z in the team frame.
            # The arrow starts behind the centre and points out of the robot's front.
            arrow = Pose(position=Vector3(x=(x + 0.5 - 0.4 * heading.dx) * m, y=(y + 0.5 - 0.4 * heading.dy) * m,
                                          z=-0.55 * m), orientation=_yaw(heading))
            entities.append(SceneEntity(
                timestamp=stamp, frame_id=TEAM_FRAME, id=f"robot/{robot}", lines=lines,
                cubes=[CubePrimitive(pose=Pose(position=self._centre(x, y, -0.25), orientation=_yaw(heading)),
                                     size=Vector3(x=0.5 * m, y=0.5 * m, z=0.5 * m), color=_colour(rgb))],
                arrows=[ArrowPrimitive(pose=arrow, shaft_length=0.5 * m, shaft_diameter=0.12 * m,
                                       head_length=0.3 * m, head_diameter=0.3 * m, color=_colour(rgb))],
                texts=[TextPrimitive(pose=Pose(position=self._centre(x, y, -1.1), orientation=Quaternion(w=1.0)),
                                     billboard=True, font_size=14.0, scale_invariant=True,
                                     color=_colour((0, 0, 0)), text=robot)]))
        return SceneUpdate(entities=entities)

    def _frames(self, t: float) -> FrameTransforms:
        stamp = Timestamp.from_epoch_secs(self.started + t)
        frames = [FrameTransform(timestamp=stamp, parent_frame_id=MAP_FRAME, child_frame_id=TEAM_FRAME,
                                 translation=Vector3(), rotation=Quaternion(x=1.0, y=0.0, z=0.0, w=0.0))]
        for robot, v in sorted(self.observer.robots.items()):
            if v.pose is not None:
                frames.append(FrameTransform(timestamp=stamp, parent_frame_id=TEAM_FRAME, child_frame_id=robot,
                                             translation=self._centre(v.pose[0], v.pose[1]),
                                             rotation=_yaw(v.pose[2])))
        return FrameTransforms(transforms=frames)
