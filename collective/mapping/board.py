"""The mapping task's view of a robot's blackboard.

Behaviors stay independent: everything they share is on the blackboard. This wrapper
only derives, from the board's entries, what every mapping behavior needs to look up
fast: the composed team map (from ``map/<tx>/<ty>`` tiles), where teammates are
(``pose``), and which cells anyone has driven through (``track/<k>``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Callable, Iterable, Mapping

from collective.blackboard import Entry
from collective.body import BodySpec
from collective.grid import DEFAULT_BOUND, FULL, Tile, TileError
from collective.heading import Heading, step
from collective.mapping.coordination import Claim, read_claim
from collective.mapping.declarations import SCHEMA
from collective.mapping.rays import SonarMargin, sonar_ray
from collective.task import RobotSetup, Schema
from collective.taskboard import TaskBoard
from collective.teamcopy import Shared, team_copy
from collective.teammap import MAP_PREFIX, MergeRule, TeamLayers, TeamMap, parse_tile_path


@dataclass
class MappingConfig:
    """What a robot needs to know about itself and its team for the mapping task."""

    robot: str
    team: list[str]
    start: tuple[int, int, Heading]
    cell_inches: int = 16
    sonar_range_inches: int = 240
    #: How many times a zero sonar reading is re-read before it counts as "no echo".
    zero_retries: int = 3
    #: How near a cell edge a reading says nothing about the cells either side of it.
    sonar_margin: SonarMargin = field(default_factory=lambda: SonarMargin.of(BodySpec()))
    rule: MergeRule = MergeRule.MASTER_COPY
    bound: int = DEFAULT_BOUND

    @property
    def range_cells(self) -> int:
        return self.sonar_range_inches // self.cell_inches


class MappingCopy(TeamLayers):
    """The team's layers, plus every robot's claim as last heard: every exploring robot
    weighs its teammates' claims every cycle, and a team in one process reads each claim
    once, when it is published, not once per reader and cycle."""

    paths = TeamLayers.paths + ("claim",)

    def __init__(self, team: list[str], rule: MergeRule, bound: int) -> None:
        super().__init__(team, rule, bound)
        #: Each robot's claim (none: it goes for nothing), as its latest entry says.
        self.claims: dict[str, Claim] = {}

    def take(self, e: Entry) -> None:
        if e.path == "claim" and e.deleted:
            self.derive(e)  # a tombstone says what a claim of none does
        else:
            super().take(e)

    def derive(self, e: Entry) -> None:
        if e.path == "claim":
            claim = read_claim(e.owner, e.value)
            if claim is None:
                self.claims.pop(e.owner, None)
            else:
                self.claims[e.owner] = claim
        else:
            super().derive(e)


class MappingBoard(TaskBoard):
    """A task board plus the team map derived from the teammates' tiles."""

    def __init__(self, config: MappingConfig, clock: Callable[[], float] = time.time,
                 recovered: Iterable[Entry] = (), options: dict[str, object] | None = None,
                 schema: Schema = Schema(), body: BodySpec | None = None, shared: Shared | None = None) -> None:
        """``schema``: a task's own paths on top of the mapping ones (a task built on the map);
        ``body``: the body's spec, when it says more than the config's cell and sonar;
        ``shared``: what the process's boards share (its team's layers among them)."""
        self.config = config
        team = team_copy(shared, lambda: MappingCopy(config.team, config.rule, config.bound))
        if not isinstance(team, MappingCopy):
            raise TypeError("a mapping board shares its team copy only with boards of a task built on the map")
        self.map = TeamMap(config.robot, config.team, config.rule, config.bound, team, clock)
        #: Every robot's claim as last heard (the team copy's, read only).
        self.stand_claims: Mapping[str, Claim] = MappingProxyType(team.claims)
        setup = RobotSetup(config.robot, list(config.team), config.start,
                           body or BodySpec(config.cell_inches, config.sonar_range_inches),
                           dict(options or {}), clock, list(recovered), shared)
        # The task's own declarations win a shared path; poses and tracks lie within the map.
        super().__init__(setup, schema + SCHEMA, team, config.bound)

    def recover(self, e: Entry) -> None:
        """Take back this robot's own map layer and track after a restart."""
        super().recover(e)
        where = parse_tile_path(e.path)
        if where is None and e.path.startswith(MAP_PREFIX):
            self.reject(f"own {e.path}: not a tile's path (map/<tx>/<ty>)")
            return
        if where is not None:
            try:
                tile = Tile.from_wire(e.value, self.config.bound)
            except TileError as err:
                self.reject(f"own {e.path}: {err}")
                return
            self.map.own.load_tile(tile)
            self.map.own.take_dirty()
            self.map.recompose(*where)

    # -- derived knowledge ----------------------------------------------------------------
    def check(self, e: Entry) -> str | None:
        """Why a teammate's entry is unusable (checked before the board stores it)."""
        why = super().check(e)
        if why is not None or e.deleted:
            return why
        if e.path.startswith(MAP_PREFIX):
            where = parse_tile_path(e.path)
            if where is None:
                return f"{e.owner}/{e.path}: not a tile's path (map/<tx>/<ty>)"
            try:
                origin = Tile.check_wire(e.value, self.config.bound)
            except TileError as err:
                return f"{e.owner}/{e.path}: {err}"
            if origin != where:
                return f"{e.owner}/{e.path}: tile origin does not match its path"
        return None

    # -- own state ------------------------------------------------------------------------
    def set_pose(self, x: int, y: int, heading: Heading, writer: str = "actuators") -> None:
        """Record where this robot is; a new cell joins its track, and its own cell is free."""
        super().set_pose(x, y, heading, writer)
        self.map.observe(x, y, 1, 0, 1, False, self.clock())

    def publish(self) -> int:
        """Put the map tiles this robot changed on its board; returns how many."""
        return self.map.publish(self.blackboard)

    # -- questions behaviors ask ----------------------------------------------------------
    def reading(self, side: str) -> int | None:
        """The side's sonar in inches from this cycle's sensing; ``None`` = no echo."""
        return self.blackboard.read(_SONAR_PATH[side])

    def side_state(self, side: str) -> str:
        """``teammate``, ``blocked`` (sonar or map says an object) or ``free``, for the
        neighbouring cell on ``side``."""
        nxt = step(self.cell, self.heading.relative(side))
        if self.teammate_at(nxt) is not None:
            return "teammate"
        if self.echo_cells(side)[0] == 1:
            return "blocked"
        return "blocked" if self.map.view.get(*nxt) == FULL else "free"

    def echo_cells(self, side: str) -> tuple[int, int]:
        """How many cells away the object the side's sonar echoes from is, at the nearest
        and the farthest ((0, 0): no echo): a reading near a cell edge may come from
        either cell beside it, and the map leaves both unmarked
        (:func:`~collective.mapping.rays.sonar_ray`)."""
        r = self.reading(side)
        if r is None:
            return 0, 0
        cfg = self.config
        ray = sonar_ray(self.heading, r, cfg.cell_inches, cfg.sonar_range_inches, cfg.sonar_margin)
        return ray.empty + 1, ray.empty + (1 if ray.hit else 2)

    def side_free(self, side: str) -> bool:
        """Whether the neighbouring cell on ``side`` can be driven into now."""
        return self.side_state(side) == "free"


_SONAR_PATH = {side: f"sonar/{side}" for side in ("front", "right", "back", "left")}
