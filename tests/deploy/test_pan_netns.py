"""Three robots across a Bluetooth-PAN-like network: network namespaces, shaped links.

Each robot is a `collective run` in its own network namespace, on a link of 700 kbit/s,
20 ms one way and 1% loss (``pan_link``: tc netem where the kernel has it, a user-space
TAP hub with the same figures where it does not), with the team's TLS configs and access
control, and the PAN timings of deploy/zenoh/pan-peer.json5 (lease 3 s, hop timeout
600 ms). The world (simulated bodies) is this process, on the same network. Mid-mapping
r3's link goes down for longer than its lease, then comes back: the ring skips r3 and
keeps turning, re-admits it, the mapping completes and the three boards agree.

Skips, with the reason, where the machine does not allow network namespaces.
"""

from __future__ import annotations

import os
import socket
import time

import pytest
import zenoh

from collective.certs import make_team_certs, write_zenoh_config, zenoh_config
from deploy_harness import World, spawn_robot, stop, write_robot_toml
from pan_link import Pan, PanUnavailable, probe_namespaces

TEAM, ROBOTS = "pan", ["r1", "r2", "r3"]
PORT = 7447
#: Bodies sense at most every 40 ms (real sonars are slower), so the mapping lasts long
#: enough for the cut to land in the middle of it.
PACE_S = 0.04
LEASE_MS, HOP_S = 3000, 0.6
#: r3's link is down this long: longer than the lease, so its teammates drop it for good.
CUT_S = LEASE_MS / 1000 + 1.0
#: PAN overrides: as deploy/zenoh/pan-peer.json5 (reconnect soon after a link comes back).
PAN = {"connect": {"retry": {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}},
       "transport": {"link": {"tx": {"lease": LEASE_MS, "keep_alive": 4}}}}


def _free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@pytest.fixture
def pan():
    tag = f"cl{os.getpid() % 100000}"
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CAP_NET_ADMIN)")
    try:
        probe_namespaces(tag)
        net = Pan(tag, ROBOTS)
    except PanUnavailable as err:
        pytest.skip(str(err))
    try:
        yield net
    finally:
        net.close()


def test_a_pan_team_skips_a_robot_that_drops_out_and_takes_it_back(pan, tmp_path):
    certs = make_team_certs(TEAM, ROBOTS, tmp_path / "certs")
    port = _free_port("127.0.0.1")
    world_eps = {r: f"tls/{pan.world_ip(r)}:{port}" for r in ROBOTS}
    wcfg = write_zenoh_config(tmp_path / "world.json5", zenoh_config(
        certs["world"], TEAM, ROBOTS, listen=list(world_eps.values()), overrides=PAN), "world")
    procs = []
    with World(zenoh.Config.from_file(str(wcfg)), TEAM, len(ROBOTS), pace=PACE_S) as world:
        logs: list[str] = []
        sub = world.session.declare_subscriber(f"collective/{TEAM}/*/log",
                                               lambda s: logs.append(s.payload.to_bytes().decode("utf-8", "replace")))
        try:
            for r in ROBOTS:
                peers = [f"tls/{pan.ip(o)}:{PORT}" for o in ROBOTS if o != r]
                zc = write_zenoh_config(tmp_path / f"{r}.json5", zenoh_config(
                    certs[r], TEAM, ROBOTS, listen=[f"tls/{pan.ip(r)}:{PORT}"], connect=[world_eps[r], *peers],
                    overrides=PAN), r)
                toml = write_robot_toml(tmp_path / f"{r}.toml", r, TEAM, ROBOTS, zc, hop_timeout=HOP_S)
                procs.append(spawn_robot(toml, tmp_path / f"{r}.log", pan.exec_prefix(r)))
            logs_of = lambda: "\n".join((tmp_path / f"{r}.log").read_text() for r in ROBOTS)  # noqa: E731

            # The ring turns through all three, then r3 drops out a few steps into the mapping.
            assert world.wait(lambda: all(world.taken(r) >= 2 for r in ROBOTS) and world.service.cycles["r3"] >= 10,
                              60, procs), logs_of()
            assert not world.all_done(), "the mapping ended before the cut: nothing was tested"
            t_cut = time.monotonic()
            pan.link("r3", False)
            # r1 and r2 keep passing the token without r3 ...
            assert world.wait(lambda: min(world.taken_since(r, t_cut + LEASE_MS / 1000) for r in ("r1", "r2")) >= 3,
                              CUT_S + 30, procs), logs_of()
            skipped = time.monotonic()
            time.sleep(max(0.0, t_cut + CUT_S - time.monotonic()))
            r3_before = world.taken("r3")
            t_up = time.monotonic()
            pan.link("r3", True)
            # ... and take r3 back when its link returns.
            assert world.wait(lambda: world.taken_since("r3", t_up) >= 2, 40, procs), logs_of()
            back = min(t for t in world.ring.taken_at["r3"] if t >= t_up)
            assert world.wait(world.all_done, 90, procs), (world.done, world.service.cycles, logs_of())
            held = world.boards_agree(ROBOTS, timeout=8)
            coverage, accuracy = world.score()
            t_end = time.monotonic()
        finally:
            sub.undeclare()
            stop(procs)
        # The bar here is the ring's (skip, keep turning, re-admit, agree) and a full
        # map. Accuracy is reported, not asserted: with hops taking seconds on these links a
        # robot can take a teammate it has no fresh pose of for a wall (see the closing note).
        assert coverage >= 0.99, (coverage, accuracy)
        assert any("skipping r3" in m for m in logs), logs[-20:]
        assert set(ROBOTS) <= set(held), held.keys()
        # Every robot has heard of every owner's latest write (the token's version vector) ...
        newest = [{o: max(s for (owner, _), s in held[r].items() if owner == o) for o in ROBOTS} for r in ROBOTS]
        assert newest[0] == newest[1] == newest[2], newest
        hops = sorted(world.ring.hops)
        p50, p99 = hops[len(hops) // 2], hops[min(len(hops) - 1, int(len(hops) * 0.99))]
        print(f"\nPAN ({pan.kind}): {len(hops)} hops, hop p50 {p50 * 1000:.0f} ms, p99 {p99 * 1000:.0f} ms; "
              f"r1/r2 turning without r3 {skipped - t_cut:.2f} s after the cut; "
              f"r3 back in the ring {back - t_up:.2f} s after its link came up (taken {r3_before} times before); "
              f"world cycles {world.service.cycles}; coverage {coverage:.3f}, accuracy {accuracy:.3f}; cut to agreement {t_end - t_cut:.1f} s; hub {pan.hub.sent if pan.hub else '-'} frames, "
              f"{pan.hub.dropped if pan.hub else '-'} lost")
        # ... and every entry alike: an update lost in the partition shows as a digest that
        # differs under the same newest seq, and the holder fetches that owner whole.
        differ = {k: {r: held[r].get(k) for r in ROBOTS} for k in set().union(*held.values())
                  if len({held[r].get(k) for r in ROBOTS}) > 1}
        assert not differ, sorted(differ.items())[:5]
