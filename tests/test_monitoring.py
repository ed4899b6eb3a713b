"""Watching a real running team with the zenoh CLI and the project's msgpack decoder."""

import os
import json
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from collective.sim.team import SimOptions
from collective.sim.world import load_world
from collective.sim.zenoh_team import ZenohTeam, free_endpoint
from team_harness import held

ZENOH = Path(sys.executable).with_name("zenoh")
MOVINGAI = Path(os.environ["COLLECTIVE_MOVINGAI"])  # found by conftest.py


def zenoh_cli(endpoint: str, *command: str) -> list[str]:
    return [str(ZENOH), "--mode", "client", "--connect", endpoint,
            "--cfg", "scouting/multicast/enabled:false", *command]


def test_zenoh_cli_shows_a_live_team_readably():
    endpoint = free_endpoint()
    team = ZenohTeam(SimOptions(load_world(str(MOVINGAI / "room-32-32-4.map")), 2, 1, "realistic"), endpoint)
    # Held up until the liveliness has been asked: a mission that ends first (a loaded
    # machine, a quick map) would leave nobody alive to answer.
    with held(team) as runner:
        proc = subprocess.Popen(zenoh_cli(endpoint, "subscribe", "-k", "collective/sim/**", "--decoder", "msgpack",
                                          "--line", "{key} {value}"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [lines.put(line.rstrip("\n")) for line in proc.stdout], daemon=True).start()
        seen: list[str] = []
        alive: list[str] = []
        try:
            deadline = time.monotonic() + 60
            wanted = ("collective/sim/r1/bb/pose o=r1", "collective/sim/r2/bb/map/", "holder=", "taken ")
            while time.monotonic() < deadline and not all(any(w in s for s in seen) for w in wanted):
                try:
                    seen.append(lines.get(timeout=0.2))
                except queue.Empty:
                    if not runner.is_alive():
                        break
            if runner.is_alive():
                got = subprocess.run(zenoh_cli(endpoint, "liveliness", "get", "-k", "collective/sim/*/alive",
                                               "-t", "3"), capture_output=True, text=True, timeout=30)
                alive = sorted(json.loads(line)["key"] for line in got.stdout.splitlines())
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                _, err = proc.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
    assert all(any(w in s for s in seen) for w in wanted), seen[-20:]
    tile = next(s for s in seen if "/bb/map/" in s)
    assert "16x16" in tile and "unknown=" in tile and "full=" in tile
    assert "Decoder (msgpack) failed" not in err
    assert alive == ["collective/sim/r1/alive", "collective/sim/r2/alive"]
