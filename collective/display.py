"""A task's display hooks (``progress``, ``figures``, ``draw``) as the runtime calls them.

They are the task author's code, run by the world process, ``watch`` and the bridges
to draw and report a team, not by the robots. A bug in one must cost the picture or a
figure, not the run: a hook that raises, or returns something of the wrong shape, is
logged once (with its traceback) and stood in for by nothing (README, "Write your own
task").
"""

from __future__ import annotations

import json
import logging
from typing import Any, Collection

import numpy as np

from collective.task import Drawing, Task, TeamView
from collective.text import failure

log = logging.getLogger(__name__)


class Display:
    """Calls ``task``'s display hooks, each failure said once. ``reserved``: report keys the
    runtime fills itself, which a task's figures may not take."""

    def __init__(self, task: Task, reserved: Collection[str] = ()) -> None:
        self.task = task
        self.reserved = frozenset(reserved)
        self._said: set[tuple[str, str]] = set()

    def _failed(self, hook: str, err: BaseException | None, why: str = "", item: str = "") -> None:
        """Say once that ``hook`` failed (or, with ``item``, that one thing it gave is left out)."""
        if (hook, item) in self._said:
            return
        self._said.add((hook, item))
        what = why or failure(err)
        if item:
            log.error("task %s: %s from its %s() is left out: %s", self.task.name, item, hook, what)
        else:
            log.error("task %s: its %s() failed, so it is left out: %s", self.task.name, hook, what,
                      exc_info=err if err is not None and not why else None)

    def progress(self, view: TeamView) -> str:
        """The task's progress line (``""`` if it fails)."""
        try:
            line = self.task.progress(view)
        except Exception as err:  # the task's code: any bug at all
            self._failed("progress", err)
            return ""
        if not isinstance(line, str):
            self._failed("progress", None, f"it returned a {type(line).__name__}, not a str")
            return ""
        return line

    def figures(self, view: TeamView) -> dict[str, object]:
        """The task's figures that can go in a JSON report under a key of their own."""
        try:
            figures = self.task.figures(view)
        except Exception as err:
            self._failed("figures", err)
            return {}
        if not isinstance(figures, dict):
            self._failed("figures", None, f"it returned a {type(figures).__name__}, not a dict")
            return {}
        out: dict[str, object] = {}
        for key, value in figures.items():
            if not isinstance(key, str) or key in self.reserved:
                self._failed("figures", None, f"{key!r} is the report's own key (or not a str)", f"figure {key!r}")
                continue
            try:
                json.dumps(value, allow_nan=False)  # NaN and inf are no JSON: a reader would fail on them
            except (TypeError, ValueError) as err:
                self._failed("figures", None, f"figure {key!r} cannot go in a JSON report: {err}", f"figure {key!r}")
                continue
            out[key] = value
        return out

    def draw(self, view: TeamView) -> Drawing:
        """The task's drawing, checked (an empty one, showing the world alone, if it fails)."""
        try:
            drawing = self.task.draw(view)
            return _checked(drawing)
        except Exception as err:
            self._failed("draw", err)
            return Drawing()


def _checked(drawing: Any) -> Drawing:
    """``drawing`` if it is a :class:`Drawing` of the documented shape (marks as lists of
    cells); raises ``ValueError`` saying what is wrong otherwise."""
    if not isinstance(drawing, Drawing):
        raise ValueError(f"it returned a {type(drawing).__name__}, not a Drawing")
    cells = drawing.cells
    if cells is not None and (not isinstance(cells, np.ndarray) or cells.ndim != 2):
        raise ValueError("Drawing.cells must be a 2-D numpy array (or None)")
    origin = drawing.origin
    if not (isinstance(origin, tuple) and len(origin) == 2 and all(isinstance(v, (int, np.integer)) for v in origin)):
        raise ValueError(f"Drawing.origin must be an (x, y) pair of ints, got {origin!r}")
    if not isinstance(drawing.marks, dict):
        raise ValueError("Drawing.marks must be a dict of label -> cells")
    marks: dict[str, list[tuple[int, int]]] = {}
    for label, at in drawing.marks.items():
        try:
            marks[str(label)] = [(int(x), int(y)) for x, y in at]
        except (TypeError, ValueError):
            raise ValueError(f"Drawing.marks[{label!r}] must be a list of (x, y) cells, got {at!r}") from None
    return Drawing(cells, (int(origin[0]), int(origin[1])), marks)
