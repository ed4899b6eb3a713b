"""The bodies a robot process can drive, chosen by its config: the composition root's part.

A ``sim`` body asks a world process over Zenoh (:class:`collective.transport.bodies.RemoteBody`);
a ``brainstem`` body drives a BrainStem GP + Moto on a serial port, a pty or a
``brainstem://`` URL. The robot node itself never knows which it has.
"""

from __future__ import annotations

import contextlib
import logging
from typing import Any, Iterator

from collective.body import Body, BodySpec
from collective.robot_config import RobotConfig

log = logging.getLogger(__name__)


@contextlib.contextmanager
def open_body(config: RobotConfig, session: Any, stopping: Any = None) -> Iterator[Body]:
    """The body ``config`` names, for the ``with``'s length: a BrainStem is given back with
    its drives stopped on every way out; a simulated body stays the world's (the robot
    stops it as it leaves). Waiting for a world gives up when ``stopping`` (an event) is set."""
    if config.body == "brainstem":
        from collective.drivers.brainstem.bodies import brainstem_body

        with brainstem_body(config.port or "", config.calibration, config.spec) as body:
            yield body
        return
    from collective.transport.bodies import RemoteBody
    from collective.transport.keys import TeamKeys

    body = RemoteBody(session, TeamKeys(config.team), config.robot)
    body.wait_for_world(stopping=stopping)
    yield body


def body_spec(config: RobotConfig, body: Body) -> BodySpec:
    """What the body is: a simulated body's world says so (and wins over the config, with a
    warning); a real body's config does, or the defaults."""
    told = getattr(body, "spec", None)
    if not callable(told):
        return config.spec or BodySpec()
    spec = told()
    if config.spec is not None and config.spec != spec:
        log.warning("%s: the world says the body is %s, not %s as configured; using the world's",
                    config.robot, spec, config.spec)
    return spec
