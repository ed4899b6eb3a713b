"""A robot's intake under attack, with real robot processes: a flood, and a forger.

Without access control (the `collective certs` configs refuse both at the link), a rogue
session on the team's key space can flood it, or put well-formed entries under another
robot's name with a huge seq so that teammates would keep them over the owner's.
"""

from __future__ import annotations

import time
from pathlib import Path

import msgpack

from collective.bench import pockets_world
from collective.sim.team import SimOptions
from collective.sim.zenoh_team import ZenohTeam, free_endpoint
from collective.transport.codec import decode
from collective.transport.config import ZenohSettings
from collective.transport.keys import TeamKeys
from collective.transport.link import TeamLink, open_session
from team_harness import held

KEYS = TeamKeys("sim")
#: The flood test's bound on a robot's resident memory growth.
FLOOD_RSS_BOUND_MB = 60.0
FLOOD = 1_000_000


class IdleTeam:
    """Robots boxed in a cell each (they finish at once): a ring turning with nothing else to do."""

    def __init__(self, robots: int) -> None:
        self.endpoint = free_endpoint()
        self.team = ZenohTeam(SimOptions(pockets_world(robots), robots, 1, "none", max_steps=10 ** 6), self.endpoint)
        self._held = held(self.team, lambda: len(self.team.ring.taken_at) == len(self.team.names))

    def __enter__(self) -> ZenohTeam:
        self._held.__enter__()
        assert len(self.team.ring.taken_at) == len(self.team.names), "the ring never went round"
        return self.team

    def __exit__(self, *exc: object) -> None:
        self._held.__exit__(*exc)


def _turns_since(team: ZenohTeam, robot: str, t: float) -> int:
    return sum(1 for x in team.ring.taken_at.get(robot, []) if x > t)


def _rss_mb(pid: int) -> float:
    status = Path(f"/proc/{pid}/status").read_text()
    return next(int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:")) / 1024


def test_a_million_samples_leave_a_robots_memory_bounded_and_its_ring_turning():
    with IdleTeam(2) as team:
        pid = team.procs["r1"].pid
        before = _rss_mb(pid)
        junk = msgpack.packb({"v": "junk", "o": "r9", "s": 1, "t": 1.0})
        with open_session(ZenohSettings(mode="client", connect=[team.listen])) as rogue:
            t0 = time.monotonic()
            deadline = t0 + 120  # bounded in count and in time
            sent, peak = 0, before
            for i in range(FLOOD):
                # Non-members' entries and garbage on a member's board, round robin.
                rogue.put(f"collective/sim/r9/bb/junk/{i % 1000}" if i % 2 else "collective/sim/r2/bb/x", junk)
                sent += 1
                if i % 50_000 == 0:
                    peak = max(peak, _rss_mb(pid))
                    if time.monotonic() > deadline:
                        break
            flood_s = time.monotonic() - t0
        t1 = time.monotonic()
        while time.monotonic() < t1 + 10 and _turns_since(team, "r1", t1) < 3:
            time.sleep(0.05)
        peak = max(peak, _rss_mb(pid))
        turns_during = _turns_since(team, "r1", t0) - _turns_since(team, "r1", t1)
        print(f"flood: {sent} samples in {flood_s:.1f} s; r1 RSS {before:.0f} MB -> peak {peak:.0f} MB; "
              f"r1 took the token {turns_during} times during it")
        assert sent >= FLOOD // 2
        assert peak - before < FLOOD_RSS_BOUND_MB, (before, peak)
        assert _turns_since(team, "r1", t1) >= 3  # the ring kept (or got back to) turning
        assert team.procs["r1"].poll() is None and team.procs["r2"].poll() is None


def test_an_entry_forged_under_a_robots_name_is_corrected_on_every_board_within_two_rotations():
    with IdleTeam(3) as team:
        with open_session(ZenohSettings(mode="client", connect=[team.listen])) as rogue:
            link = TeamLink(rogue, KEYS, lambda s: None, watch=())
            # A well-formed pose for r1 with a seq far above anything r1 has written.
            forged = msgpack.packb({"v": [0, 0, 0], "o": "r1", "s": 10 ** 12, "t": time.time()})
            t0 = time.monotonic()
            rogue.put(KEYS.entry("r1", "pose"), forged)
            # Two rotations: every robot has taken the token twice since.
            deadline = t0 + 30
            while time.monotonic() < deadline and min(_turns_since(team, r, t0) for r in team.names) < 2:
                time.sleep(0.01)
            assert min(_turns_since(team, r, t0) for r in team.names) >= 2
            held = {}
            for key, payload, responder in link.fetch_from(KEYS.entry("r1", "pose"), timeout=2.0):
                wire = decode(payload)
                held[responder] = (wire["s"], wire["v"])
            link.close()
        assert set(held) == set(team.names), held
        true_pose = list(team.world.physics.cells[0]) + [int(team.world.physics.headings[0])]
        for responder, (seq, value) in held.items():
            assert seq > 10 ** 12 and value == true_pose, (responder, seq, value)
