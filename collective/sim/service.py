"""The simulated world as a service: body requests in, readings and motion results out.

Pure: :class:`transport.bodies.BodyServer` carries the requests over Zenoh. Motions
carry a request id, so one asked again after a lost reply is not made twice.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

from collective.heading import SIDES, Heading
from collective.sim.body import team_bodies
from collective.sim.models import NoiseModel
from collective.sim.world import World


class WorldService:
    """Every body of a simulated team; counts each robot's cycles (``sense`` requests)."""

    def __init__(self, world: World, starts: list[tuple[int, int, Heading]], names: list[str],
                 noise: NoiseModel, seed: int, on_cycle: Callable[[str, int], None] | None = None) -> None:
        self.physics, bodies = team_bodies(world, starts, names, noise, seed)
        self.bodies = dict(zip(names, bodies))
        self.cycles = {name: 0 for name in names}
        # The last motion each robot asked for, by its request id, with its result: a robot
        # that lost the reply asks again with the same id and must not be moved twice.
        self._motions: dict[str, tuple[int, Any]] = {}
        self._on_cycle = on_cycle
        self._lock = threading.Lock()  # one physics; requests come from many threads

    def handle(self, robot: str, op: str, args: dict[str, Any]) -> Any:
        """Answer one request; raises ``ValueError`` for a bad one."""
        body = self.bodies.get(robot)
        if body is None:
            raise ValueError(f"no simulated body {robot!r}")
        if op == "sense" and self._on_cycle is not None:
            self._on_cycle(robot, self.cycles[robot] + 1)  # before answering: faults land here
        with self._lock:
            return self._call(robot, op, args)

    def pose(self, robot: str) -> tuple[int, int, Heading]:
        """Where ``robot``'s body stands now, and which way it faces."""
        with self._lock:
            return self._pose(robot)

    def _pose(self, robot: str) -> tuple[int, int, Heading]:
        i = self.bodies[robot].index
        x, y = self.physics.cells[i]
        return x, y, self.physics.headings[i]

    def _call(self, robot: str, op: str, args: dict[str, Any]) -> Any:
        body = self.bodies[robot]
        if op == "sense":
            self.cycles[robot] += 1
            return {"sonar": [body.sonar(s) for s in SIDES], "light": [body.light(s) for s in SIDES],
                    "compass": body.compass()}
        if op == "sonar":
            return body.sonar(_side(args))
        if op == "compass":
            return body.compass()
        if op == "spec":
            return body.spec().to_wire()
        if op in ("forward", "turn"):
            request = args.get("id")
            if type(request) is not int:
                raise ValueError(f"{op} needs an integer request id, got {request!r}")
            done = self._motions.get(robot)
            if done is not None and done[0] == request:
                return done[1]  # a repeat of a motion already made: its result, no second move
            if op == "forward":
                anchor = args.get("anchor")
                if anchor not in (None, "front", "back"):
                    raise ValueError(f"bad anchor {anchor!r}")
                r = body.forward(anchor)
            else:
                direction = args.get("direction")
                if direction not in (1, -1):
                    raise ValueError(f"bad turn direction {direction!r}")
                r = body.turn(direction)
            result = [r.ok, r.pulses, r.detail]
            self._motions[robot] = (request, result)
            return result
        if op == "pose":
            x, y, heading = self._pose(robot)
            return [x, y, int(heading)]
        if op == "stop":
            body.stop()
            return True
        raise ValueError(f"unknown body operation {op!r}")


def _side(args: dict[str, Any]) -> str:
    side = args.get("side")
    if side not in SIDES:
        raise ValueError(f"bad side {side!r}")
    return side
