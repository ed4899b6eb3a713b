"""A robot's TOML config: who it is, its team and ring, its task, Zenoh, body and calibration."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from collective.arbiter import ARBITERS
from collective.blackboard import ID_PATTERN
from collective.body import BodySpec
from collective.grid import DEFAULT_BOUND
from collective.heading import Heading
from collective.ring import HOP_TIMEOUT, IDLE_HOLD, IDLE_HOLD_MAX
from collective.tasks import DEFAULT_TASK
from collective.transport.config import ConfigError, ZenohSettings

BODIES = ("sim", "brainstem")
#: Set by a parent (``collective sim``) to its pid: the robot stops when that parent is gone,
#: so a killed sim leaves no robots behind.
PARENT_ENV = "COLLECTIVE_PARENT_PID"


@dataclass
class RobotConfig:
    """Everything ``collective run`` needs to bring one robot up."""

    robot: str
    team: str
    members: list[str]
    start: tuple[int, int, Heading] = (0, 0, Heading.NORTH)
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    body: str = "sim"
    port: str | None = None
    calibration: dict[str, Any] = field(default_factory=dict)
    #: What the body is. A simulated body's world says it; ``None`` here means "ask".
    spec: BodySpec | None = None
    arbiter: str = "winner-take-all"
    task: str = DEFAULT_TASK
    #: The ``[task]`` table's options (checked against the task when it is loaded).
    task_options: dict[str, Any] = field(default_factory=dict)
    hop_timeout: float = HOP_TIMEOUT
    loss_timeout: float | None = None
    idle_hold: float = IDLE_HOLD
    #: The longest a holder with nothing new keeps the token once the team has gone quiet.
    idle_hold_max: float = IDLE_HOLD_MAX

    def __post_init__(self) -> None:
        for name in (self.robot, self.team, *self.members):
            if not isinstance(name, str) or not ID_PATTERN.fullmatch(name):
                raise ConfigError(f"{name!r} is not a valid id (lower-case letters, digits, _ and -)")
        if self.robot not in self.members:
            raise ConfigError(f"robot {self.robot!r} is not among the team's members {self.members}")
        if len(set(self.members)) != len(self.members):
            raise ConfigError("team members repeat a robot")
        if self.body not in BODIES:
            raise ConfigError(f"body {self.body!r} is not one of {', '.join(BODIES)}")
        if self.body == "brainstem" and not self.port:
            raise ConfigError("a brainstem body needs a serial port (body.port)")
        if self.arbiter not in ARBITERS:
            raise ConfigError(f"arbiter {self.arbiter!r} is not one of {', '.join(ARBITERS)}")
        # Teammates take a ring that stays silent for the loss timeout for a lost token.
        limit, name = min((self.hop_timeout, "hop_timeout_ms"), (self.loss_timeout or float("inf"), "loss_timeout_ms"))
        for key, hold in (("idle_hold_ms", self.idle_hold), ("idle_hold_max_ms", self.idle_hold_max)):
            if hold >= limit:
                raise ConfigError(f"[ring].{key} ({hold * 1000:g}) must be under {name} ({limit * 1000:g}): "
                                  f"a token held that long is taken for lost")


def load_robot_config(path: str | Path) -> RobotConfig:
    """Read and check a robot TOML; raises :class:`ConfigError` naming the file."""
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such robot config") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    try:
        return _from_table(table)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{path}: bad or missing setting: {err}") from None


#: The keys each table may hold (calibration is the body driver's to check).
_KNOWN = {"": {"robot", "arbiter", "team", "start", "zenoh", "body", "calibration", "task", "ring"},
          "team": {"name", "members", "order"}, "start": {"x", "y", "heading"},
          "body": {"kind", "port", "cell_inches", "sonar_range_ft", "light_range_cells", "sonar_margin_inches",
                   "sonar_margin_fraction"},
          "ring": {"hop_timeout_ms", "loss_timeout_ms", "idle_hold_ms", "idle_hold_max_ms"}}


def _table(t: dict[str, Any], name: str) -> dict[str, Any]:
    value = t.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"[{name}] must be a table")
    if name == "task":
        return value  # the task's options: the task checks them when it is loaded
    unknown = set(value) - _KNOWN[name]
    if unknown:
        raise ConfigError(f"unknown [{name}] settings: {', '.join(sorted(unknown))}")
    return value


#: How far from the origin a start may be: a robot's map holds DEFAULT_BOUND cells each
#: way, and the robot must fit on it with a cell round it.
MAP_REACH = DEFAULT_BOUND - 1


def _number(table: dict[str, Any], where: str, key: str, default: float, minimum: float = 0.0,
            strict: bool = True, maximum: float = math.inf) -> float:
    value = table.get(key, default)
    # TOML has nan and inf: a timeout of nan compares false with everything, and a robot
    # given one spun on its ring without end.
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}.{key} must be a finite number, got {value!r}")
    if value < minimum or (strict and value == minimum):
        raise ConfigError(f"{where}.{key} must be {'above' if strict else 'at least'} {minimum:g}, got {value!r}")
    if value > maximum:
        raise ConfigError(f"{where}.{key} must be at most {maximum:g}, got {value!r}")
    return float(value)


def _from_table(t: dict[str, Any]) -> RobotConfig:
    unknown = set(t) - _KNOWN[""]
    if unknown:
        raise ConfigError(f"unknown settings: {', '.join(sorted(unknown))}")
    if "robot" not in t:
        raise ConfigError("robot = \"<id>\" is missing")
    team, start, body = _table(t, "team"), _table(t, "start"), _table(t, "body")
    task, ring = dict(_table(t, "task")), _table(t, "ring")
    task_name = task.pop("name", DEFAULT_TASK)
    if not isinstance(task_name, str):
        raise ConfigError(f"[task].name must be a task's name, got {task_name!r}")
    members = team.get("members")
    if "name" not in team or not isinstance(members, list):
        raise ConfigError("[team] needs name and members = [...]")
    order = team.get("order", members)
    if not isinstance(order, list) or sorted(map(str, order)) != sorted(map(str, members)):
        raise ConfigError(f"[team].order must list the members {members}, each once, in ring order: got {order!r}")
    for key in ("x", "y"):  # a cell: a body believes its start, and half a cell is no cell
        if isinstance(start.get(key), float):
            raise ConfigError(f"[start].{key} must be a whole number of cells, got {start[key]!r}")
    heading = str(start.get("heading", "north")).upper()
    if heading not in Heading.__members__:
        raise ConfigError(f"[start].heading {start.get('heading')!r} is not north, east, south or west")
    spec = None
    if (_KNOWN["body"] - {"kind", "port"}) & set(body):
        d = BodySpec()
        spec = BodySpec(int(_number(body, "[body]", "cell_inches", d.cell_inches)),
                        int(_number(body, "[body]", "sonar_range_ft", d.sonar_range_inches / 12) * 12),
                        int(_number(body, "[body]", "light_range_cells", d.light_range_cells, strict=False)),
                        _number(body, "[body]", "sonar_margin_inches", d.sonar_margin_inches, strict=False),
                        _number(body, "[body]", "sonar_margin_fraction", d.sonar_margin_fraction, strict=False))
        if not spec.margin_ok():
            raise ConfigError(f"[body] sonar margin must be under a cell ({spec.cell_inches} in) and under a whole "
                              f"reading (1): got sonar_margin_inches = {spec.sonar_margin_inches:g}, "
                              f"sonar_margin_fraction = {spec.sonar_margin_fraction:g}")
    return RobotConfig(
        robot=t["robot"], team=team["name"], members=list(order),
        start=(*(int(_number(start, "[start]", key, 0, -MAP_REACH, False, MAP_REACH)) for key in ("x", "y")),
               Heading[heading]),
        zenoh=ZenohSettings.from_dict(t.get("zenoh", {})),
        body=body.get("kind", "sim"), port=body.get("port"), calibration=dict(t.get("calibration", {})),
        spec=spec, arbiter=t.get("arbiter", "winner-take-all"), task=task_name, task_options=task,
        hop_timeout=_number(ring, "[ring]", "hop_timeout_ms", HOP_TIMEOUT * 1000) / 1000,
        loss_timeout=_number(ring, "[ring]", "loss_timeout_ms", 1) / 1000 if "loss_timeout_ms" in ring else None,
        idle_hold=_number(ring, "[ring]", "idle_hold_ms", IDLE_HOLD * 1000, strict=False) / 1000,
        idle_hold_max=_number(ring, "[ring]", "idle_hold_max_ms", IDLE_HOLD_MAX * 1000, strict=False) / 1000,
    )


def robot_toml(c: RobotConfig) -> str:
    """The TOML text of a config (how ``collective sim`` writes its robots' configs);
    :func:`load_robot_config` reads it back to an equal config."""
    x, y, h = c.start
    z = c.zenoh
    ring: dict[str, Any] = {"hop_timeout_ms": c.hop_timeout * 1000, "idle_hold_ms": c.idle_hold * 1000,
                            "idle_hold_max_ms": c.idle_hold_max * 1000}
    if c.loss_timeout is not None:
        ring["loss_timeout_ms"] = c.loss_timeout * 1000
    zenoh: dict[str, Any] = {"mode": z.mode, "listen": z.listen, "connect": z.connect,
                             "multicast_scouting": z.multicast_scouting, "lease_ms": z.lease_ms}
    if z.config_file:
        zenoh["config_file"] = z.config_file
    body: dict[str, Any] = {"kind": c.body}
    if c.port:
        body["port"] = c.port
    if c.spec is not None:
        body.update(cell_inches=c.spec.cell_inches, sonar_range_ft=c.spec.sonar_range_inches / 12,
                    light_range_cells=c.spec.light_range_cells, sonar_margin_inches=c.spec.sonar_margin_inches,
                    sonar_margin_fraction=c.spec.sonar_margin_fraction)
    table: dict[str, Any] = {
        "robot": c.robot, "arbiter": c.arbiter,
        "team": {"name": c.team, "members": c.members},
        "start": {"x": x, "y": y, "heading": h.name.lower()},
        "task": {"name": c.task, **c.task_options},
        "ring": ring, "zenoh": zenoh, "body": body,
    }
    if c.calibration:
        table["calibration"] = c.calibration
    return tomli_w.dumps(table)
