"""`collective watch` in a real terminal (tmux) beside a running team."""

import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import pytest

from collective.sim.team import SimOptions
from collective.sim.world import load_world
from collective.sim.zenoh_team import ZenohTeam, free_endpoint
from collective.tasks import load_task
from team_harness import held

MOVINGAI = Path(os.environ["COLLECTIVE_MOVINGAI"])  # found by conftest.py


def _map_rows(pane: str) -> list[str]:
    return [line for line in pane.splitlines() if line.count("#") >= 5]


def _robot_lines(pane: str) -> dict[str, str]:
    return {line.split()[0]: line for line in pane.splitlines() if line[:2] in ("r1", "r2")}


def _drawn(pane: str) -> bool:
    """Whether the view shows what the test asks of it: the map, the token, both robots alive
    (a frame drawn before r2 was heard from shows r1 alone)."""
    lines = _robot_lines(pane)
    return len(_map_rows(pane)) >= 5 and "token: r" in pane and set(lines) == {"r1", "r2"} \
        and all(" yes " in line for line in lines.values())


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
def test_watch_draws_the_team_in_a_terminal():
    endpoint = free_endpoint()
    team = ZenohTeam(SimOptions(load_world(str(MOVINGAI / "room-32-32-4.map")), 2, 1, "realistic"), endpoint)
    runner = threading.Thread(target=team.run)
    runner.start()
    name = f"watch-{uuid.uuid4().hex[:8]}"
    png = Path(tempfile.mkdtemp()) / "live.png"
    command = f"{sys.executable} -m collective watch --connect {endpoint} --rate 5 --seconds 60 --png {png}"
    subprocess.run(["tmux", "new-session", "-d", "-s", name, "-x", "120", "-y", "60", command], check=True)
    pane = ""
    try:
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline:
            time.sleep(0.5)
            pane = subprocess.run(["tmux", "capture-pane", "-p", "-t", name], capture_output=True,
                                  text=True).stdout
            if _drawn(pane):
                break
        # Ctrl-C, as a person would: the view stops and leaves its picture behind.
        subprocess.run(["tmux", "send-keys", "-t", name, "C-c"], check=True)
        deadline = time.monotonic() + 15
        while not (png.exists() and png.stat().st_size > 500) and time.monotonic() < deadline:
            time.sleep(0.2)  # (written as the view leaves: wait for the whole file)
    finally:
        subprocess.run(["tmux", "kill-session", "-t", name], capture_output=True)
        runner.join(timeout=120)
    assert png.exists() and png.stat().st_size > 500
    rows = _map_rows(pane)
    assert len(rows) >= 5, pane          # the map, drawn
    assert any(c in pane for c in "^>v<"), pane   # robots on it
    assert "token: r" in pane, pane      # who holds the token
    lines = _robot_lines(pane)
    assert set(lines) == {"r1", "r2"}, pane
    assert all(" yes " in line for line in lines.values()), pane
    assert any("recognition" in line or "mapping" in line for line in lines.values()), pane


def test_watch_into_a_file_writes_the_state_once_as_plain_text():
    endpoint = free_endpoint()
    team = ZenohTeam(SimOptions(load_world(str(MOVINGAI / "room-32-32-4.map")), 2, 1, "realistic"), endpoint)
    # The team is held up, and the watch starts once every robot has had a few turns (so has
    # put map tiles out): its one frame then has a map to draw, however loaded the machine.
    with held(team, lambda: min(team.ring.taken.get(n, 0) for n in team.names) >= 3):
        watch = subprocess.Popen([sys.executable, "-m", "collective", "watch", "--connect", endpoint,
                                  "--seconds", "4"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 start_new_session=True)
        try:
            out, err = watch.communicate(timeout=60)
        finally:
            if watch.poll() is None:
                os.killpg(watch.pid, 9)
                watch.wait()
    assert watch.returncode == 0, err
    assert "\x1b" not in out  # no terminal codes in a file
    assert out.count("token: ") == 1 and sum(line.count("#") >= 5 for line in out.splitlines()) >= 5, out


def test_watch_into_a_pipe_with_nothing_answering_still_writes_the_view_once():
    run = subprocess.run([sys.executable, "-m", "collective", "watch", "--connect", free_endpoint(), "--seconds", "1"],
                         capture_output=True, text=True, timeout=60, start_new_session=True)
    assert run.returncode == 0 and "nothing answers there yet" in run.stderr, run.stderr
    assert run.stdout.count("token: - ") == 1 and "samples: 0" in run.stdout, run.stdout
    png = Path(tempfile.mkdtemp()) / "w.png"
    run = subprocess.run([sys.executable, "-m", "collective", "watch", "--connect", free_endpoint(), "--seconds", "1",
                          "--png", str(png)], capture_output=True, text=True, timeout=60, start_new_session=True)
    assert run.returncode == 1 and f"no picture written to {png}: nothing answered" in run.stderr, run.stderr
    assert not png.exists()


def test_watch_of_a_team_nobody_runs_there_says_it_heard_nothing_of_it():
    endpoint = free_endpoint()
    team = ZenohTeam(SimOptions(load_world("office"), 2, 1, "none"), endpoint)
    with held(team, lambda: min(team.ring.taken.get(n, 0) for n in team.names) >= 1):
        run = subprocess.run([sys.executable, "-m", "collective", "watch", "--connect", endpoint, "--team", "nobody",
                              "--seconds", "2"], capture_output=True, text=True, timeout=60, start_new_session=True)
    assert run.returncode == 0 and "samples: 0" in run.stdout, run.stdout
    assert "heard no sample of team 'nobody': is that the team's name?" in run.stderr, run.stderr


def test_the_view_says_the_latest_rejection_and_suggests_the_task_when_no_path_of_its_schema_covers_it():
    from collective.blackboard import Entry
    from collective.monitor import view_text
    from collective.observer import TeamObserver

    observer = TeamObserver("lab", ["r1"])  # watched with the mapping task
    observer.merge([Entry("spin/count", 3, "r1", 1, 1.0)])  # a team of another task's entry
    status = next(line for line in view_text(observer).splitlines() if line.startswith("token:"))
    assert "rejected: 1 (the latest: r1/spin/count" in status
    assert "a team running another task than mapping? give --task" in status
    # a path both tasks declare, with a value only the other's checker takes
    searching = TeamObserver("lab", ["r1"], task=load_task("search"))
    searching.merge([Entry("claim", [3, 4, 7], "r1", 1, 1.0)])  # a mapping robot's claim: [x, y, steps]
    status = next(line for line in view_text(searching).splitlines() if line.startswith("token:"))
    assert "r1/claim: [3, 4, 7]" in status and "another task than search? give --task" in status, status
    assert len(next(line for line in view_text(observer, (40, 30)).splitlines() if line.startswith("token:"))) <= 40
