"""Words for people: counts with the right plural."""

from __future__ import annotations


def count(n: object, what: str) -> str:
    """``1 robot``, ``2 robots``, ``0 robots`` (``what`` is the singular)."""
    return f"{n} {what}{'' if n == 1 else 's'}"
