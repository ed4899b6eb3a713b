"""Typed errors in place of the SDK's error codes."""

from __future__ import annotations

from collective.body import BodyError, BodyInterrupted


class BrainStemError(BodyError):
    """Anything that went wrong talking to a BrainStem network."""


class ParameterError(BrainStemError, ValueError):
    """A caller asked for something the hardware cannot do (bad index, range, address)."""


class CalibrationError(ParameterError):
    """A robot's ``[calibration]`` table is wrong: bad input from its TOML, not a hardware fault."""


class PortError(BrainStemError):
    """The serial port cannot be opened: no such device, not a URL pyserial knows, or busy."""


class NotFoundError(BrainStemError):
    """Nobody answered at an address: an IIC write went unacknowledged, or a read came back empty."""


class ReplyTimeoutError(BrainStemError, TimeoutError):
    """A reply did not arrive in time, after every retry."""


class BadLengthError(BrainStemError):
    """A reply arrived with the wrong length or shape (garbled or truncated on the way)."""


class BadReplyError(BrainStemError):
    """A reply was well formed but its value is impossible for the device (e.g. a bearing over 359.9)."""


class LinkDownError(BrainStemError):
    """The stem has gone silent: no replies and no heartbeats for longer than the link allows."""


class MotionError(BrainStemError):
    """A motion made no progress the sensors could see, within its bounded number of pulses."""


class BodyStopped(BrainStemError, BodyInterrupted):
    """The body was interrupted (the robot is stopping): nothing more is sent or waited for."""
