"""Record a real team, replay it into a fresh session, draw its map; bad recordings."""

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh
from PIL import Image

from collective.monitor import map_of
from collective.transport.monitoring import hear_team, wait_for_peer
from collective.recording import Recorder, RecordingError, read
from collective.render import COLOURS, MapPicture, to_png
from collective.sim.team import SimOptions
from collective.sim.world import load_world
from collective.sim.zenoh_team import ZenohTeam, free_endpoint

MOVINGAI = Path(os.environ["COLLECTIVE_MOVINGAI"])  # found by conftest.py
from collective.transport.config import ZenohSettings
from collective.transport.keys import TeamKeys
from team_harness import signalled


def collective(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "collective", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, ZenohTeam]:
    """A recording of a whole tabletop mission, started before the robots were."""
    path = tmp_path_factory.mktemp("rec") / "tabletop.rec"
    endpoint = free_endpoint()
    recorder = Recorder(path, "sim")
    held: dict = {}

    def start_recording() -> None:
        session = zenoh.open(ZenohSettings(mode="client", connect=[endpoint]).to_config())
        held["session"] = session
        held["subs"] = hear_team(session, TeamKeys("sim"), recorder.write)
        assert wait_for_peer(session, threading.Event())

    team = ZenohTeam(SimOptions(load_world("tabletop"), 2, 1, "none"), endpoint, before_robots=start_recording)
    team.run()
    time.sleep(0.3)
    held["session"].close()
    recorder.close()
    return path, team


def test_replay_delivers_every_sample_in_order_with_the_same_payload(recorded):
    path, _ = recorded
    _, records = read(path)
    expected = [(r.key, r.payload) for r in records if r.kind == "put"]
    assert len(expected) > 50
    endpoint = free_endpoint()
    got: list = []
    fresh = zenoh.open(ZenohSettings(listen=[endpoint]).to_config())
    try:
        sub = fresh.declare_subscriber("collective/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
        run = collective("replay", str(path), "--connect", endpoint, "--speed", "0")
        assert run.returncode == 0, run.stderr
        deadline = time.monotonic() + 10
        while len(got) < len(expected) and time.monotonic() < deadline:
            time.sleep(0.05)
        sub.undeclare()
    finally:
        fresh.close()
    assert got == expected
    assert f"replayed {len(expected)} samples" in run.stderr


def test_replay_starts_at_the_first_sample_not_at_the_recording_s_start(tmp_path):
    # Recorded from t=0, the team's first sample at t=1000 s: replayed at the recorded pace,
    # the first comes at once, the second 0.1 s after it.
    times = iter([0.0, 1000.0, 1000.1])
    path = tmp_path / "late.rec"
    recorder = Recorder(path, "sim", clock=lambda: next(times))
    for k in range(2):
        recorder.write("put", f"collective/sim/r1/bb/status{k}", b"x")
    recorder.close()
    endpoint = free_endpoint()
    got: list = []
    fresh = zenoh.open(ZenohSettings(listen=[endpoint]).to_config())
    try:
        sub = fresh.declare_subscriber("collective/**", lambda s: got.append(str(s.key_expr)))
        run = collective("replay", str(path), "--connect", endpoint, "--speed", "1", timeout=30)
        for _ in range(100):  # bounded: 10 s for the last sample in flight
            if len(got) >= 2:
                break
            time.sleep(0.1)
        sub.undeclare()
    finally:
        fresh.close()
    assert run.returncode == 0 and "replayed 2 samples" in run.stderr, run.stderr
    assert got == ["collective/sim/r1/bb/status0", "collective/sim/r1/bb/status1"]


def test_an_interrupted_replay_says_how_far_it_got_and_exits_128_plus_the_signal(recorded):
    path, _ = recorded
    endpoint = free_endpoint()
    fresh = zenoh.open(ZenohSettings(listen=[endpoint]).to_config())
    try:  # a hundredth of the recorded pace: far from its end when the signal comes
        code, _, err = signalled(["replay", str(path), "--connect", endpoint, "--speed", "0.01"], 3)
    finally:
        fresh.close()
    assert code == 128 + signal.SIGTERM, err
    assert "interrupted after " in err and f"of team sim from {path}" in err, err


def test_the_map_of_a_recording_is_the_teams_final_board_pixel_for_pixel(recorded, tmp_path):
    path, team = recorded
    observer = map_of(path, None).observer
    cells, x0, y0 = observer.grid()
    final = team.task.draw(team.view()).window(x0, y0, cells.shape[1], cells.shape[0])
    assert np.array_equal(cells, final)
    png = to_png(MapPicture(cells), tmp_path / "cells.png", scale=8)
    with Image.open(png) as image:
        rgb = image.convert("RGB")
        for (i, j), value in np.ndenumerate(cells):
            assert rgb.getpixel((j * 8 + 4, i * 8 + 4)) == COLOURS[int(value)], (i, j)
    run = collective("map", str(path), "--png", str(tmp_path / "tracks.png"))
    assert run.returncode == 0 and (tmp_path / "tracks.png").stat().st_size > 500
    assert set(observer.robots) == {"r1", "r2"} and all(v.path for v in observer.robots.values())


def test_a_map_at_an_earlier_moment_knows_less(recorded):
    path, _ = recorded
    _, records = read(path)
    last = [r.t for r in records][-1]
    early, late = map_of(path, last / 4).observer, map_of(path, None).observer
    assert (early.grid()[0] != -1).sum() < (late.grid()[0] != -1).sum()


def test_a_map_outside_the_recordings_samples_says_so(recorded, tmp_path):
    path, _ = recorded
    late = collective("map", str(path), "--at", "100000")
    assert late.returncode == 0 and "drawn as the recording ended: its samples run from" in late.stdout, late
    empty = tmp_path / "empty.rec"
    Recorder(empty, "sim").close()
    run = collective("map", str(empty), "--at", "1")
    assert run.returncode == 0 and "the recording holds no samples" in run.stdout, run
    assert run.stdout.startswith("no map known at 1 s\n"), run.stdout  # not an empty line


def test_a_recording_cut_mid_record_replays_up_to_the_cut_with_a_warning(recorded, tmp_path):
    path, _ = recorded
    data = path.read_bytes()
    unpacker = msgpack.Unpacker(raw=False)
    unpacker.feed(data)
    ends = []
    for _ in unpacker:
        ends.append(unpacker.tell())
    cut_at = ends[len(ends) * 2 // 3] + 3  # three bytes into a record: certainly mid-record
    cut = tmp_path / "cut.rec"
    cut.write_bytes(data[:cut_at])
    _, whole = read(path)
    n_whole = len(list(whole))
    warnings: list[str] = []
    handler = logging.Handler()
    handler.emit = lambda record: warnings.append(record.getMessage())  # type: ignore[method-assign]
    logger = logging.getLogger("collective.recording")
    logger.addHandler(handler)
    try:
        _, records = read(cut)
        n_cut = len(list(records))
    finally:
        logger.removeHandler(handler)
    assert n_cut == len(ends) * 2 // 3 and 0 < n_cut < n_whole, (n_cut, n_whole)
    assert any("cut short" in w for w in warnings), warnings
    run = collective("map", str(cut))
    assert run.returncode == 0 and "cut short in the middle of a record" in run.stderr


def test_a_file_that_is_not_a_recording_is_a_clear_error(tmp_path):
    junk = tmp_path / "notes.txt"
    junk.write_text("hello, this is not a recording\n")
    with pytest.raises(RecordingError, match="not a collective recording"):
        read(junk)
    for args in (("map", str(junk)), ("replay", str(junk)), ("map", str(tmp_path / "missing.rec"))):
        run = collective(*args)
        assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
        assert "not a collective recording" in run.stderr or "no such recording" in run.stderr
    garbled = tmp_path / "garbled.rec"
    garbled.write_bytes(b"\xc1" * 64)  # a byte msgpack never uses
    with pytest.raises(RecordingError, match="its first bytes are no recording's header\\)$"):
        read(garbled)  # said in words, not as the parser's exception name
    header = tmp_path / "header.rec"
    Recorder(header, "sim").close()
    cut = tmp_path / "cut.rec"
    cut.write_bytes(header.read_bytes()[:10])
    with pytest.raises(RecordingError, match="cut short before its header ended"):
        read(cut)  # ten bytes are not an empty file
    damaged = tmp_path / "damaged.rec"
    damaged.write_bytes(msgpack.packb({"format": "collective-recording", "version": 1, "team": "sim",
                                       "started": "yesterday"}))
    with pytest.raises(RecordingError, match="its header is damaged"):
        read(damaged)
    for started in (float("nan"), float("inf"), 1e300):  # a time, but none a clock gives
        damaged.write_bytes(msgpack.packb({"format": "collective-recording", "version": 1, "team": "sim",
                                           "started": started}))
        with pytest.raises(RecordingError, match="its header is damaged"):
            read(damaged)
    empty = tmp_path / "empty.rec"
    empty.write_bytes(b"")
    for args, said in ((("replay", str(empty)), "empty, not a recording"), (("map", str(tmp_path)), "a folder, not")):
        run = collective(*args)
        assert run.returncode == 2 and run.stderr.count("\n") == 1 and said in run.stderr, run.stderr


def test_a_recorder_that_joins_late_starts_from_what_the_team_holds(tmp_path):
    """Started mid-run, it asks the robots' queryables first: its map is the whole final map."""
    endpoint = free_endpoint()
    # One robot on a room map: long enough a run for a recorder to start in the middle of it.
    team = ZenohTeam(SimOptions(load_world(str(MOVINGAI / "room-32-32-4.map")), 1, 1, "realistic"), endpoint)
    runner = threading.Thread(target=team.run)
    runner.start()
    late = tmp_path / "late.rec"
    log = tmp_path / "record.err"
    proc = None
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not team.started.is_set() or team.team_steps() < 50):
            time.sleep(0.05)
        assert team.team_steps() >= 50, "the team never got going"
        with open(log, "w") as out:
            proc = subprocess.Popen([sys.executable, "-m", "collective", "record", "--connect", endpoint,
                                     "--out", str(late)], stderr=out, start_new_session=True)
        while time.monotonic() < deadline + 60 and "recording team" not in log.read_text():
            time.sleep(0.05)
        assert runner.is_alive(), "the team ended before the recorder joined: nothing was tested"
        runner.join(timeout=120)
    finally:
        if proc is not None:
            proc.send_signal(2)
            proc.wait(timeout=20)
    assert "recording team sim" in log.read_text()
    observer = map_of(late, None).observer
    cells, x0, y0 = observer.grid()
    final = team.task.draw(team.view()).window(x0, y0, cells.shape[1], cells.shape[0])
    assert np.array_equal(cells, final)
