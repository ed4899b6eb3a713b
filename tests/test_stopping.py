"""SIGTERM at any moment: every long-running command exits promptly and leaves no child.

Each command runs in a process group of its own; the whole group gets SIGTERM at a
moment spread over the run (start-up, mid-run, the final collection, after the report),
and must be gone, children included, within a bound. The bound is looser than the 2 s
the README promises, so a loaded machine does not fail the test; `collective bench`
does not time this, the test prints the slowest exit it saw.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from collective.sim.zenoh_team import free_endpoint
from team_harness import signalled

#: What the test allows; the README's promise (and what a quiet machine shows) is 2 s.
BOUND_S = 4.0


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def strike(args: list[str], at: float, stdin: int | None = subprocess.DEVNULL) -> tuple[float, bool, str]:
    """Start ``collective ARGS``, SIGTERM its group ``at`` seconds later; (exit seconds,
    children left, and, when it did not exit in time, every thread's traceback from its
    stderr: the group gets SIGABRT, which Python's fault handler answers with them)."""
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([sys.executable, "-m", "collective", *args], stdout=subprocess.DEVNULL,
                                stderr=err, stdin=stdin, start_new_session=True,
                                env={**os.environ, "PYTHONFAULTHANDLER": "1"})
        try:
            time.sleep(at)
            t0 = time.monotonic()
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                return 0.0, False, ""  # it had finished already: nothing to stop
            deadline = t0 + BOUND_S
            while proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            took = time.monotonic() - t0 if proc.poll() is not None else float("inf")
            while not _group_gone(proc.pid) and time.monotonic() < deadline + 1:
                time.sleep(0.02)  # children SIGTERMed with the group may take a moment more
            left = not _group_gone(proc.pid)
            if took == float("inf") or left:
                os.killpg(proc.pid, signal.SIGABRT)
                time.sleep(1.0)
            err.seek(0)
            return took, left, err.read().decode(errors="replace")[-6000:] if took == float("inf") or left else ""
        finally:
            if not _group_gone(proc.pid):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _late(results: list[tuple[float, float, bool, str]]) -> str:
    """The strikes that did not end in time, with what their processes were doing."""
    return "\n".join(f"SIGTERM at {at:.2f} s: exit {took:.2f} s, children left {left}\n{tail}"
                     for at, took, left, tail in results if took >= BOUND_S or left)


def test_sim_stops_within_its_bound_at_twenty_moments_around_the_end():
    args = ["sim", "--world", "office", "--robots", "2", "--noise", "none"]
    t0 = time.monotonic()
    ref = subprocess.run([sys.executable, "-m", "collective", *args, "--listen", free_endpoint()],
                         capture_output=True, text=True, timeout=120, start_new_session=True)
    total = time.monotonic() - t0
    assert ref.returncode == 0, ref.stderr
    moments = [total * (0.55 + 0.55 * i / 19) for i in range(20)]  # the last tenth, the collection, the report
    results = [(at, *strike([*args, "--listen", free_endpoint()], at)) for at in moments]
    slowest = max(took for _, took, _, _ in results)
    print(f"sim run {total:.2f} s; slowest exit after SIGTERM {slowest:.2f} s over {len(results)} moments")
    assert not _late(results), _late(results)


@pytest.mark.parametrize("command", ["world", "router", "emulate", "run", "run-brainstem"])
def test_serving_commands_stop_on_sigterm(command, tmp_path):
    endpoint = free_endpoint()
    procs: list[subprocess.Popen] = []
    if command == "world":
        args = ["world", "--world", "tabletop", "--listen", endpoint]
    elif command == "router":
        args = ["router", "--listen", endpoint]
    elif command == "emulate":
        args = ["brainstem", "emulate", "--world", "tabletop"]
    elif command == "run-brainstem":  # a robot driving an emulated BrainStem at life's pace: slow replies
        toml = tmp_path / "r1.toml"
        toml.write_text('robot = "r1"\n[team]\nname = "stems"\nmembers = ["r1"]\n'
                        f'[zenoh]\nlisten = ["{endpoint}"]\n'
                        '[body]\nkind = "brainstem"\nport = "brainstem://office?robot=1&noise=realistic"\n')
        args = ["run", "--config", str(toml)]
    else:  # a robot whose world is up and mapping with it
        procs.append(subprocess.Popen([sys.executable, "-m", "collective", "world", "--world", "tabletop",
                                       "--robots", "1", "--noise", "none", "--listen", endpoint],
                                      stdout=subprocess.DEVNULL, start_new_session=True))
        toml = tmp_path / "r1.toml"
        toml.write_text(f'robot = "r1"\n[team]\nname = "sim"\nmembers = ["r1"]\n'
                        f'[zenoh]\nlisten = ["tcp/127.0.0.1:0"]\nconnect = ["{endpoint}"]\n')
        args = ["run", "--config", str(toml)]
    try:
        for at in (0.3, 1.5, 3.0):
            took, left, tail = strike(args, at)
            assert took < BOUND_S and not left, (command, at, took, left, tail)
    finally:
        for p in procs:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


#: A second SIGINT that lands while the first one's handler holds the stop event's lock
#: (made certain here: the event's notify sends it), as Ctrl-C twice can.
SECOND_SIGNAL = """
import os, signal, sys, threading
from collective.stopping import Stop

stop = Stop.install()
stop.graceful = True


class Cond(threading.Condition):
    def notify_all(self):
        os.kill(os.getpid(), signal.SIGINT)
        super().notify_all()


stop.event._cond = Cond(threading.Lock())
os.kill(os.getpid(), signal.SIGINT)
print("stopping" if stop.wait(5) else "not told")
"""


#: A signal that lands while the main thread holds the stop event's own lock, as it does
#: for a few bytecodes inside every Event.wait (a world waiting out its run, say).
HELD_LOCK = """
import os, signal
from collective.stopping import Stop

stop = Stop.install()
stop.graceful = True
with stop.event._cond:
    os.kill(os.getpid(), signal.SIGTERM)  # its handler runs here, on this thread
print("stopping" if stop.wait(5) else "not told")
"""


def test_a_signal_landing_while_the_main_thread_holds_the_stop_event_s_lock_does_not_hang_it():
    run = subprocess.run([sys.executable, "-c", HELD_LOCK], capture_output=True, text=True, timeout=30,
                         start_new_session=True)
    assert run.returncode == 0 and run.stdout.strip() == "stopping", (run.returncode, run.stdout, run.stderr)


def test_a_second_signal_inside_the_first_ones_handler_does_not_hang_the_process():
    run = subprocess.run([sys.executable, "-c", SECOND_SIGNAL], capture_output=True, text=True, timeout=60,
                         start_new_session=True)
    assert run.returncode == 0 and run.stdout.strip() == "stopping", (run.returncode, run.stdout, run.stderr)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_sim_exits_with_128_plus_the_signal_and_says_so(sig):
    # One robot on a big map: several seconds of work, interrupted well before its end.
    code, out, err = signalled(["sim", "--transport", "local", "--world", "rooms:194:7:1", "--robots", "1",
                                "--noise", "none", "--json"], 1.5, sig, timeout=BOUND_S * 4)
    assert code == 128 + sig, (code, err[-500:])
    assert "interrupted at step" in err, err[-500:]
    report = json.loads(out)  # the report of what was done so far, and nothing else
    assert report["done"] == "interrupted" and report["steps"] > 0 and report["coverage"] < 1.0


def test_a_sim_interrupted_during_its_one_robot_run_prints_a_report_saying_the_team_never_started():
    code, out, err = signalled(["sim", "--transport", "local", "--world", "rooms:194:7:1", "--robots", "2",
                                "--noise", "none", "--solo", "--json"], 1.5, timeout=BOUND_S * 4)
    assert code == 128 + signal.SIGTERM, (code, err[-500:])
    assert "interrupted during the one-robot run" in err, err[-500:]
    report = json.loads(out)
    assert report["done"] == "interrupted" and report["steps"] == 0 and report["robot_steps"] == [0, 0]
    assert 0 < report["solo_steps"] < 15000 and report["world"] == "rooms-194-7-s1"


def test_an_interrupted_sim_shows_the_map_and_summary_of_what_was_done_and_writes_its_png(tmp_path):
    png = tmp_path / "so_far.png"
    code, out, err = signalled(["sim", "--transport", "local", "--world", "rooms:194:7:1", "--robots", "1",
                                "--noise", "none", "--png", str(png)], 1.5, timeout=BOUND_S * 4)
    assert code == 128 + signal.SIGTERM, (code, err[-500:])
    assert "interrupted at step" in err and "interrupted after" in out, (out[-500:], err[-500:])
    assert "#" in out and png.stat().st_size > 0  # the text map, and the picture


def test_a_sim_interrupted_while_its_world_is_made_prints_a_report_saying_the_team_never_started():
    # A world this big takes many seconds to generate: the signal comes before any robot.
    code, out, err = signalled(["sim", "--transport", "local", "--world", "rooms:1500:1:1", "--json"], 1.5,
                               timeout=BOUND_S * 4)
    assert code == 128 + signal.SIGTERM, (code, err[-500:])
    report = json.loads(out)
    assert report == {"world": "rooms:1500:1:1", "task": "mapping", "robots": 2, "seed": 1, "done": "interrupted",
                      "steps": 0, "robot_steps": [0, 0]}
    assert "Traceback" not in err, err[-500:]
    assert "interrupted before the team started (while 'rooms:1500:1:1' was made" in err, err[-500:]
