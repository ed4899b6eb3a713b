"""Words for people: counts with the right plural, names in counting order, and failures
said in one line."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterable


def count(n: object, what: str) -> str:
    """``1 robot``, ``2 robots``, ``0 robots`` (``what`` is the singular)."""
    return f"{n} {what}{'' if n == 1 else 's'}"


def failure(err: BaseException) -> str:
    """``ValueError: what it said``; for an exception that says nothing (a bare
    ``StopIteration``), its type and where it was raised, which is all there is to go on."""
    said = str(err)
    if said:
        return f"{type(err).__name__}: {said}"
    tb = err.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is None:
        return type(err).__name__
    code = tb.tb_frame.f_code
    return f"{type(err).__name__} at {Path(code.co_filename).name}:{tb.tb_lineno} in {code.co_name}"


def in_name_order(names: Iterable[str]) -> list[str]:
    """``names`` sorted as people count them: r2 before r10 (numbers in a name by value)."""
    return sorted(names, key=lambda n: [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", n)])
