"""Object recognition (thesis 5.3): anchorpoints and every change of direction.

It gets attention when the robot must turn, wait, or take a new anchorpoint (the
object ahead or behind that tells how far the robot has moved); mapping drives
forward the rest of the time.

Where to go comes from the task's phases, all on the board as ``mode``:

* ``perimeter``: follow the wall on the robot's ``hand`` side (the side its wall is on
  at the start, so robots started side by side facing opposite ways go round in
  opposite directions). The pass ends when the robot is about to enter a cell a
  teammate holds or has driven through (the robots have met: each has its share of
  the perimeter) or its own starting cell (the loop is closed), or when it makes a
  choice it made before, in the same cell facing the same way (a loop round a pillar).
  In a big team only some robots start with a pass (:data:`PERIMETER_SHARED_FROM`);
  the others start exploring.
* ``explore``: both exceptions of chapter 5. Head for unknown area, coordinated with
  the team through ``claim`` entries (:mod:`collective.mapping.coordination`); that
  covers limited range, an open area the sonar could not see across. Arriving beside a
  wall nobody has followed starts a new perimeter pass of that wall: a room within a
  room is mapped the same way as the outer one, recursively. With every stand it can
  reach a teammate's, the robot stands by (holds still, not done).
* ``done``: nothing the robot can reach is unknown and the perimeter pass is over.
"""

from __future__ import annotations

import numpy as np

from collective.grid import EMPTY, FULL, UNKNOWN
from collective.heading import Heading, step
from collective.mapping.board import MappingBoard
from collective.mapping.coordination import CLAIM_FAR, CLAIM_NEAR, Claims, bound_beyond, choose
from collective.mapping.frontier import Planner, frontier_cells, frontier_mask, is_stand
from collective.task import Pose

Cell = tuple[int, int]
#: Cycles after which a first sighting of an obstruction is forgotten (Obstructions).
FORGET = 30
#: How far (cells) a stand may be from the unknown cell it lets the robot sense. One:
#: stands are frontier cells. Farther (up to the sonar's range) sends robots to see
#: unknown cells from afar, and measured worse on the bench team worlds (two-robot
#: teams up to 14% slower), since a robot that sees a wall cell from afar must come
#: back for the floor beside it.
SIGHT = 1
#: Cycles between looks at the map while standing by when no claim was given up (when
#: one was, the robot looks again at once if some stand near it could now pay, by the
#: bound the frontier search uses: a pocket a teammate gave up is nearest to somebody
#: standing by, and a big team's claims change nearly every cycle). A claim only lowers
#: what the stands near it are worth, so one made, or one given up far from every stand
#: that could pay, leaves standing by as it was on the map as it was (stands a teammate's
#: sonars open wait for the next of these looks): with ``collective bench team --noise
#: none`` on the set of docs/scaling.md, looking only then cut the looks of robots
#: standing by that ended standing by again by a fifth (152 to 121 on two worlds and two
#: seeds), and the set's missions took the same steps or within 1% (16 robots: 1.255 of
#: one robot's steps x N against 1.256).
STANDBY_LOOK = 24
#: Cycles a robot waits for a teammate in its way before it steps aside.
PATIENCE = 3
#: Turns in a row, without moving, after which the robot is boxed in.
MAX_TURNS_IN_PLACE = 4
#: In a team of at least PERIMETER_SHARED_FROM robots only every PERIMETER_EVERY-th one
#: (by its place in the team) starts with a perimeter pass; the others head for the
#: unknown from the start. Split sixteen ways, the outer wall keeps every robot on the
#: edge of the map while its middle waits; with ``collective bench team --noise none``
#: on the set of docs/scaling.md (seeds 1-10), sixteen robots took 1.237 of one robot's
#: steps x N with every fourth on the perimeter, against 1.289 with all of them (before
#: the mended shortcut of the frontier choice; 1.240 after it).
#: Eight robots gained nothing (the mazes, where following walls is the exploration,
#: lost 6% with every second one).
PERIMETER_SHARED_FROM = 16
PERIMETER_EVERY = 4
#: A robot that starts in a corridor (:func:`in_corridor`) follows walls first whatever
#: its place: where the walls are a maze's, the wall-followers between them walk into
#: every branch early, and an explorer leaves a long branch for last. With
#: ``collective bench team --noise none`` on the set of docs/scaling.md (seeds 1-10),
#: sixteen robots took 1,302 steps on ``maze:64:3:1`` against 1,407 without the rule
#: (1,392 before coordinated exploration), and 4,202 against 4,638 over seeds 11-40
#: (4,204 then); the mean over the set rose from 1.240 to 1.256 of one robot's steps x N,
#: most of it on ``room-32-32-4.map``, whose three-cell rooms and doors read as corridors.
CORRIDOR_WIDTH = 3
CORRIDOR_LENGTH = 4
#: A robot whose pass began only because it started in a corridor (a robot of a big
#: team with no place on the perimeter) ends it in a room: once its sonars have heard
#: walls at least ROOM_WIDTH cells apart both ways (or none in range: a hall) for
#: ROOM_CYCLES cycles running. A door, or a pair of robots side by side by the outer
#: wall, reads as a corridor too, and the wall-follower it made would keep to the edge
#: of the map while its middle waits; a maze's bends and crossings read as rooms for a
#: few cycles only. With
#: ``collective bench team --noise none`` on the set of docs/scaling.md (seeds 1-10),
#: sixteen robots took 1.237 of one robot's steps x N against 1.255 without the end
#: (the three rooms maps 1,005, 1,023 and 1,004 steps, against 1,059, 1,016 and 1,072),
#: and ``maze:64:3:1`` the same steps (1,302; seeds 11-40, 4,203). Fewer cycles running
#: cost the maze: 1,467 with 6, 1,430 with 4.
ROOM_WIDTH = 6
ROOM_CYCLES = 8
OTHER = {"left": "right", "right": "left"}


class Obstructions:
    """Cells the map calls free where the sonar found something in the way.

    A first sighting is forgotten after :data:`FORGET` cycles: it may have been a
    teammate whose pose had not reached us yet, or a hung one that has moved on since,
    and a robot that kept it for good could stop with cells beyond it unknown that it
    could reach. Seen again after that, the cell holds a body that does not move (a dead
    robot's) and is kept. Each cell is forgotten once at most, so a robot tries a way
    through a body a bounded number of times.
    """

    def __init__(self) -> None:
        self._since: dict[Cell, int] = {}
        self._forgotten: set[Cell] = set()
        self._kept: set[Cell] = set()

    def saw(self, cell: Cell, cycle: int) -> None:
        if cell in self._forgotten:
            self._kept.add(cell)
        else:
            self._since.setdefault(cell, cycle)

    def cells(self, cycle: int) -> set[Cell]:
        """The cells to plan round at ``cycle``."""
        for cell, since in list(self._since.items()):
            if cycle - since > FORGET:
                del self._since[cell]
                self._forgotten.add(cell)
        return set(self._since) | self._kept


class ObjectRecognition:
    """Chooses the robot's direction and anchorpoint."""

    name = "recognition"

    def __init__(self) -> None:
        self.mode = ""
        self.hand = "left"
        self.start: Cell = (0, 0)
        self.target: Cell | None = None
        self.path: list[Cell] = []
        self.waits = 0
        self.turns_in_place = 0
        self._action = "none"
        self.met: str | None = None
        self._last_cell: Cell | None = None
        self._through = False
        #: Cells entered so far, and the perimeter pass's (cell, heading, action) choices
        #: with the count when each was first made: making one again after moving is a
        #: closed loop.
        self._moves = 0
        self._pass_states: dict[tuple[Cell, Heading, str], int] = {}
        self.cycles = 0
        self.obstructions = Obstructions()
        #: Every reachable stand is a teammate's: hold still until the claims change.
        self.standby = False
        self._seen_claims: set[tuple[str, Cell]] = set()
        self._claims_read: tuple[int, Claims] = (-1, Claims())
        self._mates_seen: dict[str, Pose] | None = None
        self._mates_cells: set[Cell] = set()
        #: A frontier cell far from the robot, found by the last whole-map look.
        self._far_frontier: Cell | None = None
        self.planner: Planner | None = None
        #: This pass began only because the robot started in a corridor (ROOM_CYCLES),
        #: and the cycles running its sonars have put it in a room since.
        self._corridor_pass = False
        self._in_room = 0

    # -- the behavior protocol ------------------------------------------------------------
    def attention(self, board: MappingBoard) -> float:
        self.cycles += 1
        if not self.mode:
            unplaced = perimeter_place(board.config.team, board.robot) is None
            if unplaced and not in_corridor(board):
                board.blackboard.put("status", "mapping", self.name)
                self._set_mode(board, "explore")
            else:
                self._begin_perimeter(board, first=True, corridor=unplaced)
        if board.cell != self._last_cell:
            self._last_cell, self.turns_in_place, self._through = board.cell, 0, False
            self._moves += 1
        self._action = self._decide(board)
        if self._action == "forward" and self._anchor_ok(board):
            return 0.0
        return 1.0

    def act(self, board: MappingBoard) -> None:
        bb = board.blackboard
        action = self._action
        if action in ("left", "right"):
            self.turns_in_place += 1
            bb.put("anchor", choose_anchor(board, action), self.name)
            bb.put("motion", action, self.name)
        elif action == "forward":
            bb.put("anchor", choose_anchor(board, "front"), self.name)
        if self.turns_in_place > MAX_TURNS_IN_PLACE and not _working_teammate_beside(board):
            self._set_mode(board, "done")
            bb.put("status", "stuck: boxed in", self.name)

    # -- phases ---------------------------------------------------------------------------
    def _set_mode(self, board: MappingBoard, mode: str) -> None:
        if mode != self.mode:
            self.mode = mode
            board.blackboard.put("mode", mode, self.name)

    def _begin_perimeter(self, board: MappingBoard, hand: str | None = None, first: bool = False,
                         corridor: bool = False) -> None:
        right, left = board.side_state("right"), board.side_state("left")
        if hand is not None:
            self.hand = hand
        elif right == "blocked" and left != "blocked":
            self.hand = "right"
        elif left == "blocked" and right != "blocked":
            self.hand = "left"
        elif first:
            # No wall on one side only: alternate hands through the robots starting a
            # pass, so that neighbours still go opposite ways.
            self.hand = ("left", "right")[(perimeter_place(board.config.team, board.robot) or 0) % 2]
        self.start = board.cell
        self._pass_states = {}
        self._corridor_pass, self._in_room = corridor, 0
        board.blackboard.put("hand", self.hand, self.name)
        self._set_mode(board, "perimeter")
        if first:
            board.blackboard.put("status", "mapping", self.name)

    def _decide(self, board: MappingBoard) -> str:
        if self.mode == "perimeter" and self._corridor_pass:
            self._in_room = self._in_room + 1 if in_room(board) else 0
            if self._in_room >= ROOM_CYCLES:
                self._corridor_pass = False
                self._set_mode(board, "explore")
        if self.mode == "perimeter":
            action = self._follow_wall(board)
            if action is not None:
                return action
            self._set_mode(board, "explore")
        if self.mode == "explore":
            return self._explore(board)
        return "none"

    def _follow_wall(self, board: MappingBoard) -> str | None:
        """The hand rule's next action, or ``None`` when the pass is over.

        A pass is over when the robot's map has no frontier left (following walls that
        are all known maps nothing), on meeting a teammate's track, on coming back to its
        start, and when the robot makes, in the same cell and facing the same way, a
        choice it made before in this pass, having moved since: it is going round a loop
        that does not pass its start (a pillar, when it started away from any wall),
        which it would otherwise follow for ever. (The same cell and heading with another choice is no
        loop: the map has grown, say at a room's door on the way out.)
        """
        if not self._unknown_left(board):
            return None
        action = self._hand_rule(board)
        if action is None:
            return None
        first = self._pass_states.setdefault((board.cell, board.heading, action), self._moves)
        return None if first < self._moves else action

    def _unknown_left(self, board: MappingBoard) -> bool:
        """Whether the robot's map has a frontier cell left: near it (a box of its sonar
        range, a few array operations), or where one was found last time (a frontier cell
        stays one for a while), or, failing both, anywhere (the whole map's arrays)."""
        view = board.map.view
        x, y = board.cell
        r = board.config.range_cells
        if frontier_cells(view.window(x - r - 1, y - r - 1, 2 * r + 3, 2 * r + 3)).any():
            return True
        if self._far_frontier is not None and is_stand(view, self._far_frontier):
            return True
        mask, ox, oy = frontier_mask(view)
        i, j = np.nonzero(mask)
        self._far_frontier = (int(j[0]) + ox, int(i[0]) + oy) if len(i) else None
        return self._far_frontier is not None

    def _hand_rule(self, board: MappingBoard) -> str | None:
        """Keep the wall on the hand side; ``None`` on meeting a teammate or closing the loop."""
        hand, other = self.hand, OTHER[self.hand]
        passable = {s: board.side_state(s) != "blocked" for s in ("front", hand, other)}
        if self._through and passable["front"]:
            side = "front"  # just turned toward the wall's opening: go through it
        elif passable[hand] and self._wall_ends(board):
            side = hand
        elif passable["front"]:
            side = "front"
        elif passable[other]:
            side = other
        else:
            return other  # a dead end: turn round, one quarter at a time
        nxt = step(board.cell, board.heading.relative(side))
        mate = board.teammate_at(nxt)
        if mate is not None or nxt in board.team_walked:
            self.met = mate or "track"
            board.blackboard.put("met", self.met, self.name)
            return None
        if nxt == self.start and len(board.own_walked) > 1:
            return None
        self._through = side == hand
        return "forward" if side == "front" else side

    def _wall_ends(self, board: MappingBoard) -> bool:
        """Whether the wall on the hand side stops here (it was there one cell back).

        Turning toward an open hand side is only right at the end of the wall being
        followed; anywhere else (open floor) it would send the robot round in circles.
        """
        side = board.heading.relative(self.hand)
        behind = step(step(board.cell, side), board.heading.back())
        return board.map.view.get(*behind) == FULL

    def _explore(self, board: MappingBoard) -> str:
        here = board.cell
        if self.path and self.path[0] == here:
            self.path.pop(0)
        if self.standby:
            return self._stand_by(board)
        planner, view = self._planner(board), board.map.view
        # A way whose next cell is not a step from here is no way: the robot did not move
        # as the way said (another behavior's motion won a share, say, under proportional
        # arbitration).
        if not self.path or self.target is None or not planner.is_stand(view, self.target, self._blocked(board)) \
                or abs(self.path[0][0] - here[0]) + abs(self.path[0][1] - here[1]) != 1 \
                or board.teammate_at(self.path[0]) is not None \
                or view.get(*self.path[0]) != EMPTY or self._outbid(board):
            arrived = self.target is not None and here == self.target
            if arrived and planner.is_stand(view, here, self._blocked(board)):
                planner.spent.add(here)  # it sensed from here, and the unknown is still unknown
            wall = _fresh_wall_side(board) if arrived else None
            if wall is not None:
                self._set_target(board, None, [])
                self._begin_perimeter(board, wall)
                action = self._follow_wall(board)
                if action is not None:
                    return action
                self._set_mode(board, "explore")
            self._replan(board)
            if self.standby:
                return self._stand_by(board)
        if not self.path:
            return self._no_target(board)
        self.waits = 0
        board.blackboard.update("make_room", None, self.name)
        board.blackboard.update("status", "mapping", self.name)  # no longer standing by, if it was
        action = turn_toward(board.heading, here, self.path[0])
        if action == "forward" and board.side_state("front") == "blocked":
            # The map says free, the sonar says not: something stands there that is not
            # on the map (a dead robot's body on its own track). Go round it.
            self.obstructions.saw(self.path[0], self.cycles)
            self._replan(board)
            if not self.path:
                return self._stand_by(board) if self.standby else self._no_target(board)
            action = turn_toward(board.heading, here, self.path[0])
        self._set_target(board, self.target, self.path)
        return action

    def _planner(self, board: MappingBoard) -> Planner:
        if self.planner is None:
            self.planner = Planner(min(SIGHT, board.config.range_cells))
        return self.planner

    def _claims(self, board: MappingBoard) -> Claims:
        """The live teammates' claims (a dead or silent robot's lapse with its liveliness),
        read once a cycle: teammates' entries do not change while a cycle runs."""
        if self._claims_read[0] != self.cycles:
            heard = board.stand_claims
            self._claims_read = (self.cycles, Claims(c for r in board.teammates() if (c := heard.get(r)) is not None))
        return self._claims_read[1]

    def _blocked(self, board: MappingBoard) -> set[Cell]:
        """Teammates' cells and obstructions: no way goes through them. The teammates'
        cells are made again only when the board's teammates are (a pose or the
        liveliness changed), not at every look in a cycle; callers only read the set."""
        mates = board.teammates()
        if mates is not self._mates_seen:
            self._mates_seen, self._mates_cells = mates, {(x, y) for x, y, _ in mates.values()}
        obstructed = self.obstructions.cells(self.cycles)
        return self._mates_cells | obstructed if obstructed else self._mates_cells

    def _rivals(self, board: MappingBoard) -> np.ndarray:
        """The cells of the live teammates that will move again (one a row): a stand one
        of them may be nearer to is worth less (:mod:`collective.mapping.coordination`)."""
        stopped = board.stopped_teammates()
        return np.array([(x, y) for r, (x, y, _) in board.teammates().items() if r not in stopped],
                        dtype=int).reshape(-1, 2)

    def _replan(self, board: MappingBoard) -> None:
        claims = self._claims(board)
        choice = choose(self._planner(board), board.map.view, board.cell, board.heading, board.robot, claims,
                        self._blocked(board), self._rivals(board))
        self.standby = choice.standby
        self._seen_claims = {(c.robot, c.cell) for c in claims}
        self._set_target(board, choice.target, choice.path)

    def _set_target(self, board: MappingBoard, target: Cell | None, path: list[Cell]) -> None:
        """Go for ``target``; the claim on the board says where, and how far it still is."""
        self.target, self.path = target, path
        claim = None if target is None else [target[0], target[1], len(path)]
        board.blackboard.update("claim", claim, self.name)

    def _outbid(self, board: MappingBoard) -> bool:
        """Whether a teammate's claim near our target comes first: the target is theirs."""
        if self.target is None:
            return False
        steps = len(self.path)
        tx, ty = self.target
        return any(abs(c.cell[0] - tx) + abs(c.cell[1] - ty) <= CLAIM_NEAR and c.beats(steps, board.robot)
                   for c in self._claims(board))

    def _may_pay(self, board: MappingBoard, freed: list[Cell]) -> bool:
        """Whether some stand of the map near the ``freed`` cells (claims given up since the
        robot last looked) could be worth going for, the claims as they are now (a search
        only when one could: claims change nearly every cycle in a big team)."""
        xs, ys = self._planner(board).stands(board.map.view)
        near = np.zeros(len(xs), dtype=bool)
        for fx, fy in freed:
            near |= np.abs(xs - fx) + np.abs(ys - fy) < CLAIM_FAR
        xs, ys = xs[near], ys[near]
        # Rivals lower a bound by whole cycles and never to nothing: they cannot tell.
        bound, _ = bound_beyond(xs, ys, board.cell, 0, self._claims(board))
        return bool((bound > -np.inf).any())

    def _stand_by(self, board: MappingBoard) -> str:
        """Hold still while every reachable stand is a teammate's; look again when a claim
        is given up, and make room for a teammate that asks."""
        claims = {(c.robot, c.cell) for c in self._claims(board)}
        self.waits += 1
        withdrawn = self._seen_claims - claims
        if self.waits % STANDBY_LOOK == 0 or (withdrawn and self._may_pay(board, [c for _, c in withdrawn])):
            self._replan(board)
            if not self.standby:
                # Nothing reachable at all: a second search in _explore would find the same.
                return self._explore(board) if self.target is not None else self._no_target(board)
        self._seen_claims = claims
        if not self._unknown_left(board):
            return self._finish(board)
        asker = next((r for r in board.teammates() if board.blackboard.read("make_room", owner=r) == board.robot),
                     None)
        if asker is not None:
            self.path = []  # the drift's way starts where the robot no longer is
            return self._step_aside(board, board.poses[asker][:2])
        board.blackboard.update("status", "standing by", self.name)
        return self._drift(board)

    def _drift(self, board: MappingBoard) -> str:
        """A few cells toward the nearest stand while standing by (the path the last look
        left, :data:`~collective.mapping.coordination.DRIFT` cells at most), then hold still."""
        here = board.cell
        if self.path and abs(self.path[0][0] - here[0]) + abs(self.path[0][1] - here[1]) != 1:
            self.path = []  # not a step from here (the robot was moved off it): hold still
        if not self.path or board.teammate_at(self.path[0]) is not None or board.map.view.get(*self.path[0]) != EMPTY:
            return "wait"
        action = turn_toward(board.heading, here, self.path[0])
        return "wait" if action == "forward" and board.side_state("front") == "blocked" else action

    def _finished(self, board: MappingBoard) -> set[Cell]:
        """Cells no robot will leave again: teammates that are done, and obstructions."""
        stopped = board.stopped_teammates()
        return {(x, y) for r, (x, y, _) in board.teammates().items() if r in stopped} \
            | self.obstructions.cells(self.cycles)

    def _finish(self, board: MappingBoard) -> str:
        self._set_target(board, None, [])
        self.standby = False
        self._set_mode(board, "done")
        board.blackboard.put("status", "done", self.name)
        board.blackboard.update("make_room", None, self.name)
        return "none"

    def _no_target(self, board: MappingBoard) -> str:
        view, here = board.map.view, board.cell
        if not self._unknown_left(board):
            return "wait" if self._teammate_in_the_dark(board) else self._finish(board)
        if self.waits % PATIENCE == 0:  # a whole-map search: not every cycle of a wait
            through = choose(self._planner(board), view, here, board.heading, board.robot, [],
                             self._finished(board)).path
            if not through:
                if self._teammate_in_the_dark(board):
                    return "wait"  # its map, or its moving on, will say what is there
                return self._finish(board)  # nothing reachable is unknown
            # The only way on is through a working teammate: ask the first one in the way
            # to make room, wait a little, then make room ourselves; the lowest-named
            # robot waits twice as long, so one of two moves first.
            in_way = next((r for c in through if (r := board.teammate_at(c)) is not None), None)
            board.blackboard.update("make_room", in_way, self.name)
        self.waits += 1
        lowest = board.robot < min(board.teammates(), default=board.robot)
        if self.waits <= PATIENCE * (2 if lowest else 1):
            return "wait"
        return self._step_aside(board, None)

    @staticmethod
    def _teammate_in_the_dark(board: MappingBoard) -> bool:
        """Whether a teammate heard alive has not said where it is yet, or a working one
        stands on a cell this robot's map has unknown. A robot started boxed in behind a
        teammate (a notch in the wall, its only way out the teammate's cell) whose body
        its sonar took for a wall would otherwise be done before that teammate's pose, map
        or moving on reached it: over Zenoh the robots' first cycles run at once."""
        if any(r not in board.poses for r in board.alive_mates()):
            return True
        view, stopped = board.map.view, board.stopped_teammates()
        return any(view.get(x, y) == UNKNOWN for r, (x, y, _) in board.teammates().items() if r not in stopped)

    def _step_aside(self, board: MappingBoard, away_from: Cell | None) -> str:
        """Toward a free neighbouring cell that is not ``away_from``: ahead if it can (a
        move), else a quarter turn toward one (the move comes next cycle)."""
        for side in ("front", "left", "right", "back"):
            nxt = step(board.cell, board.heading.relative(side))
            if board.side_state(side) == "free" and nxt != away_from:
                return {"front": "forward", "back": "right"}.get(side, side)
        return "wait"

    # -- anchorpoints ----------------------------------------------------------------------
    def _anchor_ok(self, board: MappingBoard) -> bool:
        anchor = board.blackboard.read("anchor")
        if anchor is None:
            return choose_anchor(board, "front") is None
        return _usable(board, anchor)


def perimeter_place(team: list[str], robot: str) -> int | None:
    """The robot's place among the robots of ``team`` that start with a perimeter pass
    (``None``: it starts exploring; see :data:`PERIMETER_SHARED_FROM`)."""
    i = team.index(robot)
    if len(team) < PERIMETER_SHARED_FROM:
        return i
    return None if i % PERIMETER_EVERY else i // PERIMETER_EVERY


def _span(board: MappingBoard, one: str, other: str) -> int | None:
    """The cells between the walls the sonars on ``one`` side and the ``other`` echo from,
    the robot's own included (``None``: one of them heard no echo)."""
    near_one, near_other = board.echo_cells(one)[0], board.echo_cells(other)[0]
    return near_one + near_other - 1 if near_one and near_other else None


def in_corridor(board: MappingBoard) -> bool:
    """Whether this cycle's sonars put the robot in a corridor: at most
    :data:`CORRIDOR_WIDTH` cells between the walls one way, and at least
    :data:`CORRIDOR_LENGTH` (or no wall in range) the other way. A room that small is no
    corridor. A teammate's body echoes as a wall does, and counts as one: robots start in
    pairs side by side, and where a pair's place is narrow, both of it follow walls (not
    counting teammates measured worse: docs/scaling.md)."""
    sideways, lengthways = _span(board, "left", "right"), _span(board, "front", "back")
    return any(width is not None and width <= CORRIDOR_WIDTH and (length is None or length >= CORRIDOR_LENGTH)
               for width, length in ((sideways, lengthways), (lengthways, sideways)))


def in_room(board: MappingBoard) -> bool:
    """Whether this cycle's sonars hear walls at least :data:`ROOM_WIDTH` cells apart
    (the robot's own included), or no wall in range, both ways."""
    return all(width is None or width >= ROOM_WIDTH
               for width in (_span(board, "left", "right"), _span(board, "front", "back")))


def _working_teammate_beside(board: MappingBoard) -> bool:
    """Whether a teammate that will move again stands next to the robot (it is no wall)."""
    stopped = board.stopped_teammates()
    return any((r := board.teammate_at(step(board.cell, h))) is not None and r not in stopped for h in Heading)


def _fresh_wall_side(board: MappingBoard) -> str | None:
    """The side (left or right) of a wall beside the robot nobody has driven along yet."""
    for side in ("left", "right"):
        if board.side_state(side) == "blocked":
            heading = board.heading.relative(side)
            along = [step(board.cell, heading.left()), step(board.cell, heading.right())]
            if not any(c in board.team_walked or c in board.own_walked for c in along):
                return side
    return None


def turn_toward(heading: Heading, here: Cell, nxt: Cell) -> str:
    """The motion that takes a robot at ``here`` facing ``heading`` toward ``nxt``, a cell beside
    it: forward when it faces it, else the quarter turn nearer to it."""
    dx, dy = nxt[0] - here[0], nxt[1] - here[1]
    want = next(h for h in Heading if (h.dx, h.dy) == (dx, dy))
    if want is heading:
        return "forward"
    return "left" if want is heading.left() else "right"


# After a motion, which current side becomes the new front and back.
_AXIS_AFTER = {"front": ("front", "back"), "right": ("right", "left"), "left": ("left", "right")}


def choose_anchor(board: MappingBoard, facing: str) -> str | None:
    """The nearer usable object ahead or behind once facing ``facing`` (a current side)."""
    ahead, behind = _AXIS_AFTER[facing]
    options = [(board.reading(s), new) for s, new in ((ahead, "front"), (behind, "back"))
               if _usable(board, s)]
    if not options:
        return None
    return min(options, key=lambda o: o[0])[1]


def _usable(board: MappingBoard, side: str) -> bool:
    """A reading on ``side`` that is a fixed object still in range after one more cell."""
    r = board.reading(side)
    cfg = board.config
    if r is None or r > cfg.sonar_range_inches - cfg.cell_inches:
        return False
    heading = board.heading.relative(side)
    x, y = board.cell
    # That echo is a teammate, which will not stay put (cells looked up, not teammates
    # looped over: a big team has more teammates than a sonar has cells).
    return all(board.teammate_at((x + heading.dx * k, y + heading.dy * k)) is None
               for k in range(1, board.echo_cells(side)[1] + 1))
