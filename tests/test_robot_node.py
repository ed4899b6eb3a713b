"""The robot node's control side without Zenoh: the board is let go while the body works."""

import threading
from types import SimpleNamespace

from collective.body import MoveResult
from collective.robot import _LetGo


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
