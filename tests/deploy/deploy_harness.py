"""A world in the test process and `collective run` robot processes, for deployment tests.

Like ``ZenohTeam``, but every session is opened from a config the test chooses (TLS
team configs, a router's clients, endpoints inside network namespaces), and robots may
be started behind a command prefix (``ip netns exec NS``).
"""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

import zenoh

from collective.blackboard import Blackboard
from collective.mapping.task import TASK as MAPPING
from collective.member import HeardEntry, HeardRing, Intake
from collective.robot_config import RobotConfig, robot_toml
from collective.sim.models import NOISE
from collective.sim.service import WorldService
from collective.sim.world import load_world
from collective.sim.zenoh_team import RingWatch
from collective.task import TeamView
from collective.transport.bodies import BodyServer
from collective.transport.config import ZenohSettings
from collective.transport.keys import TeamKeys
from collective.transport.link import Sample, TeamLink


def write_robot_toml(path: Path, name: str, team: str, members: list[str], zenoh_config_file: Path,
                     hop_timeout: float = 0.25, loss_timeout: float | None = None) -> Path:
    config = RobotConfig(name, team, members, zenoh=ZenohSettings(config_file=str(zenoh_config_file)),
                         hop_timeout=hop_timeout, loss_timeout=loss_timeout)
    path.write_text(robot_toml(config))
    return path


def spawn_robot(toml: Path, log: Path, prefix: Sequence[str] = ()) -> subprocess.Popen:
    """``collective run --config TOML`` in a fresh interpreter (never a fork of a Zenoh process)."""
    with open(log, "ab") as out:
        return subprocess.Popen([*prefix, sys.executable, "-m", "collective", "run", "--config", str(toml)],
                                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def stop(procs: Sequence[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class PacedBodyServer(BodyServer):
    """A world whose bodies sense no faster than real ones: each robot's queries are
    answered in order on a thread of its own, a ``sense`` at most every ``pace`` seconds
    (an SRF08 takes 65 ms to range; a real cycle of four is slower still)."""

    def __init__(self, *args, names: Sequence[str], pace: float, **kwargs) -> None:
        self.pace = pace
        self._queues: dict[str, queue.SimpleQueue] = {}
        self._workers: list[threading.Thread] = []
        super().__init__(*args, **kwargs)
        for name in names:
            q: queue.SimpleQueue = queue.SimpleQueue()
            self._queues[name] = q
            t = threading.Thread(target=self._serve, args=(q,), name=f"body-{name}", daemon=True)
            t.start()
            self._workers.append(t)

    def _on_query(self, query: zenoh.Query) -> None:
        robot = str(query.selector.key_expr).split("/")[2:3]
        q = self._queues.get(robot[0]) if robot else None
        if q is None:
            super()._on_query(query)  # not one of ours: rejected as usual
        else:
            q.put(query)

    def _serve(self, q: queue.SimpleQueue) -> None:
        last = 0.0
        while (query := q.get()) is not None:
            if str(query.selector.key_expr).endswith("/sense"):
                time.sleep(max(0.0, last + self.pace - time.monotonic()))
                last = time.monotonic()
            super()._on_query(query)
            del query  # dropping the query finalizes it (the asker's get ends)

    def close(self) -> None:
        super().close()
        for q in self._queues.values():
            q.put(None)
        for t in self._workers:
            t.join(timeout=5)


class World:
    """The simulated bodies of a team, served from this process, and a view of the team."""

    def __init__(self, config: zenoh.Config, team: str, robots: int, world: str = "office",
                 noise: str = "none", seed: int = 1,
                 on_cycle: Callable[[str, int], None] | None = None, pace: float = 0.0) -> None:
        self.keys = TeamKeys(team)
        self.world = load_world(world)
        self.starts = self.world.with_robots(robots, seed)
        self.names = [f"r{i + 1}" for i in range(len(self.starts))]
        self.service = WorldService(self.world, self.starts, self.names, NOISE[noise], seed, on_cycle)
        self.ring = RingWatch()
        self.done: set[str] = set()
        self.intake = Intake(self.keys, self.names)
        self.lock = threading.Lock()
        self.session = zenoh.open(config)
        if pace > 0:
            self.server: BodyServer = PacedBodyServer(self.session, self.keys, self.service.handle,
                                                      names=self.names, pace=pace)
        else:
            self.server = BodyServer(self.session, self.keys, self.service.handle)
        self.link = TeamLink(self.session, self.keys, self._on_sample, watch=("bb", "ring"))

    @property
    def rejected(self) -> int:
        return self.intake.rejected

    def _on_sample(self, sample: Sample) -> None:
        with self.lock:
            heard = self.intake.take(sample.key, sample.payload, sample.kind)
            if isinstance(heard, HeardEntry) and heard.entry.path == "done":
                self.done.add(heard.entry.owner)
            elif isinstance(heard, HeardRing):
                self.ring.saw(heard.message, time.monotonic())

    def taken(self, robot: str) -> int:
        with self.lock:
            return self.ring.taken.get(robot, 0)

    def taken_since(self, robot: str, t: float) -> int:
        with self.lock:
            return sum(1 for x in self.ring.taken_at.get(robot, []) if x >= t)

    def wait(self, until: Callable[[], bool], timeout: float, procs: Sequence[subprocess.Popen] = (),
             step: float = 0.05) -> bool:
        """Poll ``until`` (bounded by ``timeout``); False also when a robot process died."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if until():
                return True
            if any(p.poll() is not None for p in procs):
                return False
            time.sleep(step)
        return until()

    def all_done(self, robots: Sequence[str] | None = None) -> bool:
        with self.lock:
            return set(robots or self.names) <= self.done

    def boards(self, timeout: float = 2.0) -> dict[str, dict[tuple[str, str], int]]:
        """What each robot's queryable holds: responder -> {(owner, path): seq}."""
        held: dict[str, dict[tuple[str, str], int]] = {}
        # Every robot answers for the whole team: keep every reply, not one per key.
        for key, payload, responder in self.link.fetch_from(self.keys.board("*"), timeout):
            for entry in self.intake.entries([(key, payload)], "boards"):
                if responder:
                    held.setdefault(responder, {})[(entry.owner, entry.path)] = entry.seq
        return held

    def boards_agree(self, robots: Sequence[str], timeout: float = 20.0) -> dict[str, dict[tuple[str, str], int]]:
        """Ask until every robot answers with the same board (bounded); the last answers."""
        deadline = time.monotonic() + timeout
        while True:
            held = self.boards()
            if set(robots) <= set(held) and all(held[r] == held[robots[0]] for r in robots):
                return held
            if time.monotonic() > deadline:
                return held
            time.sleep(0.2)

    def score(self) -> tuple[float, float]:
        """(coverage, accuracy) of the team's map as the robots' queryables hold it."""
        view = TeamView.of(self.names, merged_board(self).snapshot(), self.world, self.starts)
        figures = MAPPING.figures(view)
        return figures["coverage"], figures["accuracy"]

    def close(self) -> None:
        self.link.close()
        self.server.close()
        self.session.close()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def merged_board(world: World) -> Blackboard:
    """Every robot's answer merged: the newest version of each entry anyone holds."""
    board = Blackboard("world")
    board.merge(world.intake.entries(world.link.fetch(world.keys.board("*"), 2.0), "merged board"))
    return board
