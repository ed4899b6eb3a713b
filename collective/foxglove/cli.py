"""The ``collective export``, ``collective foxglove`` and ``collective plot`` commands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable


def register(sub: argparse._SubParsersAction, connection: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add the commands; ``connection`` adds ``--connect``/``--zenoh-config`` as watch has them."""
    from collective.cli import _positive, team_name

    export = sub.add_parser("export", help="convert a recording to MCAP (Foxglove, rosbag2's format)",
                            description="Write a .rec recording as MCAP: every sample, the team map as "
                                        "foxglove.Grid, the robots as a scene, and plottable state.")
    export.add_argument("source", metavar="RUN.rec")
    export.add_argument("out", metavar="RUN.mcap", help="the MCAP file to write (its name ends in .mcap)")
    export.add_argument("--force", action="store_true", help="replace RUN.mcap if it exists (else that is an error)")
    export.set_defaults(func=_export)

    bridge = sub.add_parser("foxglove", help="serve a live team to the Foxglove app (WebSocket)",
                            description="Watch a team read-only, as watch does, and serve the channels a "
                                        "recording holds over Foxglove's WebSocket protocol.")
    bridge.add_argument("--team", default="sim", type=team_name, help="the team to bridge (default: sim)")
    bridge.add_argument("--host", default="127.0.0.1",
                        help="where the WebSocket server listens (default 127.0.0.1; 0.0.0.0 for a LAN)")
    bridge.add_argument("--port", type=int, default=8765, help="its port (default 8765; 0: any free one)")
    bridge.add_argument("--seconds", type=_positive, help="stop after this long (default: until Ctrl-C)")
    connection(bridge)
    bridge.set_defaults(func=_bridge)

    plot = sub.add_parser("plot", help="a run's timeline as a PNG: coverage, token, attention",
                          description="Draw coverage over time per robot and team, the token holder's "
                                      "swimlane and one robot's attention ratings (needs the plot extra).")
    plot.add_argument("file", metavar="RUN.mcap", help="an MCAP recording (or a .rec one)")
    plot.add_argument("--png", metavar="OUT", help="where to write it (default: FILE with .png)")
    plot.add_argument("--robot", help="whose attention ratings to draw (default: the first)")
    plot.set_defaults(func=_plot)


def _export(args: argparse.Namespace) -> int:
    from collective.cli import _existing, _writable_file
    from collective.foxglove.mcap_file import export
    from collective.transport.config import ConfigError

    source = _existing(args.source)
    if Path(args.out).exists() and Path(args.out).samefile(source):
        raise ConfigError(f"output {args.out}: is the recording being exported")
    count = export(source, Path(_writable_file(args.out, "output", args.force, ".mcap", "an MCAP file")))
    print(f"{count} samples of {args.source} written to {args.out}")
    return 0


def _bridge(args: argparse.Namespace) -> int:
    from collective.cli import _graceful
    from collective.foxglove.bridge import serve
    from collective.monitor import settings_for

    if not 0 <= args.port <= 65535:
        print(f"collective: error: --port {args.port} is not a port", file=sys.stderr)
        return 2
    return serve(args.team, settings_for(args.connect, args.zenoh_config), args.host, args.port, _graceful(args),
                 args.seconds, task=args.task_object)


def _plot(args: argparse.Namespace) -> int:
    from collective.cli import _existing, _picture_file
    from collective.foxglove.plot import PlotError, draw, timeline

    path = _existing(args.file)
    png = Path(_picture_file(str(path.with_suffix(".png")) if args.png is None else args.png))
    try:
        print(draw(timeline(path), png, args.robot, path.name))
    except PlotError as err:
        print(f"collective: error: {err}", file=sys.stderr)
        return 2
    return 0
