"""``collective brainstem probe|emulate``: first checks on BrainStem hardware, and an emulated robot.

``collective brainstem emulate`` serves a robot to another process, which cannot share a
virtual clock (see :mod:`collective.drivers.brainstem.bodies`): it runs on the wall
clock, ``--time-scale`` times faster than life.
"""

from __future__ import annotations

import argparse
import sys
import time

from collective.sim.models import NOISE


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``brainstem probe`` and ``brainstem emulate`` to the ``collective`` parser."""
    parser = subparsers.add_parser("brainstem", help="talk to (or emulate) a BrainStem GP + Moto robot",
                                   description="First checks on BrainStem hardware, and an emulated robot.")
    sub = parser.add_subparsers(dest="brainstem_command", required=True)
    probe = sub.add_parser("probe", help="list the modules and IIC devices that answer on a port")
    probe.add_argument("--port", required=True, help="a serial device, a pty or a pyserial URL")
    probe.add_argument("--baud", type=int, default=9600, help="the serial link's speed (default 9600)")
    probe.set_defaults(func=_probe)
    emulate = sub.add_parser("emulate", help="serve one emulated robot on a new pty until interrupted")
    emulate.add_argument("--world", default="tabletop", help="a bundled world or a .world/.map file")
    emulate.add_argument("--robot", type=int, default=1, help="which robot of the world (1-based)")
    emulate.add_argument("--noise", choices=sorted(NOISE), default="realistic",
                         help="the emulated sensors' and motors' noise (default: realistic)")
    emulate.add_argument("--seed", type=int, default=1, help="the noise's seed (default: 1)")
    emulate.add_argument("--time-scale", type=float, default=1.0,
                         help="run the robot this many times faster than life (default 1)")
    emulate.add_argument("--mute-after", type=int, default=None, metavar="N",
                         help="fall silent after N host commands (heartbeat echoes not counted): no more "
                              "replies or heartbeats, though the robot still obeys; default: never")
    emulate.set_defaults(func=_emulate)


def _probe(args: argparse.Namespace) -> int:
    from collective.drivers.brainstem.devices import probe
    from collective.drivers.brainstem.errors import BrainStemError
    from collective.drivers.brainstem.link import Link, LinkConfig

    try:
        link = Link.open(args.port, LinkConfig(baud=args.baud))
    except BrainStemError as err:  # no such port: bad input, as a missing file is (the error names it)
        print(f"collective: error: {err}", file=sys.stderr)
        return 2
    try:
        with link:
            link.resync()
            found = probe(link)
    except (BrainStemError, OSError) as err:  # a port that opens but no stem that answers
        print(f"collective: error: {args.port}: {err}", file=sys.stderr)
        return 1
    for item in found:
        print(f"{item.kind:7s} {item.address:#04x}  {item.detail}")
    if not found:
        print("nothing answered", file=sys.stderr)
    return 0 if found else 1


def _emulate(args: argparse.Namespace) -> int:
    from collective.drivers.brainstem.emulator import EmulatorConfig, team_stems, world_physics
    from collective.drivers.brainstem.ptyserver import PtyServer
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
