"""`collective bench team`: how mapping scales with the team, as figures (never assertions).

For each world and team size it runs the mapping task with the local transport and
reports the team's makespan, the steps x N ratio against one robot on the same world
and seed (1.00 is the ideal: N robots take 1/N of one robot's steps), ``t90``,
``travel_overlap``, ``straggler``, coverage and accuracy (README, "collective bench").

Worlds are bundled names, `.world` / MovingAI `.map` paths, or generated ones written
``rooms:SIDE:ROOM:SEED``, ``maze:SIDE:CORRIDOR:SEED`` or ``scatter:SIDE:PERCENT:SEED``
(see :mod:`collective.sim.generate`).
"""

from __future__ import annotations

import importlib.util
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from collective.render import PLOT_INSTALL
from collective.sim.report import steps_x_n
from collective.sim.team import LocalTeam, SimOptions
from collective.sim.world import BUNDLED, World, WorldError, load_world
from collective.text import count

SIZES = (1, 2, 4, 8, 16)
#: Generated maps of the default set: three 64x64 room maps (like MovingAI's
#: room-64-64-8), two random floors and a maze with three-cell corridors.
GENERATED = ("rooms:64:7:1", "rooms:64:7:2", "rooms:64:7:3", "scatter:48:10:1", "scatter:64:15:2", "maze:64:3:1")
def bench_world(spec: str) -> World:
    """A bundled world, a world file, or a generated map spec (``rooms:64:7:1``)."""
    return load_world(spec)


def default_worlds(movingai: Path | None = None) -> list[str]:
    """The bundled worlds, every MovingAI map in ``movingai`` (or ``$COLLECTIVE_MOVINGAI``,
    or ``../shared/worlds/movingai``), and :data:`GENERATED`."""
    where = movingai or Path(os.environ.get("COLLECTIVE_MOVINGAI", "../shared/worlds/movingai"))
    maps = sorted(str(p) for p in where.glob("*.map")) if where.is_dir() else []
    return [*BUNDLED, *maps, *GENERATED]


@dataclass
class TeamRun:
    """One run of ``bench team``."""

    world: str
    robots: int
    seed: int
    steps: int
    ratio: float
    t90: int | None
    travel_overlap: float
    straggler: float
    coverage: float
    accuracy: float
    done: str
    wall_s: float


def run_team(world: World, robots: int, seed: int = 1, noise: str = "none", max_steps: int = 20000) -> dict:
    """The report of one local run."""
    team = LocalTeam.build(SimOptions(world, robots, seed, noise, max_steps=max_steps))
    t0 = time.perf_counter()
    done = team.run()
    return team.report(done, time.perf_counter() - t0)


def bench_team(worlds: Sequence[World], sizes: Sequence[int] = SIZES, seeds: Sequence[int] = (1,),
               noise: str = "none", on_run: Callable[[TeamRun], None] | None = None,
               on_skip: Callable[[str, int], None] | None = None) -> list[TeamRun]:
    """Every world (loaded with :func:`bench_world`) at every size and seed, each against
    a one-robot run of the same world and seed (the seed places the robots, so it is a
    different mission).

    A size the world has no room to place is left out, with every larger one (``on_skip``
    is told the world and the size).
    """
    runs: list[TeamRun] = []
    for seed in seeds:
        for world in worlds:
            runs += _bench_world(world, sizes, seed, noise, on_run, on_skip)
    return runs


def _bench_world(world: World, sizes: Sequence[int], seed: int, noise: str,
                 on_run: Callable[[TeamRun], None] | None,
                 on_skip: Callable[[str, int], None] | None) -> list[TeamRun]:
    """One world at every size, with one seed."""
    runs: list[TeamRun] = []
    solo: int | None = None
    for n in sorted(set(sizes) | {1}):
        try:
            r = run_team(world, n, seed, noise)
        except WorldError:
            if on_skip is not None:
                on_skip(world.name, n)
            break  # no room along the outer wall for this many robots, nor for more
        if n == 1:
            solo = int(r["steps"])
        if n not in sizes:
            continue
        run = TeamRun(world.name, n, seed, int(r["steps"]), steps_x_n(int(r["steps"]), n, solo or 1), r["t90"],
                      r["travel_overlap"], r["straggler"], r["coverage"], r["accuracy"], str(r["done"]),
                      r["wall_s"])
        runs.append(run)
        if on_run is not None:
            on_run(run)
    return runs


HEADER = (f"{'world':24s} {'N':>3s} {'seed':>4s} {'steps':>6s} {'steps*N':>8s} {'t90':>6s} {'travel':>7s} "
          f"{'strag':>6s} {'cover':>6s} {'accur':>6s} {'done':>9s} {'wall s':>7s}")


def row(run: TeamRun) -> str:
    """One table row."""
    t90 = "-" if run.t90 is None else str(run.t90)
    return (f"{run.world[:24]:24s} {run.robots:3d} {run.seed:4d} {run.steps:6d} {run.ratio:8.2f} {t90:>6s} "
            f"{run.travel_overlap:7.3f} {run.straggler:6.3f} {run.coverage:6.3f} {run.accuracy:6.3f} "
            f"{run.done:>9s} {run.wall_s:7.2f}")


def summary(runs: Sequence[TeamRun]) -> list[str]:
    """Per team size, the mean of each figure over the worlds (and seeds); with several
    seeds, also the lowest and highest of the per-seed means of steps x N, since one
    seed's mean can sit well inside or outside the spread of the others."""
    lines = []
    for n in sorted({r.robots for r in runs}):
        at = [r for r in runs if r.robots == n]
        seeds = sorted({r.seed for r in at})
        worlds = len({r.world for r in at})
        over = count(worlds, "world") + ("" if len(seeds) == 1 else f" x {count(len(seeds), 'seed')}")
        line = (f"mean over {over}, {count(n, 'robot'):>9s}: steps*N {statistics.mean(r.ratio for r in at):.3f} "
                f"(worst {max(r.ratio for r in at):.2f}), travel overlap "
                f"{statistics.mean(r.travel_overlap for r in at):.3f}, straggler "
                f"{statistics.mean(r.straggler for r in at):.3f}, coverage {min(r.coverage for r in at):.3f} "
                f"min, accuracy {min(r.accuracy for r in at):.3f} min")
        if len(seeds) > 1:
            per_seed = [statistics.mean(r.ratio for r in at if r.seed == s) for s in seeds]
            line += f"; per seed steps*N {min(per_seed):.3f} to {max(per_seed):.3f}"
        lines.append(line)
    return lines


def plot(runs: Sequence[TeamRun], out: Path) -> Path:
    """A PNG of the steps x N ratio against team size: each world (its mean over the
    seeds), the mean of them all, and the ideal."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no display needed
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    sizes = sorted({r.robots for r in runs})
    for world in dict.fromkeys(r.world for r in runs):
        pts = [(n, statistics.mean(r.ratio for r in runs if r.world == world and r.robots == n))
               for n in sizes if any(r.world == world and r.robots == n for r in runs)]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker=".", linewidth=0.8, alpha=0.6, label=world)
    means = [statistics.mean(r.ratio for r in runs if r.robots == n) for n in sizes]
    ax.plot(sizes, means, color="black", linewidth=2.2, marker="o", label="mean")
    ax.axhline(1.0, color="grey", linestyle="--", linewidth=1, label="ideal (1/N of one robot)")
    ax.set_xscale("log", base=2)
    ax.set_xticks(sizes, [str(n) for n in sizes])
    ax.set_xlabel("robots")
    ax.set_ylabel("team steps x N / one robot's steps")
    ax.set_title("mapping: how the team scales")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def run_bench(worlds: list[str] | None, sizes: list[int] | None, noise: str, seeds: list[int] | None,
              png: str | None) -> int:
    """``collective bench team``: the table as runs finish, the means, and the plot if asked."""
    import sys

    if png is not None:
        _check_writable(Path(png))
        if importlib.util.find_spec("matplotlib") is None:  # before the runs, not after them
            print(f"collective: error: the plot needs matplotlib ({PLOT_INSTALL})", file=sys.stderr)
            return 2
    loaded = [bench_world(spec) for spec in worlds or default_worlds()]  # a bad world: its error, no table

    def skipped(world: str, n: int) -> None:
        print(f"{world}: no room along its outer wall for {count(n, 'robot')}; left out, with larger teams",
              file=sys.stderr, flush=True)

    print(HEADER, flush=True)
    runs = bench_team(loaded, sorted(set(sizes or SIZES)), list(dict.fromkeys(seeds or [1])), noise,
                      on_run=lambda r: print(row(r), flush=True), on_skip=skipped)
    if not runs:
        print("collective: error: no world had room for any team size asked for: nothing to measure",
              file=sys.stderr)
        return 2
    print("\n".join(summary(runs)))
    if png is not None:
        print(f"plot written to {plot(runs, Path(png))}")
    return 0


def _check_writable(path: Path) -> None:
    """Fail before the runs, not after them, when the plot cannot be written."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise WorldError(str(path), None, "cannot write the plot there (no such folder, or not writable)")
