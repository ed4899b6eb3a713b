"""One mapping robot's control cycle (thesis ch. 5): its managers and behaviors in order."""

from __future__ import annotations

from collective.arbiter import Arbiter, Cycle, WinnerTakeAll
from collective.body import Body
from collective.mapping.actuation import ActuatorManagement, MotionSettling
from collective.mapping.board import MappingBoard
from collective.mapping.mapper import MapBuilder, Mapping
from collective.mapping.recognition import ObjectRecognition
from collective.mapping.sensing import SensorManagement


def mapping_cycle(body: Body, arbiter: Arbiter | None = None) -> Cycle[MappingBoard]:
    """The four behaviors of the mapping task over ``body``, after settling any motion an
    earlier cycle left unanswered."""
    actuators = ActuatorManagement(body)
    return Cycle(sensors=[MotionSettling(actuators), SensorManagement(body), MapBuilder()],
                 behaviors=[ObjectRecognition(), Mapping()],
                 actuators=[actuators],
                 arbiter=arbiter or WinnerTakeAll())
