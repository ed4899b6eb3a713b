"""Rendezvous: the team agrees on a meeting cell and every robot drives there.

The meeting cell is where the lowest-named live robot stands (it waits there). When it
dies, the next one's cell becomes the meeting cell, so the team re-agrees by itself.
Everything a robot knows of the others comes through the board: their poses, who is
alive (``team/alive``), and what each believes the meeting cell is (``meet``).
"""

from __future__ import annotations

from collections import deque

from collective.task import (BaseTask, BoardPath, Body, Cycle, Drawing, Option, RobotSetup, Schema, TaskRobot,
                             TeamView)
from collective.taskboard import TaskBoard
from collective.heading import SIDES, Heading

Cell = tuple[int, int]


def _is_cell(v: object) -> str | None:
    ok = isinstance(v, list) and len(v) == 2 and all(type(i) is int for i in v)
    return None if ok else f"{v!r} is not [x, y]"


def _is_cell_or_none(v: object) -> str | None:
    return None if v is None else _is_cell(v)


def _is_bool(v: object) -> str | None:
    return None if isinstance(v, bool) else f"{v!r} is not true or false"


SCHEMA = Schema((
    BoardPath("meet", "the cell this robot believes the team meets at", _is_cell),
    BoardPath("arrived", "whether this robot is at the meeting", _is_bool),
    BoardPath("command", "the neighbouring cell to turn to or enter", _is_cell_or_none),
))


class RendezvousBoard(TaskBoard):
    """The task board plus the cells this robot's sonars found blocked."""

    def __init__(self, setup: RobotSetup) -> None:
        self.blocked: set[Cell] = set()
        self.cycles = 0
        super().__init__(setup, SCHEMA)

    def live(self) -> list[str]:
        """This robot and the teammates it sees alive, by name."""
        return sorted({self.robot, *self.teammates()})

    def meeting_cell(self) -> Cell:
        anchor = self.live()[0]
        x, y, _ = self.pose if anchor == self.robot else self.teammates()[anchor]
        return x, y

    def reach(self) -> int:
        """How close counts as arrived: room for every live robot around the cell."""
        return max(1, len(self.live()) - 1)

    def distance(self) -> int:
        mx, my = self.meeting_cell()
        return abs(self.cell[0] - mx) + abs(self.cell[1] - my)


class Sense:
    """Sensor management: a sonar echo within a cell marks that neighbour blocked."""

    name = "sense"

    def __init__(self, body: Body) -> None:
        self.body = body

    def run(self, board: RendezvousBoard) -> None:
        board.cycles += 1
        mates = {(x, y) for x, y, _ in board.teammates().values()}
        for side in SIDES:
            h = board.heading.relative(side)
            cell = (board.cell[0] + h.dx, board.cell[1] + h.dy)
            echo = self.body.sonar(side)
            near = 0 < echo <= board.setup.body.cell_inches
            if near and cell not in mates:
                board.blocked.add(cell)
            elif not near:
                board.blocked.discard(cell)


class Agree:
    """Write the meeting cell this robot computes, whenever it changes."""

    name = "agree"

    def attention(self, board: RendezvousBoard) -> float:
        return 1.0 if board.blackboard.read("meet") != list(board.meeting_cell()) else 0.0

    def act(self, board: RendezvousBoard) -> None:
        board.blackboard.put("meet", list(board.meeting_cell()), self.name)


class Approach:
    """Take one step along the shortest path to the meeting cell (unknown cells count as free)."""

    name = "approach"

    def attention(self, board: RendezvousBoard) -> float:
        return 0.5 if board.distance() > board.reach() else 0.0

    def act(self, board: RendezvousBoard) -> None:
        nxt = _first_step(board)
        board.blackboard.put("command", None if nxt is None else list(nxt), self.name)


class Wait:
    """At the meeting: say so and stay put."""

    name = "wait"

    def attention(self, board: RendezvousBoard) -> float:
        return 0.2 if board.distance() <= board.reach() else 0.0

    def act(self, board: RendezvousBoard) -> None:
        board.blackboard.update("arrived", True, self.name)
        board.blackboard.put("command", None, self.name)


class Drive:
    """Actuator management: turn toward the commanded neighbour, or step into it."""

    name = "drive"

    def __init__(self, body: Body) -> None:
        self.body = body

    def run(self, board: RendezvousBoard) -> None:
        target = board.blackboard.take("command", self.name)
        if target is None:
            return
        if board.distance() > board.reach():
            board.blackboard.update("arrived", False, self.name)
        x, y, h = board.pose
        want = next((d for d in Heading if (x + d.dx, y + d.dy) == tuple(target)), None)
        if want is None:
            return  # not a neighbour (the plan was made from another cell)
        if want != h:
            turn = 1 if want == h.right() else -1
            if self.body.turn(turn).ok:
                board.set_pose(x, y, h.right() if turn > 0 else h.left())
        elif self.body.forward(None).ok:
            board.set_pose(x + h.dx, y + h.dy, h)
        else:
            board.blocked.add((x + h.dx, y + h.dy))


def _first_step(board: RendezvousBoard) -> Cell | None:
    """Breadth-first over cells not known blocked, within a margin of the robots."""
    goal, start = board.meeting_cell(), board.cell
    mates = {(x, y) for x, y, _ in board.teammates().values()}
    xs = [c[0] for c in (goal, start, *mates)]
    ys = [c[1] for c in (goal, start, *mates)]
    lo_x, hi_x, lo_y, hi_y = min(xs) - 8, max(xs) + 8, min(ys) - 8, max(ys) + 8
    came: dict[Cell, Cell] = {start: start}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if abs(cell[0] - goal[0]) + abs(cell[1] - goal[1]) <= board.reach():
            while came[cell] != start:
                cell = came[cell]
            return None if cell == start else cell
        for d in Heading:
            n = (cell[0] + d.dx, cell[1] + d.dy)
            if n not in came and n not in board.blocked and n not in mates and lo_x <= n[0] <= hi_x \
                    and lo_y <= n[1] <= hi_y:
                came[n] = cell
                queue.append(n)
    return None


class Rendezvous(BaseTask):
    """The team meets where its lowest-named live robot stands."""

    name = "rendezvous"
    summary = "agree on a meeting cell and drive there; re-agree when a robot dies"
    options = (Option("patience", 2000, "cycles a robot tries before it gives up", minimum=1),)
    schema = SCHEMA

    def build(self, setup: RobotSetup, body: Body, arbiter) -> TaskRobot:
        board = RendezvousBoard(setup)
        cycle = Cycle(sensors=[Sense(body)], behaviors=[Agree(), Approach(), Wait()], actuators=[Drive(body)],
                      arbiter=arbiter)
        return TaskRobot(board, cycle)

    def done(self, board: RendezvousBoard) -> str | None:
        if board.blackboard.read("winner") == "wait" and self._all_arrived(board):
            return "met"
        return "gave-up" if board.cycles > board.option("patience") else None

    @staticmethod
    def _all_arrived(board: RendezvousBoard) -> bool:
        """Everyone alive, this robot included, agrees on the cell and is there (one whose
        pose this robot has not heard yet is not there)."""
        meet = list(board.meeting_cell())
        bb = board.blackboard
        return bb.read("meet") == meet and board.distance() <= board.reach() and \
            all(bb.read("meet", owner=r) == meet and bb.read("arrived", owner=r) for r in board.alive_mates())

    def figures(self, view: TeamView) -> dict[str, object]:
        meets = {tuple(view.value(r, "meet") or ()) for r in view.members if view.value(r, "done")}
        return {"agreed": len(meets) == 1, "arrived": len(_arrived(view))}

    def progress(self, view: TeamView) -> str:
        return f"arrived {len(_arrived(view))}/{len(view.members)}"

    def draw(self, view: TeamView) -> Drawing:
        meets = [tuple(v) for r in view.members if (v := view.value(r, "meet"))]
        return Drawing(marks={"meeting cell": sorted(set(meets))})  # type: ignore[arg-type]


def _arrived(view: TeamView) -> list[str]:
    """The robots that say they have arrived, but for those no teammate hears any more (in
    none of the others' ``team/alive``): a dead robot's last word stays on its teammates'
    boards, and so does its last ``team/alive``, which may lack a robot restarted since."""
    heard = {m: alive for m in view.members if (alive := view.value(m, "team/alive")) is not None}

    def gone(robot: str) -> bool:
        others = [alive for m, alive in heard.items() if m != robot]
        return bool(others) and not any(robot in alive for alive in others)

    return [r for r in view.members if view.value(r, "arrived") and not gone(r)]


TASK = Rendezvous()
