"""``collective brainstem ...`` and the pieces ``collective sim --body brainstem`` needs.

:func:`register` adds the ``brainstem`` subcommand to the main parser (``probe`` and
``emulate``); :func:`emulated_bodies` gives a simulated team BrainStem bodies that each
drive their own emulated stem over a real pty; :func:`brainstem_team` swaps them into a
built :class:`LocalTeam`.

Emulated team runs live on virtual time (:class:`VirtualClock`, one per robot), so the
same seed gives the same map however loaded the machine is, and a drive pulse costs no
wall time. ``collective brainstem emulate`` serves a robot to another process, which
cannot share a virtual clock: it runs on the wall clock, ``--time-scale`` times faster
than life.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from dataclasses import replace
from typing import Iterator

from collective.drivers.brainstem.body import BrainStemBody
from collective.drivers.brainstem.calibration import Calibration
from collective.drivers.brainstem.clock import VirtualClock
from collective.drivers.brainstem.emulator import EmulatorConfig, team_stems, world_physics
from collective.drivers.brainstem.errors import BrainStemError
from collective.drivers.brainstem.link import Link
from collective.drivers.brainstem.ptyserver import PtyServer
from collective.sim.body import Physics
from collective.sim.models import NOISE, NoiseModel

#: Reply timeout of emulated bodies: replies come as fast as the host machine lets them,
#: and a generous bound keeps a loaded machine from turning slow replies into retries
#: (a retried compass read would draw its noise again and change the run).
EMULATED_REPLY_TIMEOUT_S = 1.0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``brainstem probe`` and ``brainstem emulate`` to the ``collective`` parser."""
    parser = subparsers.add_parser("brainstem", help="talk to (or emulate) a BrainStem GP + Moto robot",
                                   description="First checks on BrainStem hardware, and an emulated robot.")
    sub = parser.add_subparsers(dest="brainstem_command", required=True)
    probe = sub.add_parser("probe", help="list the modules and IIC devices that answer on a port")
    probe.add_argument("--port", required=True, help="a serial device, a pty or a pyserial URL")
    probe.add_argument("--baud", type=int, default=9600)
    probe.set_defaults(func=_probe)
    emulate = sub.add_parser("emulate", help="serve one emulated robot on a new pty until interrupted")
    emulate.add_argument("--world", default="tabletop", help="a bundled world or a .world/.map file")
    emulate.add_argument("--robot", type=int, default=1, help="which robot of the world (1-based)")
    emulate.add_argument("--noise", choices=sorted(NOISE), default="realistic")
    emulate.add_argument("--seed", type=int, default=1)
    emulate.add_argument("--time-scale", type=float, default=1.0,
                         help="run the robot this many times faster than life (default 1)")
    emulate.add_argument("--mute-after", type=int, default=None, metavar="N",
                         help="fall silent after N host commands (heartbeat echoes not counted): no more "
                              "replies or heartbeats, though the robot still obeys; default: never")
    emulate.set_defaults(func=_emulate)


def _probe(args: argparse.Namespace) -> int:
    from collective.drivers.brainstem.devices import probe
    from collective.drivers.brainstem.link import LinkConfig

    try:
        with Link.open(args.port, LinkConfig(baud=args.baud)) as link:
            link.resync()
            found = probe(link)
    except (BrainStemError, OSError) as err:
        print(f"collective: error: {args.port}: {err}", file=sys.stderr)
        return 1
    for item in found:
        print(f"{item.kind:7s} {item.address:#04x}  {item.detail}")
    if not found:
        print("nothing answered", file=sys.stderr)
    return 0 if found else 1


def _emulate(args: argparse.Namespace) -> int:
    from collective.sim.world import WorldError, load_world

    try:
        world = load_world(args.world)
    except WorldError as err:
        print(f"collective: error: {err}", file=sys.stderr)
        return 2
    if args.mute_after is not None and args.mute_after < 0:
        print(f"collective: error: --mute-after must be 0 or more, not {args.mute_after}", file=sys.stderr)
        return 2
    if not args.time_scale > 0:
        print(f"collective: error: --time-scale must be positive, not {args.time_scale}", file=sys.stderr)
        return 2
    physics = world_physics(world, max(args.robot, len(world.starts)), args.seed)
    if not 1 <= args.robot <= len(physics.cells):
        print(f"collective: error: {world.name} has no robot {args.robot}", file=sys.stderr)
        return 2
    stems = team_stems(physics, NOISE[args.noise], args.seed, EmulatorConfig(time_scale=args.time_scale),
                       time.monotonic())
    stem = stems[args.robot - 1]
    stem.faults.mute_after = args.mute_after
    server = PtyServer([stem])
    print(server.paths[0], flush=True)
    # A robot process believes its TOML's [start]: a start that differs puts its whole map
    # and every pose it reports off by as much as the two differ (README, collective brainstem).
    x, y = physics.cells[args.robot - 1]
    heading = physics.headings[args.robot - 1].name.lower()
    print(f"collective: robot {args.robot} of {world.name} stands at {x},{y} facing {heading}: "
          f'its TOML needs [start] x = {x}, y = {y}, heading = "{heading}"', file=sys.stderr, flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        return 0
    finally:
        server.close()
    return 0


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
    cal = replace(base, reply_timeout_s=max(base.reply_timeout_s, EMULATED_REPLY_TIMEOUT_S))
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
def brainstem_team(options: object, calibration: Calibration | None = None) -> Iterator[object]:
    """A :class:`LocalTeam` for ``options`` whose robots drive emulated BrainStems.

    The team is built as usual, then each robot's simulated body and cycle are replaced
    by a BrainStem body on the team's own physics.
    """
    from collective.arbiter import ARBITERS
    from collective.mapping import mapping_cycle
    from collective.sim.team import LocalTeam, SimOptions

    assert isinstance(options, SimOptions)
    team = LocalTeam.build(options)
    physics = team.robots[0].body.physics
    with emulated_bodies(physics, NOISE[options.noise], options.seed, calibration) as bodies:
        for robot, body in zip(team.robots, bodies):
            robot.body = body
            robot.cycle = mapping_cycle(body, ARBITERS[options.arbiter]())
        yield team


@contextlib.contextmanager
def brainstem_body(port: str, calibration: dict[str, object] | None = None, cell_inches: int = 16,
                   sonar_range_inches: int = 240) -> Iterator[BrainStemBody]:
    """The body ``collective run`` drives on a real port (or a pty, or a ``brainstem://`` URL).

    ``calibration`` is the robot TOML's ``[calibration]`` table; the link is resynchronised
    before the body is handed out and the treads are stopped when it is given back.
    """
    cal = Calibration.from_mapping({**(calibration or {}), "port": port, "cell_inches": cell_inches,
                                    "sonar_range_inches": sonar_range_inches})
    with Link.open(cal.port, cal.link_config()) as link:
        link.resync()
        body = BrainStemBody(link, cal)
        try:
            yield body
        finally:
            with contextlib.suppress(BrainStemError):
                body.stop()


def run_brainstem_sim(options: object, calibration: Calibration | None = None) -> dict[str, object]:
    """Run a simulated team on emulated BrainStems; the report of DESIGN.md 7."""
    with brainstem_team(options, calibration) as team:
        start = time.perf_counter()
        done = team.run()
        return team.report(done, time.perf_counter() - start)

