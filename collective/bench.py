"""`collective bench`: figures, never assertions.

``sim``: what one robot-step costs (whole cycles: sensing, map building, arbitration,
behaviors, actuation, publishing and the merge into teammates' boards) in teams of
several sizes and on a small and a large map, as ratios measured in the same run, and
the median time of one control cycle with the body's sensing taken out.

``team``: how much sooner bigger teams finish a task: the steps until done per team
size, over seeds, against the smallest team (deterministic step counts, so the figures
are the same on any machine).

``ring``: the token ring of robot processes on loopback, idle and while the robots map,
with the ratio busy/idle, and how long the ring takes to turn again after a robot is
killed or hung.

Absolute figures vary from machine to machine by several times; ratios measured in one
run on one machine are what to compare. Every report starts with the machine's
processor count and a reference timing (``python3 -m timeit -n 20 "sum(range(10**6))"``).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

from typing import Any

from collective.arbiter import Cycle
from collective.sim import robot_names
from collective.sim.team import LocalTeam, SimOptions
from collective.sim.world import World
from collective.text import count


@dataclass
class TimedManager:
    """Wraps a manager and appends how long each of its runs took to ``seconds``."""

    inner: object
    seconds: list[float]

    @property
    def name(self) -> str:
        return self.inner.name  # type: ignore[attr-defined]

    def run(self, board: Any) -> None:
        t0 = time.perf_counter()
        self.inner.run(board)  # type: ignore[attr-defined]
        self.seconds.append(time.perf_counter() - t0)


@dataclass
class SimFigures:
    """What ``bench sim`` measured."""

    world: str
    task: str
    robots: int
    runs: int
    robot_cycles: int
    cycles_per_second: float
    control_cycle_us_median: float
    control_cycle_us_p90: float

    def lines(self) -> list[str]:
        return [f"world {self.world}, task {self.task}, {count(self.robots, 'robot')}, noise none, {self.runs} runs",
                f"simulator: {self.cycles_per_second:,.0f} robot-cycles/s ({self.robot_cycles} cycles)",
                f"control cycle (board + arbitration + behaviors, sensing excluded): "
                f"median {self.control_cycle_us_median:.1f} us, p90 {self.control_cycle_us_p90:.1f} us"]


def bench_sim(world: World, robots: int = 2, seconds: float = 3.0, seed: int = 1, task: str = "mapping",
              task_options: dict[str, object] | None = None) -> SimFigures:
    """Run whole simulated missions for about ``seconds``, then time the control cycle apart."""
    options = SimOptions(world, robots, seed, "none", max_steps=20000, task=task, task_options=dict(task_options or {}))
    cycles, runs, elapsed = 0, 0, 0.0
    while elapsed < seconds or runs == 0:
        team = LocalTeam.build(options)
        t0 = time.perf_counter()
        team.run()
        elapsed += time.perf_counter() - t0
        cycles += sum(r.steps for r in team.robots)
        runs += 1
    # A separate, instrumented run: each cycle's time minus its sensing. Every robot's
    # sensor manager (``sensors``) appends to one list, in the same order the team times cycles.
    team = LocalTeam.build(options)
    sensing: list[float] = []
    for robot in team.robots:
        c = robot.cycle
        robot.cycle = Cycle([TimedManager(s, sensing) if s.name == "sensors" else s for s in c.sensors],
                            c.behaviors, c.actuators, c.arbiter)
    team.cycle_seconds = []
    team.run()
    control = sorted(t - s for t, s in zip(team.cycle_seconds, sensing))
    return SimFigures(world.name, team.task.name, robots, runs, cycles, cycles / elapsed,
                      1e6 * statistics.median(control), 1e6 * control[int(0.9 * (len(control) - 1))])


def machine_line() -> str:
    """The processor count and a reference timing, to put beside absolute figures."""
    import os
    import timeit

    best = min(timeit.repeat("sum(range(10**6))", number=20, repeat=5)) / 20
    return f"machine: {os.cpu_count()} processors; sum(range(10**6)) takes {1000 * best:.1f} ms"


@dataclass
class StepCost:
    """The cost of one robot-step on one map with one team size (the median over rounds)."""

    world: str
    robots: int
    us_per_robot_step: float
    robot_steps: int
    rounds: int


def step_costs(cases: list[tuple[World, int]], rounds: int = 3, seed: int = 1, task: str = "mapping",
               task_options: dict[str, object] | None = None) -> list[StepCost]:
    """Per case (a world and a team size), the processor time of one robot-step over whole
    missions (noise none), the median of ``rounds`` rounds; the cases take turns within a
    round, so a machine that slows down for a while slows them all alike."""
    seen: list[list[float]] = [[] for _ in cases]
    steps = [0] * len(cases)
    for _ in range(max(rounds, 1)):
        for i, (world, robots) in enumerate(cases):
            options = SimOptions(world, robots, seed, "none", max_steps=20000, task=task,
                                 task_options=dict(task_options or {}))
            team = LocalTeam.build(options)
            t0 = time.process_time()
            team.run()
            spent = time.process_time() - t0
            n = sum(r.steps for r in team.robots)
            seen[i].append(spent / max(n, 1))
            steps[i] = n
    return [StepCost(w.name, r, 1e6 * statistics.median(v), n, len(v)) for (w, r), v, n in zip(cases, seen, steps)]


def scaling_lines(costs: list[StepCost], label: str) -> list[str]:
    """A heading, then each cost with its ratio to the first."""
    base = costs[0].us_per_robot_step
    return [f"{label}:"] + [
        f"  {c.world:>16s}, {c.robots:2d} robot{'s' if c.robots > 1 else ' '}: {c.us_per_robot_step:7,.0f} us per "
        f"robot-step  x{c.us_per_robot_step / base:.2f}  ({c.robot_steps} robot-steps a mission)" for c in costs]


@dataclass
class TeamFigures:
    """What ``bench team`` measured on one world: steps until done, per team size and seed."""

    world: str
    task: str
    noise: str
    steps: dict[int, list[int]]
    #: How each run ended, per team size (a run that gave up makes its figure a floor).
    done: dict[int, list[str]]

    def ratios(self, robots: int) -> tuple[float, float]:
        """(mean steps over mean steps of the smallest team, mean of the per-seed ratios)."""
        base = self.steps[min(self.steps)]
        mine = self.steps[robots]
        return sum(mine) / sum(base), statistics.mean(a / b for a, b in zip(mine, base))

    def lines(self) -> list[str]:
        smallest = min(self.steps)
        out = [f"world {self.world}, task {self.task}, noise {self.noise}, seeds 1..{len(self.steps[smallest])}"]
        for robots, steps in sorted(self.steps.items()):
            of_means, mean_of = self.ratios(robots)
            ended = ", ".join(sorted(set(self.done[robots])))
            out.append(f"  {count(robots, 'robot')}: steps {steps} (mean {statistics.mean(steps):.1f}, ended {ended}); "
                       f"against {smallest}: ratio of means {of_means:.3f}, mean of ratios {mean_of:.3f}")
        return out


def bench_team(world: World, sizes: list[int], seeds: int = 5, noise: str = "realistic", task: str = "mapping",
               task_options: dict[str, object] | None = None, targets: int = 0,
               max_steps: int = 20000) -> TeamFigures:
    """Every team size on ``world`` for seeds 1..``seeds`` (each seed placing its own
    ``targets``, the same for every size), in one process."""
    from collective.tasks import briefed, load_task

    steps: dict[int, list[int]] = {n: [] for n in sizes}
    done: dict[int, list[str]] = {n: [] for n in sizes}
    for seed in range(1, seeds + 1):
        placed = world.with_targets(targets, seed)
        values = briefed(load_task(task), placed, dict(task_options or {}))
        for n in sizes:
            team = LocalTeam.build(SimOptions(placed, n, seed, noise, max_steps=max_steps, task=task,
                                              task_options=values))
            done[n].append(team.run())
            steps[n].append(team.team_steps())
    return TeamFigures(world.name, task, noise, steps, done)


# -- the ring --------------------------------------------------------------------------------
def pockets_world(robots: int) -> World:
    """Every robot boxed in a cell of its own: they finish mapping at once and the ring
    then turns with nothing else running, so its own latency is what gets measured."""
    import numpy as np

    from collective.heading import Heading

    blocked = np.ones((3, 2 * robots + 1), dtype=bool)
    blocked[1, 1::2] = False
    starts = [(2 * i + 1, 1, Heading.NORTH) for i in range(robots)]
    return World(f"pockets-{robots}", blocked, starts)


def open_world(side: int, seed: int = 1) -> World:
    """A square hall of ``side`` cells with a few boxes: its map keeps growing as robots map."""
    import random

    import numpy as np

    from collective.heading import Heading

    rng = random.Random(seed)
    blocked = np.zeros((side, side), dtype=bool)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    for _ in range(side * side // 60):
        x, y = rng.randrange(3, side - 3), rng.randrange(3, side - 3)
        blocked[y, x] = True
    starts = [(side // 2, side - 2, Heading.WEST), (side // 2 + 1, side - 2, Heading.EAST)]
    return World(f"open-{side}", blocked, starts)


@dataclass
class RingFigures:
    """What ``bench ring`` measured for one team size, idle or while mapping."""

    robots: int
    hops: int
    hop_ms_p50: float
    hop_ms_p99: float
    rotation_ms_p50: float
    kill_to_rotation_ms: float
    hang_to_rotation_ms: float
    rss_mb_max: float
    #: The world the robots mapped while measured (``""``: idle, each boxed in).
    mapping: str = ""
    #: Robot cycles per second and robot over the measured window.
    cycles_per_s: float = 0.0

    def line(self) -> str:
        def ms(v: float) -> str:
            return "n/a (one robot left: no ring)" if v != v else f"{v:.0f} ms"  # NaN: not measurable
        busy = f", {self.cycles_per_s:.0f} cycles/s each" if self.mapping else ""
        return (f"{self.robots:3d} robots: hop p50 {self.hop_ms_p50:.2f} ms, p99 {self.hop_ms_p99:.2f} ms "
                f"({self.hops} hops); rotation p50 {self.rotation_ms_p50:.1f} ms; SIGKILL -> rotating again "
                f"{ms(self.kill_to_rotation_ms)}; SIGSTOP -> {ms(self.hang_to_rotation_ms)}; "
                f"robot RSS <= {self.rss_mb_max:.0f} MB{busy}")


def _rotation_after(team: object, since: float, survivors: list[str], limit: float = 10.0) -> float:
    """Milliseconds from ``since`` until the token has gone past the lost robot's place:
    ``survivors`` are in ring order, the lost robot between the last and the first, so
    that is the first survivor taking the token after the last has taken it after
    ``since``. (Every survivor having held it once is not enough: a robot lost just
    after its turn leaves the others a whole turn before the ring needs it.)"""
    deadline = time.monotonic() + limit
    taken = team.ring.taken_at  # type: ignore[attr-defined]
    while time.monotonic() < deadline:
        before = next((t for t in taken.get(survivors[-1], []) if t > since), None)
        after = None if before is None else next((t for t in taken.get(survivors[0], []) if t > before), None)
        if after is not None:
            return 1000 * (after - since)
        time.sleep(0.01)
    return float("inf")


def bench_ring_size(robots: int, seconds: float = 2.0, idle_hold: float = 0.0,
                    world: World | None = None) -> RingFigures:
    """A team of ``robots`` processes: hop latency, rotation time, fault recovery, RSS.

    Idle (``world`` ``None``), every robot is boxed in a cell of its own and finishes at
    once; with ``world`` they map it while measured, and the window ends early when the
    first robot is done. With ``idle_hold`` 0 holders pass the token on at once, as a
    team with changes to publish does, so the rotation is the ring's own; the default
    hold paces idle teams.
    """
    import threading

    from collective.sim.zenoh_team import ZenohTeam, free_endpoint

    team = ZenohTeam(SimOptions(world or pockets_world(robots), robots, 1, "none", max_steps=10 ** 6),
                     free_endpoint(), idle_hold=idle_hold)
    hold = threading.Event()
    runner = threading.Thread(target=team.run, kwargs={"hold": hold}, daemon=True)
    runner.start()
    try:
        team.started.wait(60)
        deadline = time.monotonic() + 60  # every robot up and taking turns
        while time.monotonic() < deadline and len(team.ring.taken_at) < robots:
            time.sleep(0.05)
        team.ring.hops.clear()
        cycles = dict(team.world.cycles)
        t0 = time.monotonic()
        end = t0 + seconds
        while time.monotonic() < end and not (world is not None and _anyone_done(team)):
            time.sleep(0.02)
        t1 = time.monotonic()
        hops = list(team.ring.hops)
        done_cycles = sum(team.world.cycles[r] - cycles[r] for r in cycles)
        window = [t for t in team.ring.taken_at.get("r1", []) if t0 <= t <= t1]
        rotations = [b - a for a, b in zip(window, window[1:])]
        rss = max(team.rss_mb().values(), default=0.0)
        # A ring needs two survivors to be seen turning: kill the last robot, then hang the
        # one before it, while two or more are left.
        kill_ms = hang_ms = float("nan")
        survivors = robot_names(robots - 1)
        if len(survivors) >= 2:
            killed_at = team.inject_now("kill", f"r{robots}")
            kill_ms = _rotation_after(team, killed_at, survivors)
        if len(survivors) >= 3:
            stopped_at = team.inject_now("stop", survivors[-1])
            hang_ms = _rotation_after(team, stopped_at, survivors[:-1])
    finally:
        hold.set()
        runner.join(timeout=60)
    ordered = sorted(hops) or [0.0]
    rot = sorted(rotations) or [0.0]
    return RingFigures(robots, len(hops), 1000 * ordered[len(ordered) // 2],
                       1000 * ordered[min(len(ordered) - 1, int(len(ordered) * 0.99))],
                       1000 * rot[len(rot) // 2], kill_ms, hang_ms, rss, world.name if world else "",
                       done_cycles / robots / max(t1 - t0, 1e-9))


def _anyone_done(team: Any) -> bool:
    with team._lock:
        return any(v.done is not None for v in team.watcher.robots.values())


def bench_bytes_per_hop(side: int, cycles: int = 200) -> float:
    """Average payload bytes (entries and token) per hop while two robots map an open hall."""
    from collective.sim.zenoh_team import ZenohTeam, free_endpoint

    team = ZenohTeam(SimOptions(open_world(side), 2, 1, "none", max_steps=cycles), free_endpoint())
    team.run()
    hops = sum(team.ring.taken.values())
    return team.bytes_seen / max(hops, 1)
