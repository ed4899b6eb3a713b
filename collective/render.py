"""Map pictures: text for terminals and PNG (with a legend and robot tracks) for people.

Both take a plain int8 array (``UNKNOWN``/``EMPTY``/``FULL``, row 0 north) plus robot
poses and tracks in the array's own coordinates, so a live team, a recording and a
simulation all draw the same way.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from collective.grid import EMPTY, FULL, UNKNOWN
from collective.heading import Heading
from collective.text import in_name_order

Cell = tuple[int, int]
#: How to get the plotting extra (matplotlib), as the commands that plot say it.
PLOT_INSTALL = "in the clone, pip install -e '.[plot]'"
_TEXT = {UNKNOWN: " ", EMPTY: ".", FULL: "#"}
_ARROWS = "^>v<"
#: Cell colours: unknown, empty, full.
COLOURS = {UNKNOWN: (150, 150, 150), EMPTY: (250, 250, 245), FULL: (40, 40, 48)}
#: Marks: one text character and one colour per label, in the order a task lists them.
MARK_TEXT = "*o+x%"
MARK_COLOURS = [(255, 200, 0), (230, 60, 200), (0, 170, 170), (120, 60, 0), (90, 90, 255)]
#: One colour per robot, cycled beyond sixteen (a team of 16 has one each): the
#: tab10 hues, then darker ones, none near the cells' greys.
ROBOT_COLOURS = [(214, 39, 40), (31, 119, 180), (44, 160, 44), (255, 127, 14),
                 (148, 103, 189), (23, 190, 207), (227, 119, 194), (140, 86, 75),
                 (128, 0, 0), (0, 0, 128), (0, 100, 0), (184, 134, 11),
                 (75, 0, 130), (0, 128, 128), (199, 21, 133), (188, 189, 34)]


@dataclass
class MapPicture:
    """What to draw: cells, and per robot its pose and the cells it drove through."""

    cells: np.ndarray
    poses: dict[str, tuple[int, int, Heading]] = field(default_factory=dict)
    tracks: dict[str, list[Cell]] = field(default_factory=dict)
    title: str = ""
    #: A task's marks (legend label -> cells), e.g. targets and sightings.
    marks: dict[str, list[Cell]] = field(default_factory=dict)


def to_text(picture: MapPicture, fit: tuple[int, int] | None = None) -> str:
    """The map as lines of ``#`` (full), ``.`` (empty), space (unknown), robots as arrows;
    with ``fit`` (columns, lines), shrunk by square blocks until it fits: a live view
    redrawn in place must not scroll its terminal."""
    rows = [[_TEXT[int(v)] for v in row] for row in picture.cells]
    h, w = picture.cells.shape
    for i, cells in enumerate(picture.marks.values()):
        for x, y in cells:
            if 0 <= y < h and 0 <= x < w:
                rows[y][x] = MARK_TEXT[i % len(MARK_TEXT)]
    for x, y, heading in picture.poses.values():
        if 0 <= y < h and 0 <= x < w:
            rows[y][x] = _ARROWS[heading]
    if fit is not None:
        rows = _shrunk(rows, *fit)
    return "\n".join("".join(r).rstrip() for r in rows)


#: Which of a block's characters a shrunk map shows: a robot or a mark, then a wall, then free.
_TELLING = {" ": 0, ".": 1, "#": 2}


def _shrunk(rows: list[list[str]], columns: int, lines: int) -> list[list[str]]:
    """``rows`` in k x k blocks, the smallest k that fits, each its most telling character."""
    h, w = len(rows), len(rows[0]) if rows else 0
    k = max(1, -(-h // max(lines, 1)), -(-w // max(columns, 1)))
    if k == 1:
        return rows
    return [[max((rows[y][x] for y in range(by, min(by + k, h)) for x in range(bx, min(bx + k, w))),
                 key=lambda c: _TELLING.get(c, 3)) for bx in range(0, w, k)] for by in range(0, h, k)]


def terminal_size(stream: TextIO) -> os.terminal_size:
    """The size of the terminal ``stream`` draws on (another stream may be a file meanwhile)."""
    try:
        return os.get_terminal_size(stream.fileno())
    except (AttributeError, OSError, ValueError):  # no descriptor of its own (a test's stream)
        return shutil.get_terminal_size()


def axis_aligned(track: list[Cell]) -> list[Cell]:
    """Robots only move along the axes: where a track skips cells (it was sampled), bend
    it at a corner instead of cutting diagonally across walls."""
    out: list[Cell] = []
    for cell in track:
        if out and out[-1][0] != cell[0] and out[-1][1] != cell[1]:
            out.append((cell[0], out[-1][1]))
        out.append(cell)
    return out


def save_png(picture: MapPicture, path: str | Path, out: TextIO, err: TextIO) -> bool:
    """Write the map's PNG and say where on ``out``; if the disk refuses (checked before a
    run, it can still change its mind), say why on ``err`` in one line. Returns whether
    it was written."""
    try:
        out.write(f"map written to {to_png(picture, Path(path))}\n")
    except OSError as e:
        err.write(f"collective: error: could not write the map to {path}: {e.strerror or e}\n")
        return False
    return True


def to_png(picture: MapPicture, path: str | Path, scale: int = 16) -> Path:
    """Write the map as a PNG with a legend below it; returns the path written."""
    h, w = picture.cells.shape
    font = ImageFont.load_default()
    names = in_name_order(picture.poses.keys() | picture.tracks.keys())
    legend = [("unknown", COLOURS[UNKNOWN]), ("empty", COLOURS[EMPTY]), ("full", COLOURS[FULL])]
    legend += [(label, MARK_COLOURS[i % len(MARK_COLOURS)]) for i, label in enumerate(picture.marks)]
    legend += [(f"{n} track", ROBOT_COLOURS[i % len(ROBOT_COLOURS)]) for i, n in enumerate(names)]
    line_h = 14
    title_h = line_h + 4 if picture.title else 0
    per_row = max(1, (w * scale) // 110)
    legend_h = 8 + line_h * -(-len(legend) // per_row)
    width = max(w * scale, 330)
    image = Image.new("RGB", (width, title_h + h * scale + legend_h), (255, 255, 255))
    palette = np.zeros((3, 3), dtype=np.uint8)
    for value, colour in COLOURS.items():
        palette[value + 1] = colour
    pixels = palette[picture.cells.astype(np.int16) + 1]
    image.paste(Image.fromarray(np.kron(pixels, np.ones((scale, scale, 1), dtype=np.uint8))), (0, title_h))
    draw = ImageDraw.Draw(image)
    if picture.title:
        draw.text((4, 2), picture.title, fill=(0, 0, 0), font=font)

    def centre(cell: Cell) -> tuple[float, float]:
        return cell[0] * scale + scale / 2, title_h + cell[1] * scale + scale / 2

    for i, cells in enumerate(picture.marks.values()):
        colour = MARK_COLOURS[i % len(MARK_COLOURS)]
        r = scale * (0.45 - 0.1 * (i % 3))  # later marks smaller, so a sighting on a target shows both
        for cell in cells:
            cx, cy = centre(cell)
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=colour, outline=(0, 0, 0))
    for i, name in enumerate(names):
        colour = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
        track = axis_aligned(picture.tracks.get(name, []))
        if len(track) > 1:
            draw.line([centre(c) for c in track], fill=colour, width=max(1, scale // 6))
        if name in picture.poses:
            x, y, heading = picture.poses[name]
            cx, cy = centre((x, y))
            r = scale * 0.4
            tip = (cx + heading.dx * r, cy + heading.dy * r)
            side = heading.right()
            base = [(cx - heading.dx * r + side.dx * r * 0.8, cy - heading.dy * r + side.dy * r * 0.8),
                    (cx - heading.dx * r - side.dx * r * 0.8, cy - heading.dy * r - side.dy * r * 0.8)]
            draw.polygon([tip, *base], fill=colour, outline=(0, 0, 0))
    top = title_h + h * scale + 4
    for i, (label, colour) in enumerate(legend):
        x0, y0 = 4 + (i % per_row) * 110, top + (i // per_row) * line_h
        draw.rectangle([x0, y0, x0 + 10, y0 + 10], fill=colour, outline=(0, 0, 0))
        draw.text((x0 + 14, y0 - 1), label, fill=(0, 0, 0), font=font)
    path = Path(path)
    image.save(path)
    return path
