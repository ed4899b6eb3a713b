"""Every injected fault gives its typed error (or is ridden out by a retry), never a hang."""

from __future__ import annotations

import time

import pytest

from collective.drivers.brainstem.body import BrainStemBody
from collective.drivers.brainstem.devices import Cmps03, Servo, Srf08
from collective.drivers.brainstem.errors import BadLengthError, LinkDownError, NotFoundError
from collective.drivers.brainstem.link import Link, LinkConfig


def front(rig) -> Srf08:
    return Srf08(rig.link, 0xE6, rig.calibration.ranging_s, rig.calibration.byte_s)


def test_a_device_that_does_not_ack_is_not_found(virtual_rig) -> None:
    virtual_rig.stem.faults.no_ack = {0xE6, 0xC0}
    with pytest.raises(NotFoundError):
        front(virtual_rig).range()
    with pytest.raises(NotFoundError):
        Cmps03(virtual_rig.link).bearing()
    virtual_rig.stem.faults.no_ack = set()
    assert front(virtual_rig).range().range == 40   # and the line is still in step afterwards


@pytest.mark.parametrize("fault", ["garble", "truncate"])
def test_one_bad_reply_is_retried_and_a_persistent_one_is_a_bad_length(virtual_rig, fault: str) -> None:
    # On virtual time no heartbeat can land right behind the cut-short reply: on the wall
    # clock one sometimes does, and its first byte then completes the reply (no checksum).
    setattr(virtual_rig.stem.faults, fault, 1)
    assert Cmps03(virtual_rig.link).bearing() == 270.0
    assert virtual_rig.link.stats.retries >= 1
    setattr(virtual_rig.stem.faults, fault, 1000)
    with pytest.raises(BadLengthError):
        Cmps03(virtual_rig.link).bearing()
    setattr(virtual_rig.stem.faults, fault, 0)
    time.sleep(0.05)   # let the last mangled bytes drain
    assert Cmps03(virtual_rig.link).bearing() == 270.0


def test_a_dropped_heartbeat_does_not_take_the_link_down(rig) -> None:
    seen = rig.stem.heartbeats_sent
    rig.stem.faults.drop_heartbeats = 1
    deadline = time.monotonic() + 2.0
    while rig.stem.heartbeats_sent < seen + 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rig.stem.faults.drop_heartbeats == 0
    assert rig.link.alive and rig.stem.link_up
    assert Cmps03(rig.link).bearing() == 270.0


def test_a_zero_misread_is_read_again_by_the_body(virtual_rig) -> None:
    virtual_rig.stem.faults.sonar_zero = {0xE6: 1}
    assert front(virtual_rig).range().range == 0
    virtual_rig.stem.faults.sonar_zero = {0xE6: 2}
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    assert body._steady_range("front") == 40
    assert body.misreads == 2


def test_a_dead_link_raises_link_down_within_its_bound(rig) -> None:
    rig.stem.faults.dead = True
    time.sleep(rig.calibration.link_down_s)
    started = time.monotonic()
    with pytest.raises(LinkDownError):
        Cmps03(rig.link).bearing()
    assert not rig.link.alive
    bound = (rig.calibration.retries + 1) * rig.calibration.reply_timeout_s + 1.0
    assert time.monotonic() - started < bound   # bounded by design, not a speed goal


def test_a_body_on_a_dead_link_raises_instead_of_driving_blind(rig) -> None:
    body = BrainStemBody(rig.link, rig.calibration)
    rig.stem.faults.dead = True
    time.sleep(rig.calibration.link_down_s)
    with pytest.raises(LinkDownError):
        body.forward("front")


def test_when_the_host_goes_away_the_stem_stops_the_treads(rig) -> None:
    Servo(rig.link, 0).set(118)
    Servo(rig.link, 1).set(138)
    assert Servo(rig.link, 1).position() == 138
    rig.link.close()
    deadline = time.monotonic() + 2.0
    while rig.stem.link_up and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not rig.stem.link_up
    assert [s.position for s in rig.stem.servos[:2]] == [128, 128]
    rig.link = Link.open(rig.server.paths[0], rig.calibration.link_config())   # for the fixture to close


def test_the_url_handler_serves_the_same_bytes_and_faults() -> None:
    config = LinkConfig(reply_timeout_s=0.1, flush_quiet_s=0.02)
    with Link.open("brainstem://tabletop?robot=2&heartbeat=0.05&scale=20&noack=E6", config) as link:
        link.resync()
        assert Cmps03(link).bearing() == 90.0
        with pytest.raises(NotFoundError):
            Srf08(link, 0xE6).revision()
        assert Srf08(link, 0xE4, ranging_s=0.005).range().range == 40   # robot 2 faces east; left is north
        assert link.stats.heartbeats >= 1


def test_a_stem_no_host_has_spoken_to_yet_waits_quietly_and_warns_once_one_goes(caplog) -> None:
    import logging

    from collective.drivers.brainstem.codec import Packet
    from collective.drivers.brainstem.emulator import team_stems, world_physics
    from collective.sim.models import NOISE
    from collective.sim.world import load_world

    stem = team_stems(world_physics(load_world("tabletop")), NOISE["none"], 1)[0]
    with caplog.at_level(logging.INFO, logger="collective.drivers.brainstem.emulator"):
        stem.poll(2.5)  # heartbeats at 1 s and 2 s, nobody to echo them
        assert not stem.link_up
        waiting = [r for r in caplog.records if "heartbeat unanswered" in r.getMessage()]
        assert [r.levelno for r in waiting] == [logging.INFO], waiting
        caplog.clear()
        stem.link_up = True  # a host came, spoke, and went
        stem.receive(Packet(stem.config.router, bytes((18, 0))).encode(), 2.6)
        stem.poll(4.5)
        gone = [r for r in caplog.records if "heartbeat unanswered" in r.getMessage()]
    assert stem.commands_heard == 1 and [r.levelno for r in gone] == [logging.WARNING], gone
