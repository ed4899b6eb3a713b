"""The team's key space (README, "The key space"): everything a robot knows is a Zenoh key.

``collective/T/R/bb/<path>``  one blackboard entry, published by its owner R
``collective/T/R/ring``       ring messages: the token for R, and R's "taken" notices
``collective/T/R/alive``      R's liveliness token
``collective/T/R/log``        events worth a person's eye (rejections, faults)
``collective/T/R/body/<op>``  a simulated body's sensing and motion requests
"""

from __future__ import annotations

from dataclasses import dataclass

from collective.blackboard import ID_PATTERN, PATH_PATTERN

ROOT = "collective"


class KeySpaceError(ValueError):
    """A key is outside the team's key space or malformed."""


def check_id(kind: str, value: str) -> str:
    """``value`` if it is a robot or team id (``kind`` says which), else :class:`KeySpaceError`."""
    if not ID_PATTERN.fullmatch(value):
        raise KeySpaceError(f"{kind} {value!r} must match {ID_PATTERN.pattern}")
    return value


@dataclass(frozen=True)
class TeamKeys:
    """Key expressions of one team."""

    team: str

    def __post_init__(self) -> None:
        check_id("team", self.team)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.team}"

    def robot(self, robot: str) -> str:
        """Every key of ``robot``: its entries, ring, liveliness, log and body."""
        return f"{self.prefix}/{robot}/**"

    def entry(self, robot: str, path: str) -> str:
        return f"{self.prefix}/{robot}/bb/{path}"

    def board(self, robot: str = "*") -> str:
        """Every entry of ``robot`` (or, by default, of the whole team)."""
        return f"{self.prefix}/{robot}/bb/**"

    def ring(self, robot: str = "*") -> str:
        return f"{self.prefix}/{robot}/ring"

    def alive(self, robot: str = "*") -> str:
        return f"{self.prefix}/{robot}/alive"

    def log(self, robot: str) -> str:
        return f"{self.prefix}/{robot}/log"

    def body(self, robot: str, op: str = "**") -> str:
        return f"{self.prefix}/{robot}/body/{op}"

    def everything(self) -> str:
        return f"{self.prefix}/**"

    def parse(self, key: str) -> tuple[str, str, str]:
        """``(robot, kind, rest)`` of a key of this team; raises on anything else.

        ``kind`` is ``bb``, ``ring``, ``alive``, ``log`` or ``body``; ``rest`` is the
        entry path or body operation (empty for the others).
        """
        parts = str(key).split("/")
        if len(parts) < 4 or parts[0] != ROOT or parts[1] != self.team:
            raise KeySpaceError(f"{key!r} is not under {self.prefix}/")
        robot, kind, rest = parts[2], parts[3], "/".join(parts[4:])
        check_id("robot", robot)
        if kind in ("bb", "body"):
            if kind == "bb" and not PATH_PATTERN.fullmatch(rest):
                raise KeySpaceError(f"{key!r}: {rest!r} is not a blackboard path")
            return robot, kind, rest
        if kind in ("ring", "alive", "log") and not rest:
            return robot, kind, ""
        raise KeySpaceError(f"{key!r} is not a key of the team's key space")


def kind_of(key: str) -> str:
    """The kind chunk of a team key (``bb``, ``ring``, ...; empty if it has none), unchecked:
    for sorting what Zenoh delivers on a hot path, before :meth:`TeamKeys.parse` checks it."""
    parts = key.split("/", 4)
    return parts[3] if len(parts) > 3 else ""


def intersects(a: str, b: str) -> bool:
    """Whether two key expressions share a key (``*``: one chunk, ``**``: any number).

    Pure, for answering queries without Zenoh; our keys never hold partial-chunk
    wildcards (``a*b``), which this does not handle.
    """
    return _meet(a.split("/"), b.split("/"))


def _meet(a: list[str], b: list[str]) -> bool:
    if not a or not b:
        return (not a or a == ["**"]) and (not b or b == ["**"])
    if a[0] == "**":
        return _meet(a[1:], b) or _meet(a, b[1:])
    if b[0] == "**":
        return _meet(a, b[1:]) or _meet(a[1:], b)
    return (a[0] == b[0] or "*" in (a[0], b[0])) and _meet(a[1:], b[1:])
