"""The BrainStem body drives the emulated robot cell by cell, checked against the world.

Every test here runs on virtual time, so positions are exact, whatever the machine's load.
"""

from __future__ import annotations

import random
from dataclasses import replace

import pytest

from collective.drivers.brainstem.body import BrainStemBody, signed_angle
from collective.drivers.brainstem.calibration import Calibration
from collective.drivers.brainstem.devices import Servo, ServoConfig
from collective.drivers.brainstem.emulator import Drive
from collective.drivers.brainstem.errors import ParameterError
from collective.heading import Heading, step
from collective.sim.body import SimBody
from collective.sim.models import NOISE


def test_a_pulse_on_virtual_time_lasts_exactly_as_long_as_the_host_slept(virtual_rig) -> None:
    right, left = Servo(virtual_rig.link, 0), Servo(virtual_rig.link, 1)
    physics = virtual_rig.physics

    def x() -> float:
        return physics.cells[0][0] * physics.world.cell_inches + physics.offsets[0][0]

    for seconds in (0.25, 1.5):      # 1.5 s spans a heartbeat, which the host answers mid-pulse
        x0 = x()
        right.set(118)
        left.set(138)
        virtual_rig.link.clock.sleep(seconds)
        right.set(128)
        left.set(128)
        virtual_rig.link.clock.sleep(0.5)   # stopped: time passes, the robot stays put
        moved = x0 - x()   # robot 1 faces west
        assert moved == pytest.approx(10 * Drive().inches_per_s_per_step * seconds)
    assert virtual_rig.stem.link_up and virtual_rig.stem.heartbeats_answered >= 1


def test_forward_on_the_front_anchor_ends_in_the_middle_of_the_next_cell(virtual_rig) -> None:
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    result = body.forward("front")
    assert result.ok, result.detail
    assert virtual_rig.physics.cells[0] == (2, 3)
    ox, _ = virtual_rig.physics.offsets[0]
    assert abs(ox) <= virtual_rig.calibration.anchor_tolerance_inches + 2
    assert all(s.position == 128 for s in virtual_rig.stem.servos[:2])   # stopped afterwards


def test_turns_follow_the_compass_and_snap_the_cardinal_heading(virtual_rig) -> None:
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    assert body.turn(1).ok
    assert virtual_rig.physics.headings[0] is Heading.NORTH
    assert abs(signed_angle(body.compass(), 0.0)) <= virtual_rig.calibration.turn_tolerance_degrees
    assert body.turn(-1).ok and body.turn(-1).ok
    assert virtual_rig.physics.headings[0] is Heading.SOUTH
    assert virtual_rig.physics.cells[0] == (3, 3)


def test_forward_on_the_back_anchor_and_without_one(virtual_rig) -> None:
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    assert body.turn(1).ok                     # face north: wall two cells ahead, the table edge behind
    assert body.forward("back").ok
    assert virtual_rig.physics.cells[0] == (3, 2)
    assert body.forward(None).ok               # picks whichever anchor is in range
    assert virtual_rig.physics.cells[0] == (3, 1)


@pytest.mark.parametrize("max_pulses", [3, 5, 6, 8, 9, 12])
def test_a_forward_succeeds_exactly_when_the_robot_ends_in_the_next_cell(make_rig, max_pulses: int) -> None:
    # 1.5 in per pulse: the robot crosses into the next cell after six pulses and reaches
    # its middle after ten, so a forward cut short at six to nine pulses has left its cell.
    # The mapping task moves the robot's pose exactly when the forward succeeds.
    cal = Calibration(max_pulse_s=0.25, max_pulses=max_pulses)
    rig = make_rig(virtual=True, calibration=cal)
    result = BrainStemBody(rig.link, cal).forward("front")
    assert result.ok == (rig.physics.cells[0] == (2, 3)), (result, rig.physics.offsets[0])
    assert rig.physics.cells[0] in ((3, 3), (2, 3))


def test_a_forward_after_a_forward_does_not_chain_on_an_anchor_that_moved(virtual_rig) -> None:
    # Robot 1 anchors on its teammate behind it, which then follows it by a cell: chaining
    # on the last goal would aim two cells on, into the wall, and fail a cell further on.
    physics = virtual_rig.physics
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    assert body.forward("back").ok and physics.cells[0] == (2, 3)
    mate = SimBody(physics, 1, NOISE["none"], random.Random(1))
    assert mate.turn(1).ok and mate.turn(1).ok and mate.forward("front").ok
    assert physics.cells[1] == (3, 3) and body.sonar("back") == 8
    result = body.forward("back")
    assert result.ok and physics.cells[0] == (1, 3), (result, physics.cells[0], physics.offsets[0])


@pytest.mark.parametrize("seed", [6, 11, 19, 29])
def test_driving_up_and_down_the_office_hallway_every_forward_result_tells_where_the_robot_is(make_rig,
                                                                                             seed: int) -> None:
    # Realistic noise, a 28-cell hallway: anchors far down it read a few inches off, and
    # near the sonar's 240 in they read short (what lies past the edge reads as nothing).
    # The seeds are among the first 40 whose runs, before anchors near the edge were
    # avoided and far ones read five times, ended a forward two cells on or none.
    rig = make_rig(virtual=True, world="office", noise="realistic", seed=seed,
                   calibration=Calibration(reply_timeout_s=1.0))
    physics, body, choices = rig.physics, BrainStemBody(rig.link, rig.calibration), random.Random(seed)
    assert body.turn(1).ok and physics.headings[0] is Heading.EAST
    wrong = []
    for _ in range(60):
        cell, heading = physics.cells[0], physics.headings[0]
        if physics.world.is_blocked(*step(cell, heading)) or choices.random() < 0.15:
            body.turn(1)
            body.turn(1)
            continue
        result = body.forward(choices.choice(["front", "back", None]))
        if physics.cells[0] != (step(cell, heading) if result.ok else cell):
            wrong.append((cell, physics.cells[0], result))
    assert not wrong


def test_a_robot_facing_a_wall_refuses_to_drive(virtual_rig) -> None:
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    assert body.turn(-1).ok                    # face south: the wall is adjacent
    result = body.forward("front")
    assert not result.ok and "occupied" in result.detail
    assert virtual_rig.physics.cells[0] == (3, 3)


def test_treads_that_do_not_move_end_the_motion_after_a_bounded_number_of_pulses(virtual_rig) -> None:
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    for index in (0, 1):
        Servo(virtual_rig.link, index).set_config(ServoConfig(enabled=False))
    result = body.forward("front")
    assert not result.ok and "no progress" in result.detail
    assert result.pulses <= virtual_rig.calibration.max_pulses
    turn = body.turn(1)
    assert not turn.ok and turn.pulses <= virtual_rig.calibration.max_pulses


def test_sense_reads_four_sonars_light_and_compass(virtual_rig) -> None:
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    ranges, bearing = body.sense()
    assert ranges == {"front": 40, "right": 40, "back": 8, "left": 8}
    assert bearing == 270.0
    sent = virtual_rig.link.stats.sent
    assert body.light("front") == body._light["front"]
    assert virtual_rig.link.stats.sent == sent          # light comes with the ranging, no extra bytes


def test_readings_are_handed_out_from_the_robot_s_middle(virtual_rig) -> None:
    """A sonar face 3 inches out from the middle: every reading the mapping gets is 3 more."""
    plain = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    inset = BrainStemBody(virtual_rig.link, replace(virtual_rig.calibration, sonar_offset_inches=3.0))
    ranges, _ = inset.sense()
    assert ranges == {"front": 43, "right": 43, "back": 11, "left": 11}
    assert inset.sonar("back") == plain.sonar("back") + 3 == 11


@pytest.mark.parametrize("call", [lambda b: b.sonar("up"), lambda b: b.forward("left"), lambda b: b.turn(2)])
def test_the_body_rejects_bad_requests(virtual_rig, call) -> None:
    with pytest.raises(ParameterError):
        call(BrainStemBody(virtual_rig.link, virtual_rig.calibration))
