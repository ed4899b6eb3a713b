"""The search task as a :class:`~collective.task.Task`: find the light targets of a world.

The authors' search before the thesis (McClain et al., ACMSE 2004; Barnhard et al., ICAI
2004): robots look for light targets and tell each other what they found. Here every
robot maps as it goes (the mapping task's sensing, map builder and actuators), and four
rated behaviors drive it (:mod:`collective.search.behaviors`).

Options:

* ``expect``: how many targets the mission has, as its briefing says (never where).
  With ``expect`` N the team is done once it has confirmed N targets; with 0 (unknown)
  once nothing reachable is left unsearched. ``collective sim`` tells the robots how
  many targets its world holds unless ``--expect`` says otherwise; a robot on its own
  (``collective run``) is told by its TOML's ``[task]`` table.
* ``reach``: a target counts only once a robot has stood on it.

Report figures: ``targets`` (in the world), ``targets_found`` (of those, how many a
robot's confirmation locates within one cell), ``false_targets`` (confirmations that
locate none), ``first_found_step`` and ``last_found_step`` (the confirming robot's cycle
when the first and the last of the found targets were confirmed), ``searched`` (the
share of reachable cells the team has searched) and ``sightings``.
"""

from __future__ import annotations

from typing import Sequence

from collective.arbiter import Arbiter, Cycle
from collective.body import Body
from collective.mapping.actuation import ActuatorManagement, MotionSettling
from collective.mapping.mapper import MapBuilder
from collective.mapping.sensing import SensorManagement
from collective.mapping.task import TASK as MAPPING
from collective.search.behaviors import Avoid, Confirm, Explore, HomeIn
from collective.search.board import SCHEMA, SearchBoard, chebyshev, tile_of
from collective.search.sensing import LightSensing
from collective.task import BaseTask, Drawing, Option, RobotSetup, TaskRobot, TeamView

Cell = tuple[int, int]


def search_cycle(body: Body, arbiter: Arbiter) -> Cycle[SearchBoard]:
    """Settling a motion left unanswered, sensing, the map builder and light sensing; then
    confirm, avoid, home in and explore through the arbiter (listed in that order, which
    breaks ties); then actuators."""
    actuators = ActuatorManagement(body)
    return Cycle(sensors=[MotionSettling(actuators), SensorManagement(body), MapBuilder(), LightSensing()],
                 behaviors=[Confirm(), Avoid(), HomeIn(), Explore()],
                 actuators=[actuators],
                 arbiter=arbiter)


class SearchTask(BaseTask):
    """Find every light target: explore what nobody has searched, home in, confirm."""

    name = "search"
    summary = "find the world's light targets: explore, home in on light, confirm (the authors' 2004 search)"
    options = (Option("expect", 0, "how many targets the mission has (0: unknown, search everything reachable)",
                      minimum=0),
               Option("reach", False, "a target counts only once a robot has stood on it"))
    schema = SCHEMA

    def build(self, setup: RobotSetup, body: Body, arbiter: Arbiter) -> TaskRobot:
        return TaskRobot(SearchBoard(setup), search_cycle(body, arbiter))

    def done(self, board: SearchBoard) -> str | None:
        expect = int(board.option("expect"))
        if expect and len(board.target_cells()) >= expect:
            return "found"
        if board.exhausted and board.pursuit is None and not board.open_sightings():
            return "searched"
        return None

    def team_done(self, reasons: Sequence[str]) -> str:
        return "found" if "found" in reasons else super().team_done(reasons)

    # -- what a run shows ----------------------------------------------------------------------
    @staticmethod
    def _found(view: TeamView) -> list[tuple[Cell, int]]:
        """Every robot's confirmations: (cell, step)."""
        out = []
        for robot in view.members:
            for e in view.own(robot, "found/"):
                out.append(((e.value[0], e.value[1]), e.value[2]))
        return out

    @staticmethod
    def _searched(view: TeamView) -> set[Cell]:
        cells: set[Cell] = set()
        for robot in view.members:
            for e in view.own(robot, "searched/"):
                where = tile_of(e.path)
                if where is None:
                    continue
                tx, ty = where
                for j, row in enumerate(e.value):
                    cells.update((16 * tx + i, 16 * ty + j) for i in range(16) if row >> i & 1)
        return cells

    @staticmethod
    def _sightings(view: TeamView) -> list[list[object]]:
        return [e.value for robot in view.members for e in view.own(robot, "sighting/")]

    def figures(self, view: TeamView) -> dict[str, object]:
        found = self._found(view)
        figures: dict[str, object] = {"sightings": len(self._sightings(view))}
        if view.world is None:
            return figures
        world = view.world
        when = {}
        for target in world.targets:
            steps = [s for cell, s in found if chebyshev(cell, target) <= 1]
            if steps:
                when[target] = min(steps)
        reachable = world.reachable(view.starts)
        searched = sum(1 for x, y in self._searched(view)
                       if 0 <= x < world.width and 0 <= y < world.height and reachable[y, x])
        figures.update({
            "targets": len(world.targets),
            "targets_found": len(when),
            "false_targets": sum(1 for cell, _ in found if all(chebyshev(cell, t) > 1 for t in world.targets)),
            "first_found_step": min(when.values(), default=None),
            "last_found_step": max(when.values(), default=None),
            "searched": round(searched / max(int(reachable.sum()), 1), 4),
        })
        return figures

    def progress(self, view: TeamView) -> str:
        figures = self.figures(view)
        if "targets" not in figures:
            return f"found {len(self._found(view))}"
        return f"found {figures['targets_found']}/{figures['targets']}, searched {100 * figures['searched']:5.1f}%"

    def draw(self, view: TeamView) -> Drawing:
        drawing = MAPPING.draw(view)
        marks: dict[str, list[Cell]] = {}
        if view.world is not None:
            marks["targets"] = list(view.world.targets)
        marks["sightings"] = [(v[0], v[1]) for v in self._sightings(view) if v[3] != "confirmed"]
        marks["confirmed"] = [cell for cell, _ in self._found(view)]
        drawing.marks = marks
        return drawing


TASK = SearchTask()
