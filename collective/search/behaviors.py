"""The search task's rated behaviors: confirm, avoid, home in, explore (in tie-break order).

* :class:`Confirm` settles lights. A target is confirmed once clean estimates (readings
  one target alone explains, a cell or two away at most) from two cells a few cycles
  apart agree within a cell, or once the robot stands on it, lit from all four sides
  twice (with ``--reach``, only the latter). A single misread, however bright, can do
  neither, so it never counts as a target; nor can two targets in a line, which look
  like one nearer target from one cell but not from the next. The light being homed in
  on is dismissed once its cell has been in sight and dark two cycles running, or after
  :data:`PURSUIT_LIMIT` cycles, and yielded to a nearer teammate homing in on it too.
* :class:`Avoid` gets out of the way: of a teammate homing in on a light close by (its
  claim), or of one that has stood in the robot's way for :data:`PATIENCE` cycles.
* :class:`HomeIn` drives to where the sighting it pursues (kept up to date with the
  estimates of that light) puts the light. It homes in on the robot's own open sightings,
  nearest first, and takes over the open sightings of lost teammates (dead, or
  finished) that it is the nearest live robot to.
* :class:`Explore` heads for the unsearched cell (or map frontier) it is best placed
  for: the fewest working teammates nearer to it by path (a teammate's claim close by
  counts as one more), then the nearest (MinPos, Bautin et al. 2012).
"""

from __future__ import annotations

import numpy as np

from collective.grid import EMPTY, OccupancyGrid
from collective.heading import SIDES, Heading, step
from collective.mapping.frontier import frontier_mask, is_stand
from collective.search.paths import path_from, reach
from collective.mapping.recognition import choose_anchor, turn_toward
from collective.search.board import Cell, SearchBoard, Sighting, chebyshev
from collective.search.sensing import SAME_LIGHT

#: Cycles a robot waits for a teammate in its way before it steps aside.
PATIENCE = 3
#: Cycles apart two strong estimates may be and still confirm a target together.
AGREE_WITHIN = 4
#: Cycles a light may be homed in on before it is given up.
PURSUIT_LIMIT = 100
#: Cells (Chebyshev) around a teammate's homing claim that others keep out of.
HOMING_ROOM = 1
#: Cells (Manhattan) around a teammate's exploring claim that count as its business.
CLAIM_RADIUS = 3
#: Exploration replans at least this often (teammates move, and so do their claims).
REPLAN_EVERY = 6
#: Cycles a cell the sonar found occupied (the map says free) is kept out of plans: a
#: teammate whose pose had not arrived yet moves on, a dead robot's body does not.
OBSTRUCTION_MEMORY = 30


def drive(board: SearchBoard, action: str, writer: str) -> None:
    """Ask actuator management for ``action`` with the anchor it should measure by."""
    bb = board.blackboard
    if action == "forward":
        bb.put("anchor", choose_anchor(board, "front"), writer)
    elif action in ("left", "right"):
        bb.put("anchor", choose_anchor(board, action), writer)
    else:
        return
    bb.put("motion", action, writer)


def step_along(board: SearchBoard, path: list[Cell], writer: str) -> str:
    """One motion along ``path`` (its first cell a neighbour); ``"blocked"`` or ``"teammate"``
    when the way ahead is not free, ``"none"`` for an empty path."""
    if not path:
        return "none"
    action = turn_toward(board.heading, board.cell, path[0])
    if action == "forward":
        state = board.side_state("front")
        if state != "free":
            return state
    drive(board, action, writer)
    return action


def plan(board: SearchBoard, goal: Cell, obstructed: set[Cell]) -> list[Cell]:
    """The shortest way to ``goal`` round teammates and obstructions, taking unknown cells
    for free (driving there maps them; a wall found on the way changes the plan), or, to
    a goal the map shows no way to, the way to the reachable cell nearest it; ``[]`` when
    no cell is nearer than this robot's own."""
    blocked = {(x, y) for x, y, _ in board.teammates().values()} | obstructed
    here = board.cell

    def off(c: Cell) -> int:
        return (c[0] - goal[0]) ** 2 + (c[1] - goal[1]) ** 2

    came: dict[Cell, Cell | None] = {}
    best, best_off = here, off(here)
    for cell in reach(board.map.view, here, board.heading, blocked, came, through_unknown=True):
        if off(cell) < best_off:
            best, best_off = cell, off(cell)
            if best_off == 0:
                break
    return path_from(came, best) if best != here else []


class Confirm:
    """Settles the pursued light: a confirmed target, or a dismissed sighting."""

    name = "confirm"

    def __init__(self) -> None:
        self._verdict: tuple[str, Cell | None] | None = None

    def attention(self, board: SearchBoard) -> float:
        self._verdict = self._judge(board)
        return 0.0 if self._verdict is None else 0.9

    def _judge(self, board: SearchBoard) -> tuple[str, Cell | None] | None:
        if board.strong and board.strong[-1][0] == board.steps:
            _, here_b, b = board.strong[-1]
            for at_a, here_a, a in board.strong[:-1]:
                # Lit all round is the target's own cell only: two such cells are two lights.
                slack = 0 if a.on_cell or b.on_cell else 1
                if board.steps - at_a > AGREE_WITHIN or chebyshev(a.cell, b.cell) > slack:
                    continue
                if board.option("reach"):
                    if a.on_cell and b.on_cell and here_a == here_b:
                        return "confirmed", here_b
                elif here_a != here_b or (a.on_cell and b.on_cell):
                    return "confirmed", b.cell
        pursued = board.sightings.get(board.pursuit or "")
        if pursued is None:
            return None
        if any(chebyshev(pursued.cell, t) <= 1 for t in board.target_cells()):
            return "dismissed", None  # somebody located it meanwhile
        if _nearer_rival(board, pursued):
            return "yielded", None
        if board.dark >= 2 or board.pursuit_steps > PURSUIT_LIMIT:
            return "dismissed", None
        return None

    def act(self, board: SearchBoard) -> None:
        if self._verdict is None:
            return
        status, cell = self._verdict
        if cell is not None:
            board.confirm(cell, self.name)
            board.strong = []
            pursued = board.sightings.get(board.pursuit or "")
            if pursued is not None and chebyshev(pursued.cell, cell) <= SAME_LIGHT:
                board.end_pursuit(status, self.name)
        else:
            board.end_pursuit(status, self.name)
        board.blackboard.put("status", f"{status} a light" + (f" at {cell}" if cell else ""), self.name)


def _nearer_rival(board: SearchBoard, pursued: Sighting) -> bool:
    """Whether a live teammate is homing in on the same light from nearer (by Manhattan
    distance, then name): two robots seeing one light at once both sight it."""
    mine = (_manhattan(board.cell, pursued.cell), board.robot)
    poses = board.teammates()
    for robot, claim in board.claims().items():
        if chebyshev(claim, pursued.cell) > SAME_LIGHT + 1 or robot not in poses:
            continue
        theirs = [s for s in board.sightings.values()
                  if s.owner == robot and s.status == "open" and chebyshev(s.cell, claim) <= SAME_LIGHT]
        if theirs and (_manhattan(poses[robot][:2], claim), robot) < mine:
            return True
    return False


class Avoid:
    """Steps out of a homing teammate's way, or of a teammate's that will not move."""

    name = "avoid"

    def __init__(self) -> None:
        self._away_from: Cell | None = None

    def attention(self, board: SearchBoard) -> float:
        self._away_from = None
        if board.pursuit is None:
            homing = {s.cell for s in board.open_sightings() if s.owner != board.robot}
            for claim in board.claims().values():
                if claim in homing and chebyshev(board.cell, claim) <= HOMING_ROOM:
                    self._away_from = claim
                    return 0.8
        if board.waits >= PATIENCE:
            ahead = step(board.cell, board.heading)
            self._away_from = ahead
            return 0.8
        return 0.0

    def act(self, board: SearchBoard) -> None:
        if self._away_from is None:
            return
        ax, ay = self._away_from
        here = board.cell
        options = [h for h in Heading if board.side_state(_side_of(board.heading, h)) == "free"]
        if not options:
            return
        best = max(options, key=lambda h: (abs(here[0] + h.dx - ax) + abs(here[1] + h.dy - ay), h is board.heading))
        step_along(board, [step(here, best)], self.name)
        board.waits = 0


def _side_of(heading: Heading, absolute: Heading) -> str:
    return SIDES[(absolute - heading) % 4]


class HomeIn:
    """Drives toward the light being homed in on; picks (or takes over) one when there is none."""

    name = "home"

    def __init__(self) -> None:
        self.obstructed: set[Cell] = set()
        self._pick: Sighting | None = None
        self._path: list[Cell] = []

    def attention(self, board: SearchBoard) -> float:
        self._pick, self._path = None, []
        if board.pursuit is None or board.pursuit not in board.sightings:
            self._pick = self._choose(board)
            if self._pick is None:
                return 0.0
        goal = self._goal(board)
        if goal == board.cell:
            return 0.6  # on it: stay while the light tells (Confirm settles it)
        self._path = plan(board, goal, self.obstructed)
        # No way nearer on the map as it is: exploring (and mapping) may find one.
        return 0.6 if self._path else 0.0

    def _goal(self, board: SearchBoard) -> Cell:
        if self._pick is not None:
            return self._pick.cell
        # The pursued sighting, which light sensing keeps up to date with estimates of its
        # own light: another light in sight must not turn the robot round.
        return board.sightings[board.pursuit].cell  # type: ignore[index]

    def _choose(self, board: SearchBoard) -> Sighting | None:
        here = board.cell
        mine = [s for s in board.open_sightings() if s.owner == board.robot]
        if mine:
            return min(mine, key=lambda s: (chebyshev(s.cell, here), s.key))
        # A lost teammate's open sighting: the nearest live robot (by Manhattan distance,
        # then name) takes it over, so two survivors do not both go.
        lost = [s for s in board.open_sightings() if not board.alive(s.owner)]
        working = {r: (x, y) for r, (x, y, _) in board.teammates().items() if board.alive(r)}
        for s in sorted(lost, key=lambda s: _manhattan(s.cell, here)):
            mine_d = _manhattan(s.cell, here)
            if all((mine_d, board.robot) < (_manhattan(s.cell, c), r) for r, c in working.items()):
                return s
        return None

    def act(self, board: SearchBoard) -> None:
        pick = self._pick
        if pick is not None:
            if pick.owner != board.robot:
                pick = board.post_sighting(pick.cell, pick.confidence, of=pick.id, writer=self.name)
            board.pursuit, board.strong, board.dark, board.pursuit_steps = pick.id, [], 0, 0
            self.obstructed.clear()
            board.blackboard.put("status", f"homing in on a light at {pick.cell}", self.name)
        board.set_claim(self._goal(board), self.name)
        done = step_along(board, self._path, self.name)
        if done == "blocked":
            self.obstructed.add(self._path[0])
        board.waits = board.waits + 1 if done == "teammate" else 0


class Explore:
    """Heads for the unsearched cell this robot is best placed for."""

    name = "explore"

    def __init__(self) -> None:
        self.goal: Cell | None = None
        self.path: list[Cell] = []
        #: Cells the sonar found occupied, and when.
        self.obstructed: dict[Cell, int] = {}
        self._planned_at = -REPLAN_EVERY

    def attention(self, board: SearchBoard) -> float:
        here = board.cell
        if self.path and self.path[0] == here:
            self.path.pop(0)
        stale = (self.goal is None or not self._wanted(board, self.goal) or not self.path
                 or _manhattan(self.path[0], here) != 1  # another behavior moved the robot
                 or board.steps - self._planned_at >= REPLAN_EVERY)
        if stale:
            self._replan(board)
        return 0.3 if self.path else 0.0

    @staticmethod
    def _wanted(board: SearchBoard, cell: Cell) -> bool:
        return board.map.view.get(*cell) == EMPTY and (cell not in board.searched or is_stand(board.map.view, cell))

    def _replan(self, board: SearchBoard) -> None:
        self._planned_at = board.steps
        self.obstructed = {c: at for c, at in self.obstructed.items() if board.steps - at < OBSTRUCTION_MEMORY}
        obstructed = set(self.obstructed)
        mates = {r: (x, y) for r, (x, y, _) in board.teammates().items() if board.alive(r)}
        view, here, heading = board.map.view, board.cell, board.heading
        stands, ox, oy = frontier_mask(view)
        ys, xs = np.nonzero(stands)
        frontier = {(int(x) + ox, int(y) + oy) for x, y in zip(xs, ys)}
        searched = board.searched

        def wanted(cell: Cell) -> bool:  # a known-empty cell (reach yields no other)
            return cell not in searched or cell in frontier

        came: dict[Cell, Cell | None] = {}
        mine = depths(view, here, heading, set(mates.values()) | obstructed, came)
        candidates = [c for c in mine if c != here and wanted(c)]
        if not candidates:
            self.goal, self.path = None, []
            # Nothing left this robot can reach: unless teammates only stand in the way.
            board.exhausted = not any(wanted(c) for c in reach(view, here, heading, obstructed, {}))
            board.set_claim(None, self.name)
            return
        board.exhausted = False
        # How far (by path) each working teammate is from every cell, for the ranks.
        theirs = [(r, depths(view, cell, heading, obstructed)) for r, cell in mates.items()]
        claims = list(board.claims().values())
        order = {c: k for k, c in enumerate(candidates)}
        far = 1 << 30

        def cost(cell: Cell) -> tuple[int, int, int]:
            d = mine[cell]
            rank = sum(1 for r, dist in theirs if (dist.get(cell, far), r) < (d, board.robot))
            rank += any(_manhattan(cell, c) <= CLAIM_RADIUS for c in claims)
            return rank, d, order[cell]

        self.goal = min(candidates, key=cost)
        self.path = path_from(came, self.goal)
        board.set_claim(self.goal, self.name)

    def act(self, board: SearchBoard) -> None:
        done = step_along(board, self.path, self.name)
        if done == "blocked":
            self.obstructed[self.path[0]] = board.steps
            self.path = []
        board.waits = board.waits + 1 if done == "teammate" else 0


def depths(view: OccupancyGrid, start: Cell, heading: Heading, blocked: set[Cell],
           came: dict[Cell, Cell | None] | None = None) -> dict[Cell, int]:
    """Steps from ``start`` to every cell :func:`reach` reaches (start included, nearest first)."""
    came = {} if came is None else came
    depth = {start: 0}
    for cell in reach(view, start, heading, blocked, came):
        depth[cell] = depth[came[cell]] + 1  # type: ignore[index]
    return depth


def _manhattan(a: Cell, b: Cell) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])
