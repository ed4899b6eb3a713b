"""The robot node's control side without Zenoh: the board is let go while the body works, and
a simulated robot holds its thinking back as its turn nears."""

import threading
from types import SimpleNamespace

from collective.blackboard import Blackboard
from collective.body import MoveResult
from collective.member import Member
from collective.ring import Ring, Taken
from collective.robot import RobotNode, _LetGo
from collective.robot_config import RobotConfig


class LockWatchingBody:
    """A body that notes whether the board lock was held while it was asked to work."""

    def __init__(self, lock: threading.Lock) -> None:
        self.lock, self.held = lock, []

    def forward(self, anchor):
        self.held.append(self.lock.locked())
        return MoveResult(True)

    def turn(self, direction):
        self.held.append(self.lock.locked())
        return MoveResult(True)

    def sonar(self, side):
        self.held.append(self.lock.locked())
        return 40


def test_the_board_lock_is_let_go_while_the_body_works_and_taken_back_after():
    lock = threading.Lock()
    node = SimpleNamespace(lock=lock, in_cycle=False)
    body = LockWatchingBody(lock)
    wrapped = _LetGo(body, node)
    with lock:
        node.in_cycle = True
        assert wrapped.forward("front").ok and wrapped.turn(1).ok and wrapped.sonar("left") == 40
        assert lock.locked()  # the cycle has the board again
        node.in_cycle = False
    assert body.held == [False, False, False]
    assert wrapped.forward(None).ok and body.held[-1] is False and not lock.locked()  # outside a cycle: untouched


def _node(members: list[str], remote_body: bool, dead: tuple[str, ...] = ()) -> RobotNode:
    """A robot node with a member and its ring, not brought up (no Zenoh, no body)."""
    config = RobotConfig("r1", "t", members)
    node = RobotNode(config, None, {}, None, None, None, remote_body=remote_body)  # type: ignore[arg-type]
    ring = Ring("t", "r1", members, now=0.0)
    for m in members:
        ring.membership(m, m not in dead, 0.0, {}, 0)
    node.member = Member(node.keys, "r1", SimpleNamespace(blackboard=Blackboard("r1")), ring)
    return node


def _ready_when(node: RobotNode, taker: str) -> tuple[bool, bool]:
    """(due, getting ready) once the node has heard ``taker`` take the token."""
    node.member.ring.receive(Taken("t", 1, 1, taker), 0.01, None, None)  # type: ignore[union-attr]
    node._get_ready(0.01)
    return node._due, not node._unready.is_set()


def test_a_simulated_robot_gets_ready_for_its_turn_over_the_last_quarter_of_the_ring():
    eight = [f"r{i}" for i in range(1, 9)]
    # r1 comes two hops after r7 and three after r6, in a ring of eight: two hops is a quarter
    assert _ready_when(_node(eight, remote_body=True), "r7") == (True, True)
    assert _ready_when(_node(eight, remote_body=True), "r6") == (False, False)
    assert _ready_when(_node(eight, remote_body=True), "r8") == (True, True)
    # a body that times its own motions keeps thinking; it takes entries in when next
    assert _ready_when(_node(eight, remote_body=False), "r8") == (True, False)
    assert _ready_when(_node(eight, remote_body=False), "r7") == (False, False)
    # in a team of three a quarter is no hop: never held back, though due when next
    assert _ready_when(_node(["r1", "r2", "r3"], remote_body=True), "r3") == (True, False)


def test_a_survivor_gets_ready_over_a_quarter_of_the_ring_that_is_left():
    eight = [f"r{i}" for i in range(1, 9)]
    # four of eight left (r1, r2, r7, r8): a quarter is one hop, next after r8
    assert _ready_when(_node(eight, True, dead=("r3", "r4", "r5", "r6")), "r8") == (True, True)
    assert _ready_when(_node(eight, True, dead=("r3", "r4", "r5", "r6")), "r7") == (False, False)
    # three left: no hop is a quarter, so it never holds its thinking back (it would
    # always be near its turn)
    assert _ready_when(_node(eight, True, dead=("r2", "r3", "r4", "r5", "r6")), "r8") == (True, False)
