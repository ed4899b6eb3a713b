"""Ways to get BrainStem bodies: one on a real port, or a team of emulated ones on ptys.

Emulated team runs live on virtual time (:class:`VirtualClock`, one per robot), so the
same seed gives the same map however loaded the machine is, and a drive pulse costs no
wall time.
"""

from __future__ import annotations

import contextlib
from dataclasses import replace
from typing import Iterator

from collective.body import BodySpec
from collective.drivers.brainstem.body import BrainStemBody
from collective.drivers.brainstem.calibration import Calibration
from collective.drivers.brainstem.clock import VirtualClock
from collective.drivers.brainstem.emulator import EmulatorConfig, team_stems
from collective.drivers.brainstem.errors import BrainStemError
from collective.drivers.brainstem.link import Link
from collective.drivers.brainstem.ptyserver import PtyServer
from collective.sim import robot_names
from collective.sim.body import Physics
from collective.sim.models import NoiseModel

#: Reply timeout of emulated bodies: replies come as fast as the host machine lets them,
#: and a generous bound keeps a loaded machine from turning slow replies into retries
#: (a retried compass read would draw its noise again and change the run).
EMULATED_REPLY_TIMEOUT_S = 1.0


@contextlib.contextmanager
def emulated_bodies(physics: Physics, noise: NoiseModel, seed: int,
                    calibration: Calibration | None = None) -> Iterator[list[BrainStemBody]]:
    """A BrainStem body per robot of ``physics``, each over its own emulated stem on a pty.

    The stems share ``physics`` (so sonars see the other robots) and run in one server
    thread; every body talks to its stem through pyserial, the link and the drivers,
    byte for byte as it would to a real robot. Each body and its stem share a
    :class:`VirtualClock` that moves only while the body sleeps (drive pulses, ranging),
    so motion follows the commands and not the host's load. The line is unpaced: on
    virtual time nothing would move the clock while the host waits for a reply, and the
    9600-baud cost is measured on the wall clock by :mod:`.bench` instead.
    """
    base = (calibration or Calibration()).scaled(1.0)
    cal = replace(base, reply_timeout_s=max(base.reply_timeout_s, EMULATED_REPLY_TIMEOUT_S),
                  cell_inches=physics.world.cell_inches, sonar_range_inches=physics.world.sonar_range_inches)
    clocks = [VirtualClock() for _ in physics.cells]
    stems = team_stems(physics, noise, seed, EmulatorConfig(baud=None), clocks[0].now())
    with contextlib.ExitStack() as stack:
        server = stack.enter_context(PtyServer(stems, clocks))
        bodies = []
        for i, (path, clock) in enumerate(zip(server.paths, clocks)):
            link = stack.enter_context(Link.open(path, cal.link_config(), clock))
            clock.bind(server.far_end(i, link.stats))
            link.resync()
            bodies.append(BrainStemBody(link, cal))
        try:
            yield bodies
        finally:
            for body in bodies:
                with contextlib.suppress(BrainStemError):
                    body.stop()


@contextlib.contextmanager
def brainstem_body(port: str, calibration: dict[str, object] | None = None,
                   spec: BodySpec | None = None) -> Iterator[BrainStemBody]:
    """The body ``collective run`` drives on a real port (or a pty, or a ``brainstem://`` URL).

    ``calibration`` is the robot TOML's ``[calibration]`` table; the link is resynchronised
    before the body is handed out and the treads are stopped when it is given back.
    """
    spec = spec or BodySpec()
    cal = Calibration.from_mapping({**(calibration or {}), "port": port, "cell_inches": spec.cell_inches,
                                    "sonar_range_inches": spec.sonar_range_inches})
    # The table describes the robot at life's pace; an emulator run ``time_scale`` times
    # faster (``brainstem emulate --time-scale``) moves, ranges and times out that much sooner.
    cal = replace(cal, time_scale=1.0).scaled(cal.time_scale)
    with Link.open(cal.port, cal.link_config()) as link:
        link.resync()
        body = BrainStemBody(link, cal)
        try:
            yield body
        finally:
            with contextlib.suppress(BrainStemError):
                body.stop()


def emulated_spec(physics: Physics) -> BodySpec:
    """What an emulated body is: its world's cell size, sonar reach and light reach."""
    world = physics.world
    return BodySpec(world.cell_inches, world.sonar_range_inches, world.light_range_cells)


@contextlib.contextmanager
def brainstem_team(options: object, calibration: Calibration | None = None) -> Iterator[object]:
    """A :class:`~collective.sim.team.LocalTeam` for ``options`` whose robots drive emulated BrainStems."""
    from collective.sim.body import team_bodies
    from collective.sim.models import NOISE
    from collective.sim.team import LocalTeam, SimOptions

    assert isinstance(options, SimOptions)
    world = options.world
    starts = world.with_robots(options.robots, options.seed)
    names = robot_names(len(starts))
    physics, _ = team_bodies(world, starts, names, NOISE[options.noise], options.seed)
    spec = emulated_spec(physics)
    with emulated_bodies(physics, NOISE[options.noise], options.seed, calibration) as bodies:
        yield LocalTeam.build(options, bodies=[(b, spec) for b in bodies])


def run_brainstem_sim(options: object, calibration: Calibration | None = None) -> dict[str, object]:
    """Run a simulated team on emulated BrainStems; the run report."""
    import time

    with brainstem_team(options, calibration) as team:
        start = time.perf_counter()
        done = team.run()  # type: ignore[attr-defined]
        return team.report(done, time.perf_counter() - start)  # type: ignore[attr-defined]
