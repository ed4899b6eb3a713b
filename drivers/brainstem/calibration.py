"""Per-robot calibration: the ``[calibration]`` table of a robot's TOML file.

The thesis compiled each robot's motor constants in (``ROBOT1_RIGHT_SPEED 118`` and so
on); here they are data. Servo pairs are ``[right, left]`` positions; the right motor is
mounted mirrored, so below 128 drives it forward. Speeds are first estimates only: the
body refines them from what its sonar and compass see. Unknown keys are an error, so a
typo does not silently leave a default in place.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from collective.drivers.brainstem.errors import CalibrationError
from collective.drivers.brainstem.link import LinkConfig

SIDES = ("front", "right", "back", "left")


@dataclass(frozen=True)
class Calibration:
    """Everything a BrainStem body needs to know about its own robot."""

    port: str = "/dev/ttyS0"
    baud: int = 9600
    router: int = 2
    sonars: dict[str, int] = field(default_factory=lambda: {"right": 0xE0, "back": 0xE2,
                                                             "left": 0xE4, "front": 0xE6})
    compass: int = 0xC0
    #: Added to the compass to get the team's grid bearing (0 = grid north is magnetic north).
    compass_offset_degrees: float = 0.0
    right_servo: int = 0
    left_servo: int = 1
    stop: int = 128
    forward: tuple[int, int] = (118, 138)
    turn_right: tuple[int, int] = (138, 138)
    turn_left: tuple[int, int] = (118, 118)
    forward_inches_per_s: float = 6.0
    turn_degrees_per_s: float = 86.0
    min_pulse_s: float = 0.05
    max_pulse_s: float = 1.0
    max_pulses: int = 16
    turn_tolerance_degrees: float = 8.0
    anchor_tolerance_inches: float = 1.5
    #: How far each sonar's face sits out from the robot's middle: added to every reading
    #: the body hands out, since the mapping counts cells from the middle.
    sonar_offset_inches: float = 0.0
    cell_inches: int = 16
    sonar_range_inches: int = 240
    ranging_s: float = 0.070
    zero_retries: int = 2
    #: Anchor ranges beyond this are the median of ``far_readings`` rangings. Five, not
    #: three: an SRF08 reading 200 in away is a few inches off (README, "Simulation"), and
    #: a forward starting a few inches off its cell's middle then snaps to the wrong
    #: middle often enough to leave the robot a cell from where the team believes it.
    far_inches: int = 80
    far_readings: int = 5
    reply_timeout_s: float = 0.25
    retries: int = 2
    link_down_s: float = 3.0
    #: How much faster than life the far end runs (an emulator's time scale; 1 for hardware).
    time_scale: float = 1.0

    def __post_init__(self) -> None:
        if type(self.baud) is not int or self.baud <= 0:
            raise CalibrationError(f"baud must be a whole number of bits per second, not {self.baud!r}")
        if set(self.sonars) != set(SIDES):
            raise CalibrationError(f"sonars must name exactly {', '.join(SIDES)}, not {sorted(self.sonars)}")
        addresses = [*self.sonars.values(), self.compass]
        if len(set(addresses)) != len(addresses):
            raise CalibrationError("the four sonars and the compass need an IIC address each, not "
                                   f"sonars {self.sonars} and compass {self.compass:#04x}")
        for name in ("forward", "turn_right", "turn_left"):
            pair = getattr(self, name)
            if len(pair) != 2 or not all(isinstance(v, int) and 0 <= v <= 255 for v in pair):
                raise CalibrationError(f"{name} must be [right, left] servo positions 0..255, not {pair!r}")
        for name in ("right_servo", "left_servo"):
            if getattr(self, name) not in range(4):
                raise CalibrationError(f"{name} must be a GP servo output 0..3")
        if self.right_servo == self.left_servo:
            raise CalibrationError("the right and left drives need different servo outputs")
        positive = ("forward_inches_per_s", "turn_degrees_per_s", "min_pulse_s", "max_pulse_s",
                    "turn_tolerance_degrees", "anchor_tolerance_inches", "time_scale", "reply_timeout_s")
        for name in positive:
            if not getattr(self, name) > 0:
                raise CalibrationError(f"{name} must be positive, not {getattr(self, name)!r}")
        if self.far_readings < 1:
            raise CalibrationError(f"far_readings must be at least 1, not {self.far_readings!r}")
        if self.max_pulses < 1 or self.min_pulse_s > self.max_pulse_s:
            raise CalibrationError("max_pulses must be at least 1 and min_pulse_s at most max_pulse_s")

    @property
    def byte_s(self) -> float:
        """Seconds one byte takes on the line, as the host's clock sees it."""
        return 10.0 / self.baud / self.time_scale

    def link_config(self) -> LinkConfig:
        """The link settings this robot wants."""
        return LinkConfig(router=self.router, baud=self.baud, reply_timeout_s=self.reply_timeout_s,
                          retries=self.retries, link_down_s=self.link_down_s,
                          flush_quiet_s=0.25 / self.time_scale)

    def scaled(self, time_scale: float) -> Calibration:
        """The same robot with its far end running ``time_scale`` times faster (an emulator)."""
        k = time_scale / self.time_scale
        return replace(self, forward_inches_per_s=self.forward_inches_per_s * k,
                       turn_degrees_per_s=self.turn_degrees_per_s * k, min_pulse_s=self.min_pulse_s / k,
                       max_pulse_s=self.max_pulse_s / k, ranging_s=self.ranging_s / k,
                       link_down_s=self.link_down_s / k, time_scale=time_scale)

    @classmethod
    def from_mapping(cls, table: dict[str, Any]) -> Calibration:
        """From a ``[calibration]`` table; lists become tuples, unknown keys are rejected."""
        known = {f.name for f in fields(cls)}
        unknown = set(table) - known
        if unknown:
            raise CalibrationError(f"unknown calibration keys: {', '.join(sorted(unknown))}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
        if "sonars" in values:
            values["sonars"] = {**cls().sonars, **values["sonars"]}
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path) -> Calibration:
        """A robot TOML's ``[calibration]`` table, with ``[body] port`` and the ``[mapping]`` cell size.

        The rest of the file (team, ring, Zenoh) belongs to :mod:`collective.robot_config`.
        """
        try:
            with open(path, "rb") as f:
                document = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError) as err:
            raise CalibrationError(f"{path}: {err}") from err
        table = dict(document.get("calibration", {}))
        port = document.get("body", {}).get("port")
        if port:
            table["port"] = port
        mapping = document.get("mapping", {})
        if "cell_inches" in mapping:
            table["cell_inches"] = int(mapping["cell_inches"])
        if "sonar_range_ft" in mapping:
            table["sonar_range_inches"] = int(float(mapping["sonar_range_ft"]) * 12)
        try:
            return cls.from_mapping(table)
        except (CalibrationError, TypeError) as err:
            raise CalibrationError(f"{path}: {err}") from err
