"""Scoring a team's map against ground truth, the run report, and its picture.

Everything here works on per-robot map layers (each robot's own observations), so a
team in one process and a team of processes over Zenoh are scored the same way.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from collective.grid import EMPTY, FULL, UNKNOWN, OccupancyGrid
from collective.heading import Heading
from collective.render import MapPicture
from collective.sim.world import World
from collective.task import Drawing
from collective.teammap import compose

Pose = tuple[int, int, Heading]


def window(grid: OccupancyGrid, world: World) -> np.ndarray:
    """A grid over the world's extent plus its one-cell border (so index = cell + 1)."""
    return grid.window(-1, -1, world.width + 2, world.height + 2)


def _padded(world: World, reachable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    blocked = np.ones((world.height + 2, world.width + 2), dtype=bool)
    blocked[1:-1, 1:-1] = world.blocked
    reach = np.zeros_like(blocked)
    reach[1:-1, 1:-1] = reachable
    return blocked, reach


def score(world: World, reachable: np.ndarray, team: np.ndarray) -> tuple[float, float]:
    """(coverage, accuracy) of a composed map over the world window."""
    blocked, reach = _padded(world, reachable)
    known = team != UNKNOWN
    coverage = float((known & reach).sum() / max(reach.sum(), 1))
    correct = ((team == FULL) & blocked) | ((team == EMPTY) & ~blocked)
    accuracy = float(correct.sum() / max(known.sum(), 1))
    return coverage, accuracy


def coverage_of(world: World, starts: list[Pose], layers: Sequence[OccupancyGrid]) -> float:
    """The fraction of reachable cells the layers know between them."""
    if not layers:
        return 0.0
    return score(world, world.reachable(starts), compose([window(g, world) for g in layers]))[0]


def percentiles_ms(seconds: list[float]) -> tuple[float, float]:
    """(p50, p99) in milliseconds; zeros when nothing was measured."""
    if not seconds:
        return 0.0, 0.0
    ordered = sorted(seconds)
    return (round(1000 * ordered[len(ordered) // 2], 4),
            round(1000 * ordered[min(len(ordered) - 1, int(len(ordered) * 0.99))], 4))


def map_figures(world: World, starts: list[Pose], layers: Sequence[OccupancyGrid]) -> dict[str, float]:
    """Coverage, accuracy and overlap of the robots' own map layers (team order)."""
    reachable = world.reachable(starts)
    own = [window(g, world) for g in layers]
    composed = compose(own)
    coverage, accuracy = score(world, reachable, composed)
    _, reach = _padded(world, reachable)
    team_known = max(int(((composed != UNKNOWN) & reach).sum()), 1)
    overlap = sum(int(((g != UNKNOWN) & reach).sum()) for g in own) / team_known - 1.0
    return {"coverage": round(coverage, 4), "accuracy": round(accuracy, 4), "overlap": round(overlap, 4)}


def build_report(world: World, seed: int, starts: list[Pose], robot_steps: list[int], done: str,
                 rotations: int, hops: list[float], wall_s: float, task: str,
                 figures: dict[str, object]) -> dict[str, object]:
    """The run report: what every run has, then the task's own figures."""
    p50, p99 = percentiles_ms(hops)
    return {
        "world": world.name,
        "task": task,
        "robots": len(starts),
        "seed": seed,
        "done": done,
        "steps": max(robot_steps, default=0),
        "robot_steps": list(robot_steps),
        **figures,
        "ring": {"rotations": rotations, "hop_ms_p50": p50, "hop_ms_p99": p99},
        "wall_s": round(wall_s, 3),
    }


def picture(world: World, drawing: Drawing, poses: dict[str, Pose],
            paths: dict[str, list[tuple[int, int]]], title: str = "") -> MapPicture:
    """A task's drawing over the world (with its one-cell border), robots and tracks on it.

    Cells the task does not draw show the world's walls, so a task that draws only marks
    still shows where it happens.
    """
    h, w = world.height + 2, world.width + 2
    if drawing.cells is None:
        cells = np.full((h, w), EMPTY, dtype=np.int8)
        cells[1:-1, 1:-1][world.blocked] = FULL
        cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = FULL
    else:
        cells = drawing.window(-1, -1, w, h)  # the world and its border: index = cell + 1
    shifted = {r: (x + 1, y + 1, hd) for r, (x, y, hd) in poses.items()}
    tracks = {r: [(x + 1, y + 1) for x, y in path] for r, path in paths.items()}
    marks = {label: [(x + 1, y + 1) for x, y in at] for label, at in drawing.marks.items()}
    return MapPicture(cells, shifted, tracks, title, marks)
