"""A body that fails, in a real robot process: a BrainStem stem that stops answering.

The robot drives an emulated stem through pyserial (a ``brainstem://`` URL) that falls
silent after a number of commands. The body's errors are counted and logged; once the
robot gives its body up it says so on its board and its log key and drops its
liveliness, so its teammate skips it at once rather than after a hop timeout.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import msgpack
import pytest

from collective.sim.zenoh_team import free_endpoint
from collective.transport.config import DEFAULT_LEASE_MS, ZenohSettings
from collective.transport.keys import TeamKeys
from collective.transport.link import TeamLink, open_session
from collective.transport.monitoring import hear_team

KEYS = TeamKeys("stems")


def _toml(name: str, port: str, listen: str, connect: str) -> str:
    return (f'robot = "{name}"\n[team]\nname = "stems"\nmembers = ["r1", "r2"]\n'
            f'[start]\nx = {1 if name == "r1" else 2}\ny = 1\nheading = "north"\n'
            f'[zenoh]\nlisten = ["{listen}"]\nconnect = [{connect}]\n'
            f'[body]\nkind = "brainstem"\nport = "{port}"\n'
            f'[calibration]\ntime_scale = 20.0\nreply_timeout_s = 0.2\n')


def test_a_stem_that_stops_answering_leaves_the_ring_at_once_and_says_why(tmp_path):
    a, b = free_endpoint(), free_endpoint()
    robots = {
        "r1": _toml("r1", "brainstem://tabletop?robot=1&scale=20&mute_after=60", a, ""),
        "r2": _toml("r2", "brainstem://tabletop?robot=2&scale=20", b, f'"{a}"'),
    }
    events: list[tuple[float, str, str, bytes]] = []
    lock = threading.Lock()

    def heard(kind: str, key: str, payload: bytes) -> None:
        with lock:
            events.append((time.monotonic(), kind, key, payload))

    procs = []
    with open_session(ZenohSettings(mode="peer", connect=[a, b])) as watcher:
        hear_team(watcher, KEYS, heard)
        try:
            for name, text in robots.items():
                (tmp_path / f"{name}.toml").write_text(text)
                with open(tmp_path / f"{name}.log", "w") as log:
                    procs.append(subprocess.Popen([sys.executable, "-m", "collective", "run", "--config",
                                                   str(tmp_path / f"{name}.toml")], stdout=log,
                                                  stderr=subprocess.STDOUT, start_new_session=True))
            deadline = time.monotonic() + 90

            def fault_said() -> float | None:
                with lock:
                    return next((t for t, k, key, p in events if key == KEYS.log("r1") and
                                 b"body faulted" in p), None)

            while time.monotonic() < deadline and fault_said() is None:
                time.sleep(0.05)
            t_fault = fault_said()
            assert t_fault is not None, (tmp_path / "r1.log").read_text()[-2000:]

            def r1_gone() -> float | None:
                with lock:
                    return next((t for t, k, key, _ in events if k == "gone" and key == KEYS.alive("r1")), None)

            # The robot leaves the ring itself, while its process lives on: its token goes
            # as it says why (the two may be heard in either order), sooner than a lease
            # would let a hung robot linger (it usually takes milliseconds; the bound
            # allows for a loaded machine).
            while time.monotonic() < t_fault + DEFAULT_LEASE_MS / 1000 and r1_gone() is None:
                time.sleep(0.02)
            gone = r1_gone()
            assert gone is not None, "r1 stayed in the ring after its body faulted"
            print(f"r1's fault said to its liveliness gone: {1000 * (gone - t_fault):.1f} ms")
            assert abs(gone - t_fault) < DEFAULT_LEASE_MS / 1000, (gone - t_fault)
            # r2 goes on alone, and its board holds r1's fault (from r1's last put or a fetch).
            link = TeamLink(watcher, KEYS, lambda s: None, watch=())
            held = []
            while time.monotonic() < t_fault + 10 and not held:
                held = [r for r in link.fetch_from(KEYS.entry("r1", "fault"), 1.0) if r[2] == "r2"]
                time.sleep(0.1)
            link.close()
            t_stop = time.monotonic()
        finally:
            for p in procs:
                if p.poll() is None:
                    os.killpg(p.pid, signal.SIGTERM)
            for p in procs:
                p.wait(timeout=15)
    with lock:
        fault = [msgpack.unpackb(p) for t, k, key, p in events if key == KEYS.entry("r1", "fault")]
        r2_gone = any(k == "gone" and key == KEYS.alive("r2") for t, k, key, _ in events if t < t_stop)
    log = (tmp_path / "r1.log").read_text()
    assert "body failure 1 in a row" in log and "body failure 3 in a row" in log, log[-2000:]
    assert fault and fault[-1]["v"].split(":")[0] in ("ReplyTimeoutError", "LinkDownError"), fault
    assert held and not r2_gone, (held, r2_gone)
    assert procs[0].returncode == 0  # it kept serving its board until told to stop, then stopped cleanly


def test_a_stem_that_never_answers_is_a_one_line_error_about_the_stem(tmp_path):
    # pyserial's loop:// hands the robot its own packets back: no stem ever replies.
    (tmp_path / "r1.toml").write_text(_toml("r1", "loop://", free_endpoint(), ""))
    run = subprocess.run([sys.executable, "-m", "collective", "run", "--config", str(tmp_path / "r1.toml")],
                         capture_output=True, text=True, timeout=60, start_new_session=True)
    assert run.returncode == 2 and run.stderr.strip().count("\n") == 0, run.stderr
    assert "r1's body does not answer" in run.stderr and "is the BrainStem on loop:// powered" in run.stderr
    assert "collective world" not in run.stderr  # the hint for a simulated body is not this one's


@pytest.mark.parametrize("port, calibration, said", [
    ("PORT", "", "r1: cannot open the serial port {port}: [Errno 2] could not open port"),
    ("xx://foo", "", "r1: cannot open the serial port xx://foo: invalid URL, protocol 'xx' not known"),
    ("loop://", 'baud = "fast"\n', "r1.toml: [calibration] baud must be a whole number"),
    ("loop://", "forward = [300, 140]\n", "r1.toml: [calibration] forward must be [right, left]"),
    ("loop://", "sonars = { right = 0xE0, back = 0xE0 }\n",
     "r1.toml: [calibration] the four sonars and the compass need an IIC address each"),
])
def test_a_port_that_cannot_open_or_a_wrong_calibration_is_a_one_line_error_about_the_config(
        tmp_path, port, calibration, said):
    port = port.replace("PORT", str(tmp_path / "ttyNOPE"))
    (tmp_path / "r1.toml").write_text(_toml("r1", port, free_endpoint(), "") + calibration)  # [calibration] keys
    run = subprocess.run([sys.executable, "-m", "collective", "run", "--config", str(tmp_path / "r1.toml")],
                         capture_output=True, text=True, timeout=60, start_new_session=True)
    assert run.returncode == 2 and run.stderr.strip().count("\n") == 0, run.stderr
    assert said.format(port=port) in run.stderr and "powered and cabled" not in run.stderr, run.stderr
