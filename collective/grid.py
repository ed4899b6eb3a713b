"""The occupancy grid: numpy int8 cells that grow on demand and travel as tiles.

Cells are ``UNKNOWN`` (-1), ``EMPTY`` (0) or ``FULL`` (1), addressed by team-frame
coordinates ``(x, y)`` that may be negative. Storage is always a whole number of
``TILE`` x ``TILE`` tiles so a tile can be copied out or in with one slice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

UNKNOWN = -1
EMPTY = 0
FULL = 1
#: Cells per tile side; a tile is the unit of map transfer between robots.
TILE = 16
#: Default largest absolute coordinate a grid accepts (about 1 km of 16-inch cells).
DEFAULT_BOUND = 4096


#: The int8 bytes of UNKNOWN, EMPTY and FULL: anything else in a tile is garbage.
_CELL_BYTES = bytes([UNKNOWN & 0xFF, EMPTY, FULL])


class GridBoundsError(ValueError):
    """A coordinate lies beyond the grid's configured bound."""


class TileError(ValueError):
    """A tile's shape, position or cell values are not acceptable."""


@dataclass(frozen=True, slots=True)
class Tile:
    """One tile of a grid: its tile coordinates and ``TILE*TILE`` int8 cells, row-major."""

    tx: int
    ty: int
    cells: np.ndarray

    def to_wire(self) -> dict[str, object]:
        """The msgpack-ready form: origin, shape and raw int8 bytes."""
        return {"x": self.tx * TILE, "y": self.ty * TILE, "w": TILE, "h": TILE,
                "cells": self.cells.astype(np.int8).tobytes()}

    @classmethod
    def from_wire(cls, value: object, bound: int = DEFAULT_BOUND) -> Tile:
        """Validate and decode a tile; raises :class:`TileError` naming what is wrong."""
        tx, ty = cls.check_wire(value, bound)
        raw = value["cells"]  # type: ignore[index]
        return cls(tx, ty, np.frombuffer(bytes(raw), dtype=np.int8).reshape(TILE, TILE).copy())

    @staticmethod
    def check_wire(value: object, bound: int = DEFAULT_BOUND) -> tuple[int, int]:
        """Validate a tile without decoding its cells (a board checks every teammate's
        tile, and its team copy decodes it once); returns its (tx, ty), or raises
        :class:`TileError` naming what is wrong."""
        if not isinstance(value, dict):
            raise TileError(f"tile must be a map, got {type(value).__name__}")
        try:
            x, y, w, h, raw = (value[k] for k in ("x", "y", "w", "h", "cells"))
        except KeyError as missing:
            raise TileError(f"tile lacks field {missing}") from None
        if not all(type(v) is int for v in (x, y, w, h)):
            raise TileError("tile origin and shape must be integers")
        if (w, h) != (TILE, TILE):
            raise TileError(f"tile shape {w}x{h} is not {TILE}x{TILE}")
        if x % TILE or y % TILE:
            raise TileError(f"tile origin ({x}, {y}) is not tile-aligned")
        if max(abs(x), abs(y), abs(x + TILE - 1), abs(y + TILE - 1)) > bound:
            raise TileError(f"tile at ({x}, {y}) lies beyond the bound {bound}")
        if not isinstance(raw, (bytes, bytearray)) or len(raw) != TILE * TILE:
            raise TileError(f"tile cells must be {TILE * TILE} bytes")
        if bytes(raw).translate(None, _CELL_BYTES):
            raise TileError("tile cells must be -1, 0 or 1")
        return x // TILE, y // TILE


    @classmethod
    def from_checked(cls, value: dict[str, object]) -> Tile:
        """A tile from a wire value :meth:`from_wire` has accepted before, without checking
        it again (its cells are read-only: they are the message's bytes)."""
        cells = np.frombuffer(value["cells"], dtype=np.int8).reshape(TILE, TILE)  # type: ignore[arg-type]
        return cls(value["x"] // TILE, value["y"] // TILE, cells)  # type: ignore[operator]


def run_box(x: int, y: int, dx: int, dy: int, length: int) -> tuple[int, int, int, int]:
    """The inclusive box (x0, y0, x1, y1) of ``length`` cells from (x, y) stepping (dx, dy)."""
    ex, ey = x + dx * (length - 1), y + dy * (length - 1)
    return min(x, ex), min(y, ey), max(x, ex), max(y, ey)


class OccupancyGrid:
    """A growable int8 occupancy grid with dirty-tile tracking for transfer."""

    def __init__(self, bound: int = DEFAULT_BOUND) -> None:
        self.bound = bound
        self._ox = 0  # team-frame coordinate of cells[0, 0]
        self._oy = 0
        self.cells = np.full((TILE, TILE), UNKNOWN, dtype=np.int8)
        self._dirty: set[tuple[int, int]] = set()
        # The storage as bytes, with the array it is of (see tile_bytes).
        self._bytes: tuple[np.ndarray | None, memoryview | None] = (None, None)

    # -- extent ------------------------------------------------------------------
    @property
    def origin(self) -> tuple[int, int]:
        return self._ox, self._oy

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the storage, in cells."""
        return self.cells.shape  # type: ignore[return-value]

    def _check(self, x: int, y: int) -> None:
        if abs(x) > self.bound or abs(y) > self.bound:
            raise GridBoundsError(f"cell ({x}, {y}) is beyond the grid bound of ±{self.bound}")

    def _ensure(self, x0: int, y0: int, x1: int, y1: int) -> None:
        """Grow storage so the inclusive box (x0, y0)-(x1, y1) fits, doubling to amortise."""
        self._check(x0, y0)
        self._check(x1, y1)
        h, w = self.cells.shape
        if x0 >= self._ox and y0 >= self._oy and x1 < self._ox + w and y1 < self._oy + h:
            return
        nx0 = min(x0, self._ox)
        ny0 = min(y0, self._oy)
        nx1 = max(x1 + 1, self._ox + w)
        ny1 = max(y1 + 1, self._oy + h)
        # Grow by at least half again on the side that overflowed, so a robot walking
        # off one edge does not copy the array every cycle.
        if nx0 < self._ox:
            nx0 = min(nx0, self._ox - w // 2)
        if ny0 < self._oy:
            ny0 = min(ny0, self._oy - h // 2)
        if nx1 > self._ox + w:
            nx1 = max(nx1, self._ox + w + w // 2)
        if ny1 > self._oy + h:
            ny1 = max(ny1, self._oy + h + h // 2)
        nx0, ny0 = (nx0 // TILE) * TILE, (ny0 // TILE) * TILE
        nx1, ny1 = -(-nx1 // TILE) * TILE, -(-ny1 // TILE) * TILE
        grown = np.full((ny1 - ny0, nx1 - nx0), UNKNOWN, dtype=np.int8)
        grown[self._oy - ny0:self._oy - ny0 + h, self._ox - nx0:self._ox - nx0 + w] = self.cells
        self.cells, self._ox, self._oy = grown, nx0, ny0

    # -- cells --------------------------------------------------------------------
    def get(self, x: int, y: int) -> int:
        """The cell's value; anything outside the stored extent is unknown."""
        h, w = self.cells.shape
        i, j = y - self._oy, x - self._ox
        if 0 <= i < h and 0 <= j < w:
            return int(self.cells[i, j])
        self._check(x, y)
        return UNKNOWN

    def set(self, x: int, y: int, value: int) -> bool:
        """Set one cell; returns whether it changed."""
        return self.paint(x, y, 1, 0, 1, value)

    def paint(self, x: int, y: int, dx: int, dy: int, length: int, value: int) -> bool:
        """Set ``length`` cells from (x, y) stepping (dx, dy) (an axis step) to ``value``.

        Returns whether any cell changed. One numpy slice per call keeps a sonar ray
        cheap enough for the control cycle.
        """
        if length <= 0:
            return False
        box = run_box(x, y, dx, dy, length)
        region = self.region(*box)
        if (region == value).all():
            return False
        region[...] = value
        self.touch(*box)
        return True

    def region(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """A writable view of the inclusive box, growing storage to hold it.

        Writers must call :meth:`touch` on the box so the change is published.
        """
        h, w = self.cells.shape
        i0, j0 = y0 - self._oy, x0 - self._ox
        if i0 >= 0 and j0 >= 0 and y1 - self._oy < h and x1 - self._ox < w:
            return self.cells[i0:y1 - self._oy + 1, j0:x1 - self._ox + 1]
        self._ensure(x0, y0, x1, y1)
        return self.cells[y0 - self._oy:y1 - self._oy + 1, x0 - self._ox:x1 - self._ox + 1]

    def touch(self, x0: int, y0: int, x1: int, y1: int) -> None:
        """Mark the tiles under the inclusive box as changed."""
        for ty in range(y0 // TILE, y1 // TILE + 1):
            for tx in range(x0 // TILE, x1 // TILE + 1):
                self._dirty.add((tx, ty))

    # -- tiles ---------------------------------------------------------------------
    def tile(self, tx: int, ty: int) -> Tile:
        """A copy of one tile (all unknown if never stored)."""
        x0, y0 = tx * TILE, ty * TILE
        h, w = self.cells.shape
        i, j = y0 - self._oy, x0 - self._ox
        if 0 <= i < h and 0 <= j < w:
            return Tile(tx, ty, self.cells[i:i + TILE, j:j + TILE].copy())
        return Tile(tx, ty, np.full((TILE, TILE), UNKNOWN, dtype=np.int8))

    def tile_bytes(self, tx: int, ty: int) -> tuple[memoryview, int, int] | None:
        """The storage as one writable run of unsigned bytes (``UNKNOWN`` reads 255), the
        index in it of the tile's first cell and the row stride; ``None`` if the tile is not
        stored. For a writer of a few cells: a byte costs a tenth of a numpy element access.
        Writers must :meth:`touch` what they change, and not keep the view past a write
        that grows the grid."""
        cells = self.cells
        h, w = cells.shape
        i, j = ty * TILE - self._oy, tx * TILE - self._ox
        if not (0 <= i and i + TILE <= h and 0 <= j and j + TILE <= w):
            return None
        return self.storage_bytes()[0], i * w + j, w

    def storage_bytes(self) -> tuple[memoryview, int, int, int, int]:
        """The storage as one writable run of unsigned bytes, with its origin's x and y,
        its width and its height, for a writer of many tiles' few cells (as
        :meth:`tile_bytes`)."""
        cells = self.cells
        if self._bytes[0] is not cells:  # storage grew since (or never asked)
            self._bytes = (cells, memoryview(cells).cast("B"))
        h, w = cells.shape
        return self._bytes[1], self._ox, self._oy, w, h  # type: ignore[return-value]

    def block(self, tx: int, ty: int) -> np.ndarray | None:
        """The stored cells of one tile (a view: do not write), or ``None`` if never stored."""
        h, w = self.cells.shape
        i, j = ty * TILE - self._oy, tx * TILE - self._ox
        if 0 <= i < h and 0 <= j < w:
            return self.cells[i:i + TILE, j:j + TILE]
        return None

    def load_tile(self, tile: Tile) -> None:
        """Overwrite one tile's cells (used for other robots' layers)."""
        x0, y0 = tile.tx * TILE, tile.ty * TILE
        self._ensure(x0, y0, x0 + TILE - 1, y0 + TILE - 1)
        i, j = y0 - self._oy, x0 - self._ox
        self.cells[i:i + TILE, j:j + TILE] = tile.cells
        self._dirty.add((tile.tx, tile.ty))

    def tiles(self) -> Iterator[Tile]:
        """Every stored tile that holds at least one known cell."""
        h, w = self.cells.shape
        for i in range(0, h, TILE):
            for j in range(0, w, TILE):
                block = self.cells[i:i + TILE, j:j + TILE]
                if (block != UNKNOWN).any():
                    yield Tile((self._ox + j) // TILE, (self._oy + i) // TILE, block.copy())

    def take_dirty(self) -> list[tuple[int, int]]:
        """Tiles changed since the last call, sorted, and forget them."""
        dirty = sorted(self._dirty)
        self._dirty.clear()
        return dirty

    # -- whole-grid views -------------------------------------------------------------
    def window(self, x0: int, y0: int, width: int, height: int) -> np.ndarray:
        """A (height, width) copy of the box at (x0, y0); cells outside storage are unknown."""
        out = np.full((height, width), UNKNOWN, dtype=np.int8)
        h, w = self.cells.shape
        sx0, sy0 = max(x0, self._ox), max(y0, self._oy)
        sx1, sy1 = min(x0 + width, self._ox + w), min(y0 + height, self._oy + h)
        if sx0 < sx1 and sy0 < sy1:
            out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = \
                self.cells[sy0 - self._oy:sy1 - self._oy, sx0 - self._ox:sx1 - self._ox]
        return out

    def known_count(self) -> int:
        return int((self.cells != UNKNOWN).sum())
