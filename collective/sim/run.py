"""`collective sim`: run a simulated team and show what it mapped."""

from __future__ import annotations

import json
import sys
import threading
import time
from typing import Callable, Protocol, TextIO

from collective.render import MapPicture, save_png, terminal_size, to_text
from collective.sim.report import RUN_KEYS
from collective.text import count


class SimTeam(Protocol):
    """What `collective sim` needs of a team, in one process or one process per robot."""

    rotations: int

    def run(self, progress: Callable[[SimTeam], None] | None = None, every: int = 25,
            stop: threading.Event | None = None) -> str: ...

    def team_steps(self) -> int:
        """Cycles of the robot that has run the most."""
        ...

    def progress_line(self) -> str:
        """The task's few words on how far the team is."""
        ...

    def picture(self, title: str = "") -> MapPicture: ...

    def report(self, done: str, wall_s: float) -> dict[str, object]: ...


def run_sim(team: SimTeam, world_name: str, seed: int, max_steps: int, as_json: bool, png: str | None,
            out: TextIO = sys.stdout, err: TextIO = sys.stderr,
            stop: threading.Event | None = None) -> tuple[dict[str, object], bool]:
    """Run the team, showing progress on ``err`` (a live map on a terminal), then the result:
    the picture and a summary on ``out``, or, ``as_json``, on ``err``, with ``out`` holding
    only the report (``collective sim --json | jq .steps``). Returns the report and whether
    the PNG asked for was written (the disk can refuse it after the run)."""
    live = err.isatty() and not as_json
    human = err if as_json else out
    every = 1 if live else max(1, max_steps // 200)
    last = [0.0]

    def progress(t: SimTeam) -> None:
        now = time.monotonic()
        if t.rotations == 0 or now - last[0] < (0.05 if live else 1.0):
            return
        last[0] = now
        line = f"step {t.team_steps():5d}  {t.progress_line()}".rstrip()
        if live:
            # Home the cursor and overwrite in place: no clear, so no flicker.
            screen = terminal_size(err)
            drawing = to_text(t.picture(), (screen.columns, screen.lines - 2)).replace("\n", "\x1b[K\n")
            err.write(f"\x1b[H{drawing}\x1b[K\n{line}\x1b[K\n\x1b[J")
        else:
            err.write(line + "\n")
        err.flush()

    if live:
        err.write("\x1b[2J")
    start = time.perf_counter()
    done = team.run(progress, every, stop)
    result = team.report(done, time.perf_counter() - start)
    if done == "interrupted":  # then the map, summary and report of what was done so far
        line = f"interrupted at step {result['steps']} of {count(result['robots'], 'robot')} on {world_name}"
        shown = team.progress_line().strip()
        err.write(f"{line}{', ' + shown if shown else ''}\n")
    figures = ", ".join(f"{k} {_figure(v, k not in _RATIOS)}" for k, v in result.items()
                        if k not in RUN_KEYS and isinstance(v, (int, float)) and not isinstance(v, bool))
    drawing = team.picture(f"{world_name}: {result['task']}, {count(result['robots'], 'robot')}, seed {seed}")
    human.write(to_text(drawing) + "\n")
    human.write(f"{result['world']}: {count(result['robots'], 'robot')}, {result['done']} after "
                f"{count(result['steps'], 'step')}, "
                f"{figures + ', ' if figures else ''}{result['wall_s']:.2f} s\n")
    for fault in result.get("faults", []):  # type: ignore[union-attr]
        whose = "its" if not str(fault["when"]).startswith("holds=") else f"{str(fault['when'])[6:]}'s"
        human.write(f"fault: {fault['fault']} {fault['robot']} at {whose} step {fault['step']}\n")
    if rejected := result.get("rejected"):
        err.write(f"warning: {rejected['count']} entries or samples were rejected (the latest: "  # type: ignore[index]
                  f"{rejected['latest']}): a malformed sample, or an entry the task's schema refuses\n")  # type: ignore[index]
    for robot, why in result.get("faulted", {}).items():  # type: ignore[union-attr]
        err.write(f"warning: {robot} faulted and left the mission: {why}\n")
    for robot, failed in result.get("failed_cycles", {}).items():  # type: ignore[union-attr]
        if robot not in result.get("faulted", {}):  # type: ignore[operator]
            err.write(f"warning: {robot}'s task failed in {count(failed['cycles'], 'cycle')} and went on: "
                      f"{failed['latest']}\n")
    for fault in result.get("faults_not_done", []):  # type: ignore[union-attr]
        err.write(f"warning: a fault never happened: {fault}\n")
    written = save_png(drawing, png, human, err) if png else True
    if as_json:
        out.write(json.dumps(result) + "\n")
    return result, written


#: Figures that are ratios, not shares: shown as numbers even between 0 and 1 (the map
#: ``overlap`` is cells held twice over those held, and can pass 1).
_RATIOS = {"steps_x_n", "overlap"}


def _figure(v: float, share: bool = True) -> str:
    """A report figure for people: shares in [0, 1] as percentages."""
    if share and isinstance(v, float) and 0.0 <= v <= 1.0:
        return f"{v:.1%}"
    return f"{v:.3f}" if isinstance(v, float) else str(v)
