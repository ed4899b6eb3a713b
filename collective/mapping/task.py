"""The mapping task as a :class:`~collective.task.Task`: the runtime's first task, not its only one.

Options: ``merge`` (how a robot composes its teammates' layers: the thesis's
``master-copy``, or ``latest``). Report figures: ``coverage`` and ``accuracy`` of the
composed team map against the world's ground truth, and ``overlap`` (per-robot
coverage summed, minus one). Pictures: the composed map.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

from collective.mapping.declarations import MERGE_RULES, SCHEMA
from collective.task import BaseTask, Drawing, Option, RobotSetup, TaskRobot, TeamView

if TYPE_CHECKING:
    from collective.arbiter import Arbiter
    from collective.body import Body
    from collective.grid import OccupancyGrid
    from collective.mapping.board import MappingBoard

# The machinery (numpy, the map, the cycle) loads when a robot is built or a map shown:
# looking the task up for its options (`collective sim --help`) must stay fast.


class MappingTask(BaseTask):
    """Map every reachable cell: perimeter first, then whatever the perimeter left (thesis ch. 5)."""

    name = "mapping"
    summary = "map the world: follow the outer wall, then explore what is left (the thesis's task)"
    options = (Option("merge", MERGE_RULES[0],
                      "how robots compose each other's maps (master-copy: the thesis's own-copy-wins)",
                      MERGE_RULES),)
    schema = SCHEMA

    def build(self, setup: RobotSetup, body: Body, arbiter: Arbiter) -> TaskRobot:
        from collective.mapping.board import MappingBoard, MappingConfig
        from collective.mapping.cycle import mapping_cycle
        from collective.mapping.rays import SonarMargin
        from collective.teammap import MergeRule

        config = MappingConfig(setup.robot, setup.members, setup.start, setup.body.cell_inches,
                               setup.body.sonar_range_inches, rule=MergeRule(setup.options.get("merge", "master-copy")),
                               sonar_margin=SonarMargin.of(setup.body))
        kwargs = {} if setup.clock is None else {"clock": setup.clock}
        board = MappingBoard(config, recovered=setup.recovered, options=setup.options, shared=setup.shared, **kwargs)
        return TaskRobot(board, mapping_cycle(body, arbiter))

    def done(self, board: MappingBoard) -> str | None:
        if board.blackboard.read("mode") != "done":
            return None
        return "met" if board.blackboard.read("met") else "explored"

    def team_done(self, reasons: Sequence[str]) -> str:
        return "met" if "met" in reasons else "explored"

    # -- what a run shows ----------------------------------------------------------------------
    def layers(self, view: TeamView) -> list[OccupancyGrid]:
        """Each robot's own map layer (team order), from its tiles."""
        from collective.grid import OccupancyGrid
        from collective.teammap import TeamMap

        merged = TeamMap("view", view.members)
        for robot in view.members:
            for e in view.own(robot, "map/"):
                merged.accept(e)
        return [merged.layers.get(r, OccupancyGrid()) for r in view.members]

    def figures(self, view: TeamView) -> dict[str, object]:
        if view.world is None:
            return {}
        from collective.sim.report import map_figures

        return map_figures(view.world, view.starts, self.layers(view))

    def progress(self, view: TeamView) -> str:
        if view.world is None:
            return ""
        from collective.sim.report import coverage_of

        return f"coverage {100 * coverage_of(view.world, view.starts, self.layers(view)):5.1f}%"

    def draw(self, view: TeamView) -> Drawing:
        from collective.teammap import compose

        layers = [g for g in self.layers(view) if g.cells.size]
        if not layers:
            return Drawing()
        x0 = min(g.origin[0] for g in layers)
        y0 = min(g.origin[1] for g in layers)
        x1 = max(g.origin[0] + g.cells.shape[1] for g in layers)
        y1 = max(g.origin[1] + g.cells.shape[0] for g in layers)
        return Drawing(compose([g.window(x0, y0, x1 - x0, y1 - y0) for g in layers]), (x0, y0))


TASK = MappingTask()
