"""A task's display hooks as the runtime calls them: a bug costs the picture or a figure, not the run."""

from __future__ import annotations

import logging

import numpy as np

from collective.display import Display
from collective.task import Drawing, TeamView

VIEW = TeamView(["r1"], {})


class Hooks:
    """A task's display part, each hook doing what the test says."""

    name = "hooks"

    def __init__(self, progress=lambda v: "fine", figures=lambda v: {}, draw=lambda v: Drawing()) -> None:
        self._progress, self._figures, self._draw = progress, figures, draw

    def progress(self, view):
        return self._progress(view)

    def figures(self, view):
        return self._figures(view)

    def draw(self, view):
        return self._draw(view)


def boom(view):
    raise RuntimeError("bug in the task")


def test_a_hook_that_raises_is_said_once_with_its_traceback_and_stood_in_for(caplog):
    display = Display(Hooks(progress=boom, figures=boom, draw=boom))
    with caplog.at_level(logging.ERROR):
        for _ in range(3):
            assert display.progress(VIEW) == "" and display.figures(VIEW) == {}
            assert display.draw(VIEW) == Drawing()
    said = [r.getMessage() for r in caplog.records if "failed, so it is left out" in r.getMessage()]
    assert [s.split(": ")[1] for s in said] == [f"its {hook}() failed, so it is left out"
                                                for hook in ("progress", "figures", "draw")], said
    assert all(r.exc_info for r in caplog.records) and all("bug in the task" in s for s in said)


def test_figures_keep_their_own_keys_only_and_what_json_can_carry(caplog):
    figures = {"coverage": 0.5, "done": "hacked", "steps": -1, "odd": {1, 2}, 3: "three", "ok": [1, None]}
    display = Display(Hooks(figures=lambda v: figures), reserved={"done", "steps"})
    with caplog.at_level(logging.ERROR):
        assert display.figures(VIEW) == {"coverage": 0.5, "ok": [1, None]}
        display.figures(VIEW)
    text = caplog.text
    assert text.count("'done' is the report's own key") == 1 and "'odd' cannot go in a JSON report" in text
    assert Display(Hooks(figures=lambda v: [1])).figures(VIEW) == {}


def test_a_drawing_of_the_wrong_shape_is_refused_and_a_good_one_normalised(caplog):
    bad = [Drawing(cells=np.zeros(5, dtype=np.int8)), Drawing(marks={"x": None}), Drawing(marks={"x": [(1, 2, 3)]}),
           Drawing(origin=(0.5, 1)), "a picture"]
    with caplog.at_level(logging.ERROR):
        for drawing in bad:
            assert Display(Hooks(draw=lambda v, d=drawing: d)).draw(VIEW) == Drawing()
    assert caplog.text.count("its draw() failed") == len(bad)
    good = Display(Hooks(draw=lambda v: Drawing(origin=(np.int64(2), 3), marks={"meet": [[1, 2]]}))).draw(VIEW)
    assert good.origin == (2, 3) and good.marks == {"meet": [(1, 2)]}
    assert Display(Hooks(progress=lambda v: 7)).progress(VIEW) == ""
