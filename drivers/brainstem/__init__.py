"""Acroname BrainStem GP 1.0 + Moto 1.0 drivers, and a byte-level emulator of them.

Layers, bottom up: :mod:`.codec` (pure packet codec), :mod:`.link` (pyserial, a reader
thread answering heartbeats, timeouts and bounded retries), :mod:`.devices` (SRF08,
CMPS03, servo outputs), :mod:`.body` (the mapping task's Body on those drivers). The
emulator (:mod:`.emulator`, served on a pty by :mod:`.ptyserver` or in-process through the
``brainstem://`` pyserial URL handler) answers the same bytes from the simulator's world.
"""

from collective.drivers.brainstem.errors import (BadLengthError, BadReplyError, BodyStopped, BrainStemError,
                                                 LinkDownError, MotionError, NotFoundError,
                                                 ParameterError, ReplyTimeoutError)

__all__ = ["BadLengthError", "BadReplyError", "BodyStopped", "BrainStemError", "LinkDownError", "MotionError",
           "NotFoundError", "ParameterError", "ReplyTimeoutError"]
