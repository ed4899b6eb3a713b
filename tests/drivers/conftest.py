"""Emulated BrainStems on real ptys for the driver tests.

Two kinds of rig: ``rig`` runs the stems on the wall clock, twenty times faster than
life, for the tests about the line itself (timeouts, heartbeats missed in real time, a
dead link); ``virtual_rig`` runs them on virtual time, for everything that moves the
robot, so that where it ends up never depends on the machine's load.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any

import pytest

from collective.drivers.brainstem.calibration import Calibration
from collective.drivers.brainstem.clock import VirtualClock
from collective.drivers.brainstem.emulator import EmulatedStem, EmulatorConfig, team_stems, world_physics
from collective.drivers.brainstem.link import Link
from collective.drivers.brainstem.ptyserver import PtyServer
from collective.sim.body import Physics
from collective.sim.models import NOISE
from collective.sim.world import load_world

#: Emulated robots run this much faster than life in the tests.
SCALE = 20.0


@dataclass
class Rig:
    """A world, its stems on ptys, and one link to robot 1's stem."""

    physics: Physics
    stems: list[EmulatedStem]
    server: PtyServer
    link: Link
    calibration: Calibration

    @property
    def stem(self) -> EmulatedStem:
        return self.stems[0]


def open_rig(world: str = "tabletop", noise: str = "none", scale: float = SCALE,
             calibration: Calibration | None = None) -> Rig:
    """Robot 1's stem of ``world`` on the wall clock, ``scale`` times faster than life."""
    physics = world_physics(load_world(world))
    stems = team_stems(physics, NOISE[noise], 7, EmulatorConfig(time_scale=scale), time.monotonic())
    server = PtyServer(stems).start()
    cal = (calibration or Calibration()).scaled(scale)
    link = Link.open(server.paths[0], cal.link_config())
    link.resync()
    return Rig(physics, stems, server, link, cal)


def open_virtual_rig(world: str = "tabletop", noise: str = "none", calibration: Calibration | None = None,
                     seed: int = 7) -> Rig:
    """Robot 1's stem of ``world`` on virtual time, as ``collective sim --body brainstem`` runs it."""
    physics = world_physics(load_world(world))
    clocks = [VirtualClock() for _ in physics.cells]
    stems = team_stems(physics, NOISE[noise], seed, EmulatorConfig(baud=None))
    server = PtyServer(stems, clocks).start()
    cal = calibration or Calibration()
    link = Link.open(server.paths[0], cal.link_config(), clocks[0])
    clocks[0].bind(server.far_end(0, link.stats))
    link.resync()
    return Rig(physics, stems, server, link, cal)


@contextmanager
def rig_open(r: Rig) -> Iterator[Rig]:
    """``r``, closed (link, then server) on every way out."""
    try:
        yield r
    finally:
        r.link.close()
        r.server.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    with rig_open(open_rig()) as r:
        yield r


@pytest.fixture
def virtual_rig() -> Iterator[Rig]:
    with rig_open(open_virtual_rig()) as r:
        yield r


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Rig]]:
    """Opens rigs with options (``virtual=True`` for :func:`open_virtual_rig`); all closed afterwards."""
    with ExitStack() as stack:
        def make(virtual: bool = False, **options: Any) -> Rig:
            return stack.enter_context(rig_open((open_virtual_rig if virtual else open_rig)(**options)))

        yield make
