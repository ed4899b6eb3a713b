"""``collective plot``: a run's timeline as a PNG, for people without Foxglove.

Three panels over time: coverage (cells known) per robot and for the team, the token
holder's swimlane, and one robot's attention ratings with its winner shaded. They are
drawn from a recording's derived channels (an MCAP file), or derived on the spot from
a ``.rec`` file, with matplotlib (the ``plot`` extra).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from collective.foxglove.channels import ATTENTION, ROBOT_STATE, SAMPLE, TEAM_STATE, TeamChannels
from collective.foxglove.mcap_file import MAGIC, read_logged
from collective.recording import read as read_rec
from collective.render import PLOT_INSTALL, ROBOT_COLOURS
from collective.text import count

Series = list[tuple[float, Any]]


class PlotError(ValueError):
    """Nothing to plot, or no plotting library."""


@dataclass
class Timeline:
    """What the panels show, as (seconds, value) steps."""

    team: str
    end: float = 0.0
    team_cells: Series = field(default_factory=list)
    holders: Series = field(default_factory=list)
    cells: dict[str, Series] = field(default_factory=dict)
    winners: dict[str, Series] = field(default_factory=dict)
    ratings: dict[str, Series] = field(default_factory=dict)

    def robots(self) -> list[str]:
        return sorted(self.cells.keys() | self.ratings.keys())


def _derived(path: Path) -> tuple[str, Iterator[tuple[float, str, str, dict[str, Any]]]]:
    """The team and its (t, topic, schema, message) derived JSON messages."""
    with open(path, "rb") as f:
        mcap = f.read(len(MAGIC)) == MAGIC
    if mcap:
        header, logged = read_logged(path)
        wanted = {TEAM_STATE, ROBOT_STATE, ATTENTION}
        return header.team, ((m.t, m.topic, m.schema, json.loads(m.data)) for m in logged if m.schema in wanted)
    header, records = read_rec(path)
    channels = TeamChannels(header.team, header.started)

    def derive() -> Iterator[tuple[float, str, str, dict[str, Any]]]:
        t = 0.0
        for r in records:
            t = r.t
            for out in channels.take(r.t, r.kind, r.key, r.payload):
                if isinstance(out.message, dict) and out.schema != SAMPLE:
                    yield t, out.topic, out.schema or "", out.message
        for out in channels.flush(t):
            if isinstance(out.message, dict):
                yield t, out.topic, out.schema or "", out.message
    return header.team, derive()


def timeline(path: Path) -> Timeline:
    """The timeline of a recording (MCAP or ``.rec``)."""
    team, messages = _derived(path)
    line = Timeline(team)
    for t, topic, schema, m in messages:
        line.end = max(line.end, t)
        robot = topic.split("/")[1]
        if schema == TEAM_STATE:
            if not line.team_cells or line.team_cells[-1][1] != m.get("cells"):
                line.team_cells.append((t, m.get("cells", 0)))
            if not line.holders or line.holders[-1][1] != m.get("holder"):
                line.holders.append((t, m.get("holder", "")))
        elif schema == ROBOT_STATE:
            line.cells.setdefault(robot, []).append((t, m.get("cells", 0)))
            line.winners.setdefault(robot, []).append((t, m.get("winner", "")))
        elif schema == ATTENTION:
            line.ratings.setdefault(robot, []).append((t, m))
    if not line.team_cells and not line.ratings:
        raise PlotError(f"{path}: no team state in it to plot")
    return line


def _spans(series: Series, end: float) -> Iterator[tuple[Any, float, float]]:
    """(value, start, length) of each stretch a stepped series holds a value."""
    for (t, value), (t_next, _) in zip(series, series[1:] + [(end, None)]):
        if t_next > t:
            yield value, t, t_next - t


def _steps(series: Series, end: float) -> tuple[list[float], list[Any]]:
    ts, vs = [t for t, _ in series], [v for _, v in series]
    return ts + [end], vs + vs[-1:]


def draw(line: Timeline, png: Path, robot: str | None = None, source: str = "") -> str:
    """Write the three panels to ``png`` (titled with ``source``); returns a line saying what they hold."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotError(f"collective plot needs matplotlib: {PLOT_INSTALL}") from None
    robots = line.robots()
    robot = robot or next(iter(sorted(line.ratings)), None)
    if robot is not None and robot not in robots:
        raise PlotError(f"no robot {robot!r} in this recording (it has {', '.join(robots) or 'none'})")
    colour = {r: tuple(c / 255 for c in ROBOT_COLOURS[i % len(ROBOT_COLOURS)]) for i, r in enumerate(robots)}
    fig = Figure(figsize=(11, 9), layout="constrained")
    cover, token, attention = fig.subplots(3, 1, sharex=True, height_ratios=[3, 1.4, 3])
    fig.suptitle(f"{source + ': ' if source else ''}team {line.team}, {count(len(robots), 'robot')}, {line.end:.1f} s")

    if line.team_cells:
        cover.step(*_steps(line.team_cells, line.end), where="post", color="black", linewidth=2, label="team")
    for r in robots:
        if line.cells.get(r):
            cover.step(*_steps(line.cells[r], line.end), where="post", color=colour[r], label=r)
    cover.set_title("Coverage: cells known (each robot's own layer, and the team's composed map)")
    cover.set_ylabel("cells")
    cover.legend(loc="upper left")
    cover.grid(alpha=0.3)

    turns = 0
    for i, r in enumerate(robots):
        spans = [(t, d) for holder, t, d in _spans(line.holders, line.end) if holder == r]
        turns += len(spans)
        token.broken_barh(spans, (i - 0.4, 0.8), facecolors=colour[r])
    token.set_yticks(range(len(robots)), robots)
    token.set_ylim(-0.6, len(robots) - 0.4)
    token.set_title(f"Token holder ({turns} turns)")
    token.grid(axis="x", alpha=0.3)

    behaviors: list[str] = []
    if robot is not None:
        ratings = line.ratings.get(robot, [])
        behaviors = sorted({b for _, m in ratings for b in m})
        palette = [f"C{i}" for i in range(10)]
        for i, b in enumerate(behaviors):
            series = [(t, m[b]) for t, m in ratings if b in m]
            attention.step(*_steps(series, line.end), where="post", color=palette[i % 10], label=b)
        for winner, t, d in _spans(line.winners.get(robot, []), line.end):
            if winner in behaviors:
                attention.axvspan(t, t + d, color=palette[behaviors.index(winner) % 10], alpha=0.15, linewidth=0)
        attention.legend(loc="upper left", title="behavior")
    attention.set_title(f"Attention ratings of {robot or '-'} (shaded: the winning behavior)")
    attention.set_ylabel("rating")
    attention.set_xlabel("seconds since the recording began")
    attention.grid(alpha=0.3)
    fig.savefig(png, dpi=100)
    points = len(line.team_cells) + sum(len(s) for s in line.cells.values())
    return (f"timeline written to {png}: coverage of the team and {count(len(line.cells), 'robot')} ({points} points), "
            f"{turns} token turns, attention of {robot or '-'} ({len(behaviors)} behaviors)")
