"""Sensor and actuator management on a simulated body."""

import random

from collective.heading import Heading
from collective.mapping import MappingBoard, MappingConfig
from collective.mapping.actuation import ActuatorManagement
from collective.mapping.sensing import SensorManagement
from collective.sim.body import Physics, SimBody
from collective.sim.models import NOISE, NoiseModel
from collective.sim.world import parse_world

ROOM = """\
#######
#.....#
#..^..#
#.....#
#######
"""


def robot(noise: NoiseModel = NOISE["none"], text: str = ROOM):
    world = parse_world(text, "room", "room.world")
    physics = Physics(world)
    x, y, h = world.starts[0]
    physics.add(x, y, h)
    body = SimBody(physics, 0, noise, random.Random(7))
    board = MappingBoard(MappingConfig("r1", ["r1"], (x, y, h), world.cell_inches, world.sonar_range_inches))
    return physics, body, board


def test_sensor_management_puts_inches_cardinal_heading_and_light():
    _, body, board = robot()
    SensorManagement(body).run(board)
    bb = board.blackboard
    # Cell centre to a wall two cells away: 8 + 16 inches (front is north here).
    assert [bb.read(f"sonar/{s}") for s in ("front", "right", "back", "left")] == [24, 40, 24, 40]
    assert bb.read("heading") == "NORTH" and bb.read("compass") == 0.0
    assert all(isinstance(bb.read(f"light/{s}"), int) for s in ("front", "right", "back", "left"))


def test_zero_misreads_are_retried_a_bounded_number_of_times():
    _, body, board = robot(NoiseModel(sonar_zero_p=1.0))
    sensing = SensorManagement(body)
    sensing.run(board)
    assert board.blackboard.read("sonar/front") is None          # taken as no echo
    assert sensing.misreads == 4 * board.config.zero_retries        # and never more


def test_a_misread_then_a_good_reading_keeps_the_good_one():
    _, body, board = robot(NoiseModel(sonar_zero_p=0.5))
    sensing = SensorManagement(body)
    for _ in range(20):
        sensing.run(board)
        assert board.blackboard.read("sonar/front") in (None, 24)
    assert sensing.misreads > 0


def test_actuators_move_turn_and_track_the_pose():
    physics, body, board = robot()
    actuators = ActuatorManagement(body)
    SensorManagement(body).run(board)
    board.blackboard.put("motion", "forward")
    actuators.run(board)
    assert board.pose == (3, 1, Heading.NORTH) and physics.cells[0] == (3, 1)
    board.blackboard.put("motion", "right")
    actuators.run(board)
    assert board.pose == (3, 1, Heading.EAST) and physics.headings[0] is Heading.EAST
    assert board.blackboard.read("motion") is None
    assert board.blackboard.read("last_motion") == "right"
    assert (3, 2) in board.own_walked and (3, 1) in board.own_walked


def test_actuators_refuse_to_drive_into_a_full_cell_and_say_so():
    physics, body, board = robot()
    sensing, actuators = SensorManagement(body), ActuatorManagement(body)
    board.blackboard.put("motion", "forward")
    sensing.run(board)
    actuators.run(board)
    sensing.run(board)  # now one cell from the north wall: the front reads 8 inches
    board.blackboard.put("motion", "forward")
    actuators.run(board)
    assert physics.cells[0] == (3, 1)
    assert "refused to drive into the occupied cell (3, 0)" in board.blackboard.read("error")


def test_the_same_seed_gives_the_same_noisy_readings():
    def readings(seed):
        _, body, _ = robot(NOISE["realistic"])
        body.rng = random.Random(seed)
        return [body.sonar(s) for s in ("front", "right") * 20] + [round(body.compass(), 3)]
    assert readings(3) == readings(3)
    assert readings(3) != readings(4)


def test_sonar_sees_the_nearest_robot_on_its_line_as_robots_move():
    world = parse_world("\n".join(["." * 12] * 5), "open", "open")
    physics = Physics(world)
    for x, y, h in ((1, 2, Heading.EAST), (6, 2, Heading.WEST), (1, 0, Heading.SOUTH), (9, 4, Heading.NORTH)):
        physics.add(x, y, h)
    assert physics.cells_to_obstacle(0, Heading.EAST) == 5      # r2, five cells on
    assert physics.cells_to_obstacle(0, Heading.NORTH) == 2     # r3, two cells up
    assert physics.cells_to_obstacle(1, Heading.EAST) == 6      # the east wall
    assert physics.occupied((6, 2), besides=0) and not physics.occupied((6, 2), besides=1)
    physics.move(1, (6, 3))
    assert physics.cells_to_obstacle(0, Heading.EAST) == 11 and not physics.occupied((6, 2), besides=0)
    physics.move(3, (4, 2))
    assert physics.cells_to_obstacle(0, Heading.EAST) == 3 and physics.cells_to_obstacle(3, Heading.WEST) == 3
