"""The ``collective`` command.

A team of small robots acting as one mind: simulate a team (``sim``), run one robot
(``run``), serve a simulated world (``world``), watch, record and replay a team, and
measure (``bench``). ``collective COMMAND --help`` tells more.
"""


from __future__ import annotations

import argparse
import errno
import json
import logging
import math
import os
import signal
import sys
from pathlib import Path

from typing import TYPE_CHECKING, Callable

from collective.arbiter import ARBITERS
from collective.sim import BUNDLED, robot_names
from collective.sim.models import NOISE
from collective.stopping import CycleInterrupted, Stop
from collective.transport.config import ConfigError, endpoint_port
from collective.tasks import DEFAULT_TASK, TaskError, briefed, load_task
from collective.text import count

if TYPE_CHECKING:
    from collective.task import Option, Task

# Only what the parser itself needs is imported above: Zenoh, numpy, the simulator and
# the tasks load in the commands that use them, so `--help` and light commands start fast.
#: Where a world process (``sim``, ``world``) listens unless told.
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
#: The faults ``sim`` injects into robot processes, and what each does.
FAULT_FLAGS = {"kill": "SIGKILL", "stop": "SIGSTOP (a hung robot)", "restart": "SIGKILL and start again"}
#: Commands (and ``bench`` subcommands) whose options depend on the task.
TASK_COMMANDS = {("sim",), ("world",), ("bench", "sim"), ("bench", "speedup")}

DESCRIPTION = ("A team of small robots acting as one mind: simulate a team (sim), run one robot (run), serve a "
               "simulated world (world), watch, record and replay a team, open it in Foxglove (foxglove, "
               "export, plot), and measure (bench). "
               "`collective COMMAND --help` tells more.")


def _task_arguments(p: argparse.ArgumentParser, task: Task | None) -> None:
    """``--task`` and the chosen task's own options, as ``--<option>`` flags (``task`` is
    ``None`` when the command line is not for this parser: then its options are not needed)."""
    p.add_argument("--task", default=DEFAULT_TASK, metavar="NAME",
                   help=f"the team's task: a registered name or package.module:attr (default: {DEFAULT_TASK})")
    if task is None:
        return
    group = p.add_argument_group(f"options of the {task.name} task")
    flags: set[str] = set()
    for o in task.options:
        flag, dest = f"--{o.name.replace('_', '-')}", f"task_{o.name}"
        if flag in flags:
            raise TaskError(f"task {task.name!r} declares option {flag} twice")
        flags.add(flag)
        try:
            if isinstance(o.default, bool):
                group.add_argument(flag, dest=dest, action=argparse.BooleanOptionalAction, default=None,
                                   help=f"{o.help} (default: {o.default})")
            else:
                group.add_argument(flag, dest=dest, default=None, choices=o.choices or None,
                                   type=None if o.choices else _option_type(o),
                                   metavar=None if o.choices else o.name.upper().replace("-", "_"),
                                   help=f"{o.help} (default: {o.default})")
        except argparse.ArgumentError:
            raise TaskError(f"task {task.name!r}: option {flag} clashes with one of the command's own") from None


def _option_type(option: Option) -> Callable[[str], object]:
    """An argparse type for a task option: its value, or an argparse error saying why not."""
    def convert(value: str) -> object:
        try:
            return option.convert(value)
        except ValueError as err:  # OptionError
            raise argparse.ArgumentTypeError(str(err)) from None
    return convert


def _task_flag(p: argparse.ArgumentParser) -> None:
    """``--task`` for a command that only looks at a team: how to read and draw its board."""
    p.add_argument("--task", default=DEFAULT_TASK, metavar="NAME",
                   help=f"the team's task, to read and draw its board (default: {DEFAULT_TASK})")


def _number(text: str) -> float:
    """A flag's number: finite (``--rate inf`` would redraw in a busy loop)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def team_name(text: str) -> str:
    """``--team``: a name the key space takes (it is the T of ``collective/T/...``)."""
    from collective.transport.keys import KeySpaceError, check_id

    try:
        return check_id("team", text)
    except KeySpaceError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _positive(text: str) -> float:
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be above 0, got {text}")
    return value


def _not_negative(text: str) -> float:
    value = _number(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def _at_least(least: int, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be at least {least}, got {text}")
    return value


def _at_least_one(text: str) -> int:
    return _at_least(1, text)


def _count(text: str) -> int:
    """A whole number, 0 or more: a count, or a random seed (Python's generators ignore a
    seed's sign, so -1 would give seed 1's run)."""
    return _at_least(0, text)


def _a_ring(text: str) -> int:
    """A team size a ring can be timed for: two robots or more (one has no hop)."""
    return _at_least(2, text)


def task_options_given(args: argparse.Namespace, task: Task) -> dict[str, object]:
    """The task options given on the command line (the rest keep the task's defaults)."""
    return {o.name: v for o in task.options if (v := getattr(args, f"task_{o.name}", None)) is not None}


def _chosen_task(argv: list[str]) -> Task | None:
    """The task the command line names, if its command takes one; ``None`` otherwise."""
    words = [a for a in argv if not a.startswith("-")]
    if tuple(words[:1]) not in TASK_COMMANDS and tuple(words[:2]) not in TASK_COMMANDS:
        return None
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--task", default=DEFAULT_TASK)
    known, _ = pre.parse_known_args(argv)
    return load_task(known.task)


class _Parser(argparse.ArgumentParser):
    """One-line errors naming the subcommand, with where to read more (not a usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _parser(task: Task | None) -> argparse.ArgumentParser:
    parser = _Parser(prog="collective", description=DESCRIPTION)
    parser.add_argument("-v", "--verbose", action="store_true", help="log what the robots reject and why")
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("sim", help="run a simulated team doing a task (mapping by default) in a world",
                         description="Run a simulated team doing a task in a world, show its progress, "
                                     "and report what it did.")
    sim.add_argument("--world", default="office",
                     help=f"a bundled world ({', '.join(BUNDLED)}), a .world/.map file (any MovingAI map) or a "
                          "generated map, KIND:SIDE:SIZE:SEED (rooms:64:7:1; see the README) (default: office)")
    sim.add_argument("--robots", type=_at_least_one, default=2, help="team size (default: 2)")
    sim.add_argument("--seed", type=_count, default=1, help="random seed: same seed, same run (default: 1)")
    sim.add_argument("--noise", choices=sorted(NOISE), default="realistic",
                     help="sensor and motion noise (default: realistic)")
    sim.add_argument("--max-steps", type=_at_least_one, default=20000,
                     help="give up once any robot has run this many cycles (over Zenoh, checked every 20 ms; "
                          "default: 20000)")
    sim.add_argument("--arbiter", choices=sorted(ARBITERS), default="winner-take-all",
                     help="arbitration strategy (default: winner-take-all, the thesis's)")
    sim.add_argument("--transport", choices=["zenoh", "local"], default=None,
                     help="zenoh (the default): one process per robot and a world process over Zenoh on "
                          "loopback; local: one process, boards merged after every robot's cycle "
                          "(the default with --body brainstem)")
    sim.add_argument("--body", choices=["sim", "brainstem"], default="sim",
                     help="sim: simulated bodies; brainstem: every robot drives its own emulated "
                          "BrainStem GP + Moto over a pty, byte for byte")
    sim.add_argument("--listen", metavar="ENDPOINT",
                     help=f"where the world process listens, for monitors (default {DEFAULT_LISTEN})")
    sim.add_argument("--zenoh-config", metavar="PATH",
                     help="the world process joins with this zenoh JSON5 (e.g. `collective certs`' "
                          "world/zenoh.json5); robot rN with the sibling rN/zenoh.json5 if there is one")
    sim.add_argument("--team", default="sim", type=team_name, help="the team's name (default: sim)")
    for action, what in FAULT_FLAGS.items():
        sim.add_argument(f"--{action}", action="append", default=[], metavar="R@STEP[:WHEN]",
                         help=f"{what} robot R's process at its step STEP, 1 or more (repeatable; zenoh only); "
                              f"WHEN waits from that step on for R to hold the token (holding), someone else to "
                              f"(idle), R to hand it on (passed), or R2 to hold it (holds=R2, STEP counting R2's)")
    sim.add_argument("--targets", type=_count, default=0, metavar="K",
                     help="place K light targets on reachable cells chosen by the seed, besides the world's own")
    solo = sim.add_mutually_exclusive_group()
    solo.add_argument("--solo-steps", type=_at_least_one, metavar="N",
                      help="one robot's steps on the same world, seed, noise and task: the report adds "
                           "steps_x_n, the team's steps x robots / N (1.0: N robots take 1/N of the time)")
    solo.add_argument("--solo", action="store_true",
                      help="first run one robot on the same world, seed, noise and task (in this process), "
                           "for the report's steps_x_n")
    sim.add_argument("--json", action="store_true",
                     help="print only the report, as JSON, on stdout (the picture and summary go to stderr)")
    sim.add_argument("--png", metavar="PATH", help="write a picture of the final map")
    sim.add_argument("--logs", metavar="DIR",
                     help="keep each robot process's config and log (rN.toml, rN.log) in DIR "
                          "(default: a temporary folder, removed at the end)")
    _task_arguments(sim, task)

    run = sub.add_parser("run", help="run one robot from its TOML config",
                         description="Run one robot: its behaviors, its board on Zenoh, the token ring.")
    run.add_argument("--config", required=True, metavar="PATH", help="the robot's TOML (see deploy/robots/)")
    run.add_argument("--port", metavar="PORT",
                     help="serial port of a BrainStem body (overrides the config's; a /dev/pts/N or "
                          "brainstem:// URL works too)")
    run.add_argument("--task", metavar="NAME", help="the task, over the config's [task] name")

    world = sub.add_parser("world", help="serve a simulated world's bodies to robot processes over Zenoh",
                           description="Serve the simulated bodies of a world to `collective run` robots "
                                       "(body kind \"sim\") over Zenoh, until interrupted.")
    world.add_argument("--world", default="office", help="bundled world name or file (default: office)")
    world.add_argument("--robots", type=_at_least_one, default=2, help="how many bodies to serve, r1..rN (default: 2)")
    world.add_argument("--seed", type=_count, default=1, help="random seed of placement and noise (default: 1)")
    world.add_argument("--noise", choices=sorted(NOISE), default="realistic",
                       help="sensor and motion noise (default: realistic)")
    world.add_argument("--team", default="sim", type=team_name, help="the team whose bodies these are (default: sim)")
    world.add_argument("--listen", metavar="ENDPOINT",
                       help=f"where robots and monitors reach the world (default: {DEFAULT_LISTEN})")
    world.add_argument("--zenoh-config", metavar="PATH",
                       help="join with this zenoh JSON5 instead (e.g. `collective certs`' world/zenoh.json5)")
    world.add_argument("--targets", type=_count, default=0, metavar="K",
                       help="place K light targets on reachable cells chosen by the seed, besides the world's own")
    _task_arguments(world, task)

    router = sub.add_parser("router", help="run a Zenoh router for teams that span networks",
                            description="Run a Zenoh router (mode \"router\") until interrupted.")
    router.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="where to listen (repeatable; default tcp/0.0.0.0:7447)")
    router.add_argument("--config", metavar="PATH", help="a zenoh JSON5 config (deploy/zenoh/), used as it is")

    def connection(p: argparse.ArgumentParser) -> None:
        _task_flag(p)
        p.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help="where the team is (repeatable; default tcp/127.0.0.1:7447, a running sim)")
        p.add_argument("--zenoh-config", metavar="PATH", help="a zenoh JSON5 config, used as it is")

    watch = sub.add_parser("watch", help="a live terminal view of a team",
                           description="Live view of a team: its merged map, poses, the token, each "
                                       "robot's last winner and attention, who is alive.")
    watch.add_argument("--team", default="sim", type=team_name, help="the team to watch (default: sim)")
    watch.add_argument("--rate", type=_positive, default=4.0, help="redraws per second, above 0 (default 4)")
    watch.add_argument("--seconds", type=_positive, help="stop after this long (default: until Ctrl-C)")
    watch.add_argument("--png", metavar="OUT", help="on leaving, write a picture of the map as it was then")
    connection(watch)

    record = sub.add_parser("record", help="record every sample of a team to a file",
                            description="Record every sample of a team's key space, with its time, until "
                                        "interrupted; `collective map` and `replay` read the file.")
    record.add_argument("--team", default="sim", type=team_name, help="the team to record (default: sim)")
    record.add_argument("--out", required=True, metavar="FILE", help="the recording to write")
    record.add_argument("--seconds", type=_positive, help="stop after this long (default: until Ctrl-C)")
    record.add_argument("--force", action="store_true", help="replace FILE if it exists (else that is an error)")
    connection(record)

    replay = sub.add_parser("replay", help="publish a recording back",
                            description="Publish a recording's samples back on the key space, at its pace "
                                        "or one at a time.")
    replay.add_argument("file", metavar="FILE", help="a recording made by `collective record`")
    pace = replay.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=_not_negative, default=1.0, help="times the original pace (0: as fast as possible)")
    pace.add_argument("--step", action="store_true", help="one sample per Enter")
    connection(replay)

    mapcmd = sub.add_parser("map", help="the map a recording knew, as text and a PNG",
                            description="Draw what a recording's team knew at a moment, as text and a PNG.")
    mapcmd.add_argument("file", metavar="FILE", help="a recording made by `collective record`")
    mapcmd.add_argument("--png", metavar="OUT", help="also write the picture here")
    mapcmd.add_argument("--at", type=_not_negative, metavar="SECONDS",
                        help="the moment to draw, in seconds from the start (default: the end)")
    _task_flag(mapcmd)

    from collective.certs import register as register_certs
    from collective.drivers.cli import register
    from collective.foxglove.cli import register as register_foxglove

    register(sub)
    register_certs(sub)
    register_foxglove(sub, connection)

    bench = sub.add_parser("bench", help="measure performance figures (printed, never asserted)",
                           description="Measure performance figures; they are printed, never asserted.")
    bench_sub = bench.add_subparsers(dest="what", required=True)
    bsim = bench_sub.add_parser("sim", help="what a robot-step costs by team size and by map size; the control cycle",
                                description="Processor time per robot-step (noise none, local transport) for "
                                            "several team sizes on one map and for one team on a small and a "
                                            "large map, each with its ratio to the first; then the control cycle.")
    bsim.add_argument("--world", default="rooms:64:7:1",
                      help="the map for team sizes: a bundled world, a .world/.map file (any MovingAI map) or a "
                           "generated map, KIND:SIDE:SIZE:SEED (default: rooms:64:7:1, like MovingAI's room-64-64-8)")
    bsim.add_argument("--robots", type=_at_least_one, action="append", help="team sizes (repeatable; default 1, 4, 16)")
    bsim.add_argument("--small", default="rooms:32:3:1", help="the small map (default: rooms:32:3:1, 32x32)")
    bsim.add_argument("--large", default="rooms:194:7:1", help="the large map (default: rooms:194:7:1, 194x194)")
    bsim.add_argument("--map-robots", type=_at_least_one, default=2, help="team size on the small and large maps (default 2)")
    bsim.add_argument("--rounds", type=_at_least_one, default=3, help="missions per case; the median counts (default 3)")
    bsim.add_argument("--seconds", type=_positive, default=1.0, help="how long to run missions for the control cycle")
    bsim.add_argument("--targets", type=_count, default=0, metavar="K", help="place K light targets (as sim does)")
    _task_arguments(bsim, task)
    bspeed = bench_sub.add_parser("speedup", help="any task: how much sooner bigger teams finish, over seeds "
                                                  "(steps, not time)")
    bspeed.add_argument("--world", action="append", help="a world (repeatable; default office)")
    bspeed.add_argument("--robots", type=_at_least_one, action="append", help="team sizes (repeatable; default 1, 2, 4)")
    bspeed.add_argument("--seeds", type=_at_least_one, default=5, help="seeds 1..N (default 5)")
    bspeed.add_argument("--noise", choices=sorted(NOISE), default="realistic",
                        help="sensor and motion noise (default: realistic)")
    bspeed.add_argument("--targets", type=_count, default=0, metavar="K",
                        help="place K light targets per seed where a world has none")
    _task_arguments(bspeed, task)
    bring = bench_sub.add_parser("ring", help="token ring latency, rotation, recovery, bytes per hop, RSS")
    bring.add_argument("--robots", type=_a_ring, action="append",
                       help="team sizes to measure (repeatable; default 2, 4, 8, 16)")
    bring.add_argument("--seconds", type=_positive, default=2.0, help="how long to watch each ring")
    bring.add_argument("--world", default="rooms:128:7:1",
                       help="what the robots map for the busy figures (default: rooms:128:7:1, big enough to "
                            "keep 16 robots busy while measured)")
    # -- bench team (collective.teambench): how mapping scales with the team ------------------
    bteam = bench_sub.add_parser("team", help="steps x N against one robot, t90, travel overlap, straggler",
                                 description="How mapping scales with the team: for each world, seed and team "
                                             "size (noise none by default, local transport), the team's steps, "
                                             "steps x N against one robot's on the same world and seed, t90, "
                                             "travel overlap and straggler, then the means per team size; "
                                             "counts of steps, so the same on every machine.")
    bteam.add_argument("--world", action="append", metavar="NAME|PATH|SPEC",
                       help="a world, map file or generated map (rooms:64:7:1); repeatable "
                            "(default: the bundled worlds, the MovingAI maps in $COLLECTIVE_MOVINGAI, and generated maps)")
    bteam.add_argument("--robots", type=_at_least_one, action="append", help="team sizes (repeatable; default 1 2 4 8 16)")
    bteam.add_argument("--noise", choices=["none", "realistic"], default="none",
                       help="sensor and motion noise (default: none, where sim defaults to realistic)")
    bteam.add_argument("--seed", type=_count, action="append",
                       help="seed of the runs (repeatable: every world and size per seed, and the means over them; "
                            "default 1)")
    bteam.add_argument("--png", metavar="OUT", help="also plot the ratio against team size to this PNG")
    return parser


def _dispatch(args: argparse.Namespace) -> int:
    """Run the command ``args`` names; its exit code."""
    if getattr(args, "func", None) is not None:
        return args.func(args)
    if args.command == "sim":
        return _sim(args)
    if args.command in ("watch", "record", "replay", "map"):
        return _monitor(args)
    if args.command == "world":
        return _world(args)
    if args.command == "router":
        return _router(args)
    if args.command == "run":
        from collective.robot import run_robot
        from collective.robot_config import load_robot_config

        config = load_robot_config(args.config)
        if args.port:
            config.body, config.port = "brainstem", args.port
        if args.task:
            config.task = args.task
        from collective.body import BodyError
        from collective.task import OptionError

        try:
            return run_robot(config, _graceful(args))
        except OptionError as err:  # the task's options come from the file's [task] table
            raise OptionError(f"{args.config}: [task] {err}") from None
        except TaskError as err:  # so does its name, unless --task gave it
            raise TaskError(err if args.task else f"{args.config}: [task] {err}") from None
        except BodyError as err:
            from collective.drivers.brainstem.errors import CalibrationError, PortError

            if isinstance(err, CalibrationError):
                print(f"collective: error: {args.config}: [calibration] {err}", file=sys.stderr)
                return 2
            if isinstance(err, PortError):
                print(f"collective: error: {config.robot}: {err} (the robot's port: --port or [body] port)",
                      file=sys.stderr)
                return 2
            if config.body == "brainstem":
                hint = f"is the BrainStem on {config.port} powered and cabled, at the [calibration] baud rate?"
            else:
                where = ", ".join(config.zenoh.connect) or config.zenoh.config_file or "its endpoints"
                hint = f"for a simulated body, is `collective world --team {config.team}` running and reachable " \
                       f"at {where}?"
            print(f"collective: error: {config.robot}'s body does not answer ({err}); {hint}", file=sys.stderr)
            return 2
    return _bench(args)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (2 for bad input)."""
    argv = sys.argv[1:] if argv is None else argv
    # First thing: a signal while the task and the parser load must not print a traceback.
    signals = Stop.install()
    try:
        task = _chosen_task(argv)
        args, extra = _parser(task).parse_known_args(argv)
        if task is None and args.command != "run" and getattr(args, "task", None):
            task = load_task(args.task)  # a command that looks at a team: needed now, never for --help
    except TaskError as err:
        print(f"collective: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return signals.code()
    if extra:
        where = f"collective {args.command}"
        hint = ""
        if task is not None and hasattr(args, "task"):  # `run` loads its task from the robot's TOML, later
            from collective.tasks import known_tasks

            if task.options and not any(hasattr(args, f"task_{o.name}") for o in task.options):
                hint = f"; {where} takes no task options (the robots were given theirs)"
            else:
                takes = ", ".join(f"--{o.name}" for o in task.options) or "no options"
                hint = f"; the {task.name} task takes {takes}; known tasks: {', '.join(known_tasks())}"
        if {"-v", "--verbose"} & set(extra):
            verbose = f"; -v goes before the subcommand (collective -v {args.command})"
            hint = verbose if set(extra) <= {"-v", "--verbose"} else hint + verbose
        print(f"{where}: error: unrecognized arguments: {' '.join(extra)}{hint} (see `{where} --help`)",
              file=sys.stderr)
        return 2
    args.task_object = task
    # SIGINT and SIGTERM: long-running commands (sim, world, router) stop at a safe point
    # and clean up within their bounds; the others unwind with KeyboardInterrupt.
    args.signals = signals
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        code = _dispatch(args)
        sys.stdout.flush()  # a reader gone away shows here, not as a traceback at exit
        return code
    except KeyboardInterrupt:
        return signals.code()
    except BrokenPipeError:
        # The reader went away (`collective bench team | head`): what is left to print has
        # nobody to read it. Point stdout at nothing, so the exit's flush cannot fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except OSError as err:
        if err.errno not in _FULL:
            raise
        # The output (or a file) could not be written: a full disk, say. Said once; the
        # exit's flush of what is still buffered must not fail again.
        print(f"collective: error: could not write {err.filename or 'the output'}: {err.strerror}", file=sys.stderr)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except Exception as err:
        said = _said(err)
        if said is None:
            raise
        prefix, code = said
        print(f"collective: {prefix}: {err}", file=sys.stderr)
        return code


#: What a write to a disk or device that takes no more says (a full disk, a quota, /dev/full).
_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
#: Errors that are the user's to fix: (module, class, prefix, exit code). A TransportError
#: is, say, a listen endpoint that is taken.
_USER_ERRORS = (
    ("collective.sim.world", "WorldError", "error", 2),
    ("collective.transport.config", "ConfigError", "error", 2),
    ("collective.sim.zenoh_team", "FaultError", "error", 2),
    ("collective.recording", "RecordingError", "error", 2),
    ("collective.tasks", "TaskError", "error", 2),
    ("collective.task", "OptionError", "error", 2),
    ("collective.drivers.brainstem.errors", "BrainStemError", "brainstem", 1),
    ("collective.transport.link", "TransportError", "error", 2),
)


def _said(err: Exception) -> tuple[str, int] | None:
    """How to report ``err`` if it is one of :data:`_USER_ERRORS` (prefix, exit code).

    Looked up in ``sys.modules``: an error class whose module was never imported cannot
    have been raised, so checking costs no import.
    """
    for module, name, prefix, code in _USER_ERRORS:
        cls = getattr(sys.modules.get(module), name, None)
        if cls is not None and isinstance(err, cls):
            return prefix, code
    return None


def _sim(args: argparse.Namespace) -> int:
    try:
        return _run_sim(args)
    except KeyboardInterrupt as err:
        # A signal raises only before the team started (then the stop is not graceful yet),
        # or cutting a stuck cycle short, which has said so: the run ends without its report.
        if not isinstance(err, CycleInterrupted):
            print(f"interrupted before the team started (while {args.world!r} was made and the robots placed)",
                  file=sys.stderr)
            if args.json:
                _never_started(args, args.world)
        raise


def _never_started(args: argparse.Namespace, world: str, **more: object) -> None:
    """``sim --json``'s report when a signal came before the team started, for whoever
    reads the pipe."""
    print(json.dumps({"world": world, "task": args.task, "robots": args.robots, "seed": args.seed,
                      "done": "interrupted", "steps": 0, "robot_steps": [0] * args.robots, **more}), flush=True)


def _run_sim(args: argparse.Namespace) -> int:
    from collective.sim.run import run_sim
    from collective.sim.team import LocalTeam, SimOptions, solo_steps
    from collective.sim.world import load_world

    if args.png is not None:
        _picture_file(args.png)
    world = load_world(args.world).with_targets(args.targets, args.seed)
    options = SimOptions(world, args.robots, args.seed, args.noise, args.max_steps, args.arbiter,
                         args.task, briefed(args.task_object, world, task_options_given(args, args.task_object)))
    options.load()  # an option the task does not take is an error before anything starts
    transport = args.transport or ("local" if args.body == "brainstem" else "zenoh")
    if transport == "local" and (args.kill or args.stop or args.restart):
        why = "--body brainstem runs on the local transport for now" if args.body == "brainstem" \
            else "give --transport zenoh"
        print(f"collective: error: faults act on robot processes, which only the Zenoh transport has: {why}",
              file=sys.stderr)
        return 2
    if transport == "local" and args.logs is not None:
        print("collective: error: --logs keeps the robot processes' logs: it needs --transport zenoh",
              file=sys.stderr)
        return 2
    if transport == "local" and (args.zenoh_config or args.listen):
        flag = "--zenoh-config" if args.zenoh_config else "--listen"
        local = "--transport local" if args.transport else "--body brainstem runs on the local transport, which"
        print(f"collective: error: {flag} is for the Zenoh transport; {local} uses no network",
              file=sys.stderr)
        return 2
    listen = _listen_once(args)
    if args.body == "brainstem" and transport != "local":
        print("collective: error: --body brainstem runs with --transport local for now", file=sys.stderr)
        return 2
    faults = []
    if args.kill or args.stop or args.restart:  # checked before the one-robot run, not after it
        from collective.sim.zenoh_team import Fault

        names = robot_names(args.robots)
        faults = [Fault.parse(action, spec, names)
                  for action in FAULT_FLAGS for spec in getattr(args, action)]
    _graceful(args)
    options.solo_steps = args.solo_steps
    if args.solo and transport != "local":
        from collective.sim.zenoh_team import check_world_start

        check_world_start(listen, args.zenoh_config)  # a taken port or a bad config now, not after the solo run
    if args.solo:
        options.solo_steps, how = solo_steps(options, args.signals.event)
        if how == "interrupted":
            print(f"interrupted during the one-robot run, at its step {options.solo_steps}", file=sys.stderr)
            if args.json:
                _never_started(args, world.name, solo_steps=options.solo_steps)
            return args.signals.code()
        print(f"one robot: {how} after {count(options.solo_steps, 'step')}"
              f"{' (so steps_x_n is an upper bound)' if how == 'max_steps' else ''}", file=sys.stderr)
    if args.body == "brainstem":
        from collective.drivers.brainstem.bodies import brainstem_team

        with brainstem_team(options) as team:
            args.signals.on_stop(team.interrupt_stuck)
            result, written = run_sim(team, world.name, args.seed, args.max_steps, args.json,  # type: ignore[arg-type]
                                      args.png, stop=args.signals.event)
        return args.signals.code() if result["done"] == "interrupted" else 0 if written else 1
    if transport == "local":
        team = LocalTeam.build(options)
        args.signals.on_stop(team.interrupt_stuck)
    else:
        from collective.sim.zenoh_team import ZenohTeam

        team = ZenohTeam(options, listen, faults, team=args.team, zenoh_config=args.zenoh_config,
                         workdir=_writable_dir(args.logs) if args.logs is not None else None)
    result, written = run_sim(team, world.name, args.seed, args.max_steps, args.json, args.png,
                              stop=args.signals.event)
    # A robot process that ended on its own is a failed run, whatever its teammates did;
    # so is a team with nobody left to finish, and a picture asked for and not written.
    failed = result.get("exited") or result["done"] == "no_survivors" or not written
    return args.signals.code() if result["done"] == "interrupted" else 1 if failed else 0


def _monitor(args: argparse.Namespace) -> int:
    from collective import monitor

    if getattr(args, "png", None) is not None:
        _picture_file(args.png)
    if getattr(args, "out", None) is not None:
        _writable_file(args.out, "--out", replace=args.force)
    if args.command == "map":
        return monitor.render_map(_existing(args.file), Path(args.png) if args.png else None, args.at,
                                  task=args.task_object)
    settings = monitor.settings_for(args.connect, args.zenoh_config)
    if args.command == "watch":
        return monitor.watch(args.team, settings, args.rate, args.seconds, _graceful(args),
                             Path(args.png) if args.png else None, task=args.task_object)
    if args.command == "record":
        return monitor.record(args.team, Path(args.out), settings, args.seconds, _graceful(args),
                              task=args.task_object)
    return monitor.replay(_existing(args.file), settings, args.speed, args.step, _graceful(args))


def _graceful(args: argparse.Namespace) -> Stop:
    """The process's stop, told to let the command finish its step and clean up."""
    args.signals.graceful = True
    return args.signals


def _writable_file(path: str, what: str, replace: bool = True, suffix: str = "", kind: str = "") -> str:
    """``path`` if a file can be written there; a one-line error now, not after a whole run.
    Without ``replace``, a file already there is an error too (a recording is data: it is
    replaced only when asked, with ``--force``); with ``suffix``, a name that does not end
    in it is (``kind`` says what such a file is)."""
    if not path:
        raise ConfigError(f"{what}: give a file name")
    if suffix and Path(path).suffix.lower() != suffix:
        raise ConfigError(f"{what} {path}: {kind}'s name must end in {suffix}")
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    if target.is_dir():
        raise ConfigError(f"{what} {path}: is a directory")
    if not parent.is_dir():
        raise ConfigError(f"{what} {path}: {parent} is not a directory" if parent.exists()
                          else f"{what} {path}: no such directory {parent}")
    if not os.access(parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        raise ConfigError(f"{what} {path}: not writable")
    if target.exists() and not replace:
        raise ConfigError(f"{what} {path}: exists; give another name, or --force to replace it")
    return path


def _listen_once(args: argparse.Namespace) -> str:
    """Where the world process listens: ``--listen``, or the default; with ``--zenoh-config``,
    the file says where, and a ``--listen`` beside it is an error rather than ignored."""
    if args.zenoh_config and args.listen:
        raise ConfigError(f"--listen {args.listen} and --zenoh-config: give one (the config file says where to listen)")
    if args.listen:
        _told_port(args.listen)
    return args.listen or DEFAULT_LISTEN


def _told_port(endpoint: str) -> str:
    """``endpoint`` unless its port is 0: the system would pick one, and neither the robots
    nor a monitor could be told it."""
    if endpoint_port(endpoint) == 0:
        raise ConfigError(f"--listen {endpoint}: port 0 would be a port no robot can be told; give a free port")
    return endpoint


def _picture_file(path: str, what: str = "--png") -> str:
    """``path`` if a PNG can be written there: a one-line error now, not after a whole run."""
    return _writable_file(path, what, suffix=".png", kind="a picture")


def _writable_dir(path: str) -> str:
    """``path`` as a folder to write into (made if missing); a one-line error if it cannot be."""
    if not path:
        raise ConfigError("--logs: give a folder")
    if Path(path).exists() and not Path(path).is_dir():
        raise ConfigError(f"--logs {path}: a file, not a folder")
    try:
        Path(path).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--logs {path}: {err.strerror}") from None
    if not os.access(path, os.W_OK):
        raise ConfigError(f"--logs {path}: not writable")
    return path


def _existing(path: str) -> Path:
    from collective.recording import RecordingError

    if Path(path).is_dir():
        raise RecordingError(f"{path}: a folder, not a recording")
    if not Path(path).is_file():
        raise RecordingError(f"{path}: no such recording")
    return Path(path)


def _serve_until_interrupted(what: str, stop: Stop) -> int:
    """Block until SIGINT or SIGTERM; the caller's ``with`` closes the session."""
    stop.graceful = True
    print(what, flush=True)
    stop.wait()
    return 0


def _world(args: argparse.Namespace) -> int:
    from collective.sim.service import WorldService
    from collective.transport.bodies import BodyServer
    from collective.transport.config import ZenohSettings
    from collective.transport.keys import TeamKeys
    from collective.transport.link import open_session, reserve_rx_workers
    from collective.sim.world import load_world

    world = load_world(args.world).with_targets(args.targets, args.seed)
    starts = world.with_robots(args.robots, args.seed)
    names = robot_names(len(starts))
    service = WorldService(world, starts, names, NOISE[args.noise], args.seed)
    listen = _listen_once(args)
    settings = ZenohSettings(config_file=args.zenoh_config) if args.zenoh_config else ZenohSettings(listen=[listen])
    reserve_rx_workers(len(names))  # a robot's body link dropping must not silence the others'
    with open_session(settings) as session, BodyServer(session, TeamKeys(args.team), service.handle):
        return _serve_until_interrupted(
            f"world {world.name} serving {', '.join(names)} of team {args.team} on {settings.where()}", args.signals)


def _router(args: argparse.Namespace) -> int:
    from collective.transport.config import ZenohSettings
    from collective.transport.link import open_session

    listen = [_told_port(e) for e in args.listen or ["tcp/0.0.0.0:7447"]]
    settings = ZenohSettings(mode="router", listen=listen, config_file=args.config)
    with open_session(settings) as session:
        return _serve_until_interrupted(f"zenoh router {session.zid()} on {settings.where()}", args.signals)


def _bench(args: argparse.Namespace) -> int:
    from collective.bench import bench_bytes_per_hop, bench_ring_size, bench_sim, bench_team
    from collective.sim.world import load_world

    if args.what == "team":
        from collective.teambench import run_bench

        return run_bench(args.world, args.robots, args.noise, args.seed, args.png and _picture_file(args.png))
    if args.what == "speedup":
        for name in args.world or ["office"]:
            world = load_world(name)
            figures = bench_team(world, args.robots or [1, 2, 4], args.seeds, args.noise, args.task,
                                 task_options_given(args, args.task_object), 0 if world.targets else args.targets)
            print("\n".join(figures.lines()), flush=True)
        return 0
    if args.what == "sim":
        from collective.bench import machine_line, scaling_lines, step_costs

        world = load_world(args.world).with_targets(args.targets, 1)
        small, large = load_world(args.small), load_world(args.large)  # a bad name fails now, not halfway
        options = briefed(args.task_object, world, task_options_given(args, args.task_object))
        sizes = args.robots or [1, 4, 16]
        print(machine_line(), flush=True)
        costs = step_costs([(world, n) for n in sizes], args.rounds, task=args.task, task_options=options)
        print(f"processor time per robot-step, task {args.task}, noise none, local transport, median of "
              f"{count(args.rounds, 'mission')}", flush=True)
        print("\n".join(scaling_lines(costs, "team size")), flush=True)
        maps = step_costs([(small, args.map_robots), (large, args.map_robots)],
                          args.rounds, task=args.task, task_options=options)
        print("\n".join(scaling_lines(maps, "map size")), flush=True)
        figures = bench_sim(world, sizes[0], args.seconds, task=args.task, task_options=options)
        print("\n".join(figures.lines()))
        return 0
    from collective.bench import machine_line

    busy = load_world(args.world)
    print(machine_line(), flush=True)
    print(f"token ring over Zenoh on loopback (one process per robot): idle (each boxed in), then mapping "
          f"{busy.name}", flush=True)
    for n in args.robots or [2, 4, 8, 16]:
        idle = bench_ring_size(n, args.seconds)
        print("idle    " + idle.line(), flush=True)
        mapping = bench_ring_size(n, args.seconds, world=busy)
        print("mapping " + mapping.line(), flush=True)
        print(f"        busy/idle: hop p50 x{mapping.hop_ms_p50 / max(idle.hop_ms_p50, 1e-9):.2f}, "
              f"rotation p50 x{mapping.rotation_ms_p50 / max(idle.rotation_ms_p50, 1e-9):.2f}", flush=True)
    small, large = bench_bytes_per_hop(32), bench_bytes_per_hop(256)
    print(f"bytes per hop while mapping: {small:.0f} on a 32x32 hall, {large:.0f} on a 256x256 hall "
          f"(ratio {large / max(small, 1):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
