"""Scoring a team's map against ground truth, the run report, and its picture.

Everything here works on per-robot map layers (each robot's own observations), so a
team in one process and a team of processes over Zenoh are scored the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Sequence

import numpy as np

from collective.blackboard import Entry
from collective.grid import EMPTY, FULL, TILE, UNKNOWN, OccupancyGrid, Tile, TileError
from collective.heading import Heading
from collective.render import MapPicture
from collective.sim.world import World
from collective.task import Drawing
from collective.teammap import MAP_SECTION, compose, parse_tile_path

Pose = tuple[int, int, Heading]


def window(grid: OccupancyGrid, world: World) -> np.ndarray:
    """A grid over the world's extent plus its one-cell border (so index = cell + 1)."""
    return grid.window(-1, -1, world.width + 2, world.height + 2)


def _padded(world: World, reachable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    blocked = np.ones((world.height + 2, world.width + 2), dtype=bool)
    blocked[1:-1, 1:-1] = world.blocked
    reach = np.zeros_like(blocked)
    reach[1:-1, 1:-1] = reachable
    return blocked, reach


def score(world: World, reachable: np.ndarray, team: np.ndarray) -> tuple[float, float]:
    """(coverage, accuracy) of a composed map over the world window."""
    blocked, reach = _padded(world, reachable)
    known = team != UNKNOWN
    coverage = float((known & reach).sum() / max(reach.sum(), 1))
    correct = ((team == FULL) & blocked) | ((team == EMPTY) & ~blocked)
    accuracy = float(correct.sum() / max(known.sum(), 1))
    return coverage, accuracy


def coverage_of(world: World, starts: list[Pose], layers: Sequence[OccupancyGrid]) -> float:
    """The fraction of reachable cells the layers know between them."""
    if not layers:
        return 0.0
    return score(world, world.reachable(starts), compose([window(g, world) for g in layers]))[0]


def coverage_live(world: World, survivors: Sequence[tuple[int, int]], bodies: Sequence[tuple[int, int]],
                  layers: Sequence[OccupancyGrid]) -> float:
    """Coverage of what the surviving robots (at ``survivors``) can still reach, the
    bodies of dead or hung robots (at ``bodies``) being walls: 1.0 when everything
    unknown lies behind a body."""
    if not survivors:
        return 0.0
    blocked = world.blocked.copy()
    for x, y in bodies:
        blocked[y, x] = True
    starts = [(x, y, Heading.NORTH) for x, y in survivors]
    alive = World(world.name, blocked, starts, world.cell_inches, world.sonar_range_ft)
    return coverage_of(alive, starts, layers)


def percentiles_ms(seconds: list[float]) -> tuple[float, float]:
    """(p50, p99) in milliseconds; zeros when nothing was measured."""
    if not seconds:
        return 0.0, 0.0
    ordered = sorted(seconds)
    return (round(1000 * ordered[len(ordered) // 2], 4),
            round(1000 * ordered[min(len(ordered) - 1, int(len(ordered) * 0.99))], 4))


def map_figures(world: World, starts: list[Pose], layers: Sequence[OccupancyGrid]) -> dict[str, float]:
    """Coverage, accuracy and overlap of the robots' own map layers (team order)."""
    reachable = world.reachable(starts)
    own = [window(g, world) for g in layers]
    composed = compose(own)
    coverage, accuracy = score(world, reachable, composed)
    _, reach = _padded(world, reachable)
    team_known = int(((composed != UNKNOWN) & reach).sum())
    # Nothing known (every robot lost at once) is no overlap, not -1.
    overlap = sum(int(((g != UNKNOWN) & reach).sum()) for g in own) / team_known - 1.0 if team_known else 0.0
    return {"coverage": round(coverage, 4), "accuracy": round(accuracy, 4), "overlap": round(overlap, 4)}


#: The coverage at which ``t90`` is taken (Explore-Bench's T90).
T90_COVERAGE = 0.9


@dataclass
class Timeline:
    """What a run did over time, fed as it runs: the team's coverage step by step, and
    where every robot stood at every one of its steps.

    It gives ``t90`` (the team step at which the robots' maps between them first cover
    90% of the reachable cells), ``travel_overlap`` (the share of robot-steps spent on a
    cell a teammate had stood on before, and so had already sensed from there) and
    ``straggler`` (how long the last robot went on moving after the first stopped, as a
    share of the makespan). Sans-I/O: the team in one process and the world process of a
    team over Zenoh feed it the same way (README, "collective sim").
    """

    world: World
    starts: list[Pose]
    members: list[str]
    t90: int | None = None
    robot_steps: int = 0
    repeated: int = 0
    team_steps: int = 0
    _known: np.ndarray = field(init=False, repr=False)
    _reach: np.ndarray = field(init=False, repr=False)
    _reach_total: int = field(init=False, default=1)
    _known_reach: int = field(init=False, default=0)
    _visits: dict[tuple[int, int], int] = field(init=False, default_factory=dict, repr=False)
    _poses: dict[str, Pose] = field(init=False, default_factory=dict, repr=False)
    _last_move: dict[str, int] = field(init=False, default_factory=dict, repr=False)
    #: The paths :meth:`learn` takes anything from (a board listener can ask for only these).
    PATHS: ClassVar[tuple[str, ...]] = (MAP_SECTION + "/",)

    def __post_init__(self) -> None:
        _, self._reach = _padded(self.world, self.world.reachable(self.starts))
        self._reach_total = max(int(self._reach.sum()), 1)
        self._known = np.zeros_like(self._reach)
        self._bits = {r: 1 << i for i, r in enumerate(self.members)}

    @property
    def coverage(self) -> float:
        return self._known_reach / self._reach_total

    def learn(self, entry: Entry) -> None:
        """Take in an entry a robot wrote; its map tiles add to what the team knows."""
        where = parse_tile_path(entry.path)
        if where is None or entry.deleted:
            return
        try:
            tile = Tile.from_wire(entry.value)
        except TileError:
            return  # the boards reject it too; it teaches the team nothing
        # The window's index is cell + 1 (its one-cell border).
        x0, y0 = tile.tx * TILE + 1, tile.ty * TILE + 1
        h, w = self._known.shape
        i0, j0, i1, j1 = max(y0, 0), max(x0, 0), min(y0 + TILE, h), min(x0 + TILE, w)
        if i0 >= i1 or j0 >= j1:
            return
        seen = tile.cells[i0 - y0:i1 - y0, j0 - x0:j1 - x0] != UNKNOWN
        known, reach = self._known[i0:i1, j0:j1], self._reach[i0:i1, j0:j1]
        fresh = seen & ~known
        self._known_reach += int((fresh & reach).sum())
        known |= fresh

    def stood(self, robot: str, pose: Pose, team_step: int) -> None:
        """One step of ``robot``, over by the team's step ``team_step``, after which it is
        at ``pose`` (robots in their own processes cycle at their own pace: the team's
        clock is its fastest robot's cycles)."""
        cell = (pose[0], pose[1])
        bit = self._bits.get(robot, 0)
        before = self._visits.get(cell, 0)
        self.robot_steps += 1
        if before & ~bit:
            self.repeated += 1
        self._visits[cell] = before | bit
        if self._poses.get(robot) != pose:
            self._poses[robot] = pose
            self._last_move[robot] = team_step

    def step_done(self, team_step: int) -> None:
        """The team has finished step ``team_step`` (every robot one cycle)."""
        self.team_steps = team_step
        if self.t90 is None and self.coverage >= T90_COVERAGE:
            self.t90 = team_step

    def figures(self) -> dict[str, object]:
        """``t90`` (``None`` if never reached), ``travel_overlap`` and ``straggler``."""
        stops = [self._last_move.get(r, 0) for r in self.members]
        return {"t90": self.t90,
                "travel_overlap": round(self.repeated / max(self.robot_steps, 1), 4),
                "straggler": straggler(stops, self.team_steps)}


def straggler(stops: Sequence[int], makespan: int) -> float:
    """Steps between the first and the last robot's final move, as a share of the makespan.

    A robot has stopped once it never moves again, whether it is done or holds still
    while teammates finish: a team whose robots all wait for one is caught as much as
    a team whose robots went home.
    """
    if not stops or makespan <= 0:
        return 0.0
    return round((max(stops) - min(stops)) / makespan, 4)


def steps_x_n(team_steps: int, robots: int, solo_steps: int) -> float:
    """The team's makespan times its size over one robot's (1.0: N robots take 1/N the time)."""
    return round(team_steps * robots / max(solo_steps, 1), 4)


#: What every report has; the rest (the timeline's figures and the task's) are shown on
#: the summary line.
RUN_KEYS = frozenset({"world", "task", "robots", "seed", "done", "steps", "robot_steps", "ring", "wall_s",
                      "transport", "faults", "survivors", "faulted", "failed_cycles", "exited", "rejected", "faults_not_done",
                      "lost_entries", "coverage_live"})
#: Keys a task's figures may not take: the run's own and the timeline's.
RESERVED_KEYS = RUN_KEYS | {"t90", "travel_overlap", "straggler", "steps_x_n"}


def build_report(world: World, seed: int, starts: list[Pose], robot_steps: list[int], done: str,
                 rotations: int, hops: list[float], wall_s: float, task: str,
                 figures: dict[str, object], timeline: Timeline | None = None,
                 solo_steps: int | None = None) -> dict[str, object]:
    """The run report: what every run has, the run's timeline figures when it was kept,
    the steps x N ratio when one robot's steps on the same world and seed are given,
    then the task's own figures."""
    p50, p99 = percentiles_ms(hops)
    timed = {} if timeline is None else timeline.figures()
    if solo_steps is not None and done != "interrupted":  # no ratio of a run cut short
        timed["steps_x_n"] = steps_x_n(max(robot_steps, default=0), len(starts), solo_steps)
    return {
        "world": world.name,
        "task": task,
        "robots": len(starts),
        "seed": seed,
        "done": done,
        "steps": max(robot_steps, default=0),
        "robot_steps": list(robot_steps),
        **timed,
        **figures,
        "ring": {"rotations": rotations, "hop_ms_p50": p50, "hop_ms_p99": p99},
        "wall_s": round(wall_s, 3),
    }


def picture(world: World, drawing: Drawing, poses: dict[str, Pose],
            paths: dict[str, list[tuple[int, int]]], title: str = "") -> MapPicture:
    """A task's drawing over the world (with its one-cell border), robots and tracks on it.

    Cells the task does not draw show the world's walls, so a task that draws only marks
    still shows where it happens.
    """
    h, w = world.height + 2, world.width + 2
    if drawing.cells is None:
        cells = np.full((h, w), EMPTY, dtype=np.int8)
        cells[1:-1, 1:-1][world.blocked] = FULL
        cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = FULL
    else:
        cells = drawing.window(-1, -1, w, h)  # the world and its border: index = cell + 1
    shifted = {r: (x + 1, y + 1, hd) for r, (x, y, hd) in poses.items()}
    tracks = {r: [(x + 1, y + 1) for x, y in path] for r, path in paths.items()}
    marks = {label: [(x + 1, y + 1) for x, y in at] for label, at in drawing.marks.items()}
    return MapPicture(cells, shifted, tracks, title, marks)
