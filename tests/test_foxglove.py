"""A team in Foxglove: an MCAP recording read by the mcap library, the live bridge read by a
plain WebSocket client, the timeline PNG and the layout; monitors started before the team.

One 2-robot office run feeds every test: `collective record` (twice: one is SIGKILLed
mid-run), `collective foxglove` and `collective watch` are started first, as processes in
groups of their own, and wait for the team; a `.rec` recorder runs in this process.
"""

import base64
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image
from websockets.sync.client import connect

from collective.foxglove.channels import TeamChannels, jsonable, sample_from_message, sample_message, sample_topic
from collective.foxglove.plot import PlotError, draw, timeline
from collective.grid import FULL, UNKNOWN
from collective.monitor import map_of
from collective.transport.monitoring import hear_team, wait_for_peer
from collective.recording import Recorder, read
from collective.render import ROBOT_COLOURS
from collective.sim.team import SimOptions
from collective.sim.world import load_world
from collective.sim.zenoh_team import ZenohTeam, free_endpoint
from collective.transport.codec import encode
from collective.transport.config import ZenohSettings
from collective.transport.keys import TeamKeys

ROOT = Path(__file__).resolve().parents[1]
#: The SDK's server speaks the protocol under its new name; both are offered, as an app does.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
DERIVED = {"/map": "foxglove.Grid", "/r1/map": "foxglove.Grid", "/r2/map": "foxglove.Grid",
           "/scene": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
           "/team/state": "collective.TeamState", "/r1/state": "collective.RobotState",
           "/r2/state": "collective.RobotState", "/r1/attention": "collective.Attention",
           "/r2/attention": "collective.Attention"}


def collective(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "collective", *args], capture_output=True, text=True,
                          timeout=timeout)


def spawn(folder: Path, name: str, *args: str) -> subprocess.Popen:
    """A long-running command in a process group of its own, its output in files."""
    with open(folder / f"{name}.out", "wb") as out, open(folder / f"{name}.err", "wb") as err:
        return subprocess.Popen([sys.executable, "-m", "collective", *args], stdout=out, stderr=err,
                                stdin=subprocess.DEVNULL, start_new_session=True)


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode


def wait_for(path: Path, text: str, seconds: float = 30) -> str:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        seen = path.read_text(errors="replace")
        if text in seen:
            return seen
        time.sleep(0.05)
    raise AssertionError(f"{path.name} never said {text!r}: {path.read_text(errors='replace')!r}")


def settle(count, still: float = 1.2, at_least: int = 0, seconds: float = 30) -> None:
    """Wait until ``count()`` has stayed the same for ``still`` seconds (and is past
    ``at_least``): the monitor it counts for has caught up."""
    deadline = time.monotonic() + seconds
    last, since = count(), time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.1)
        now = count()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= still and (not isinstance(now, int) or now >= at_least):
            return


class FoxgloveClient(threading.Thread):
    """A plain WebSocket client of Foxglove's protocol: it subscribes to every channel
    advertised (or to ``topics``) and keeps what arrives, with when it arrived."""

    def __init__(self, url: str, topics: set[str] | None = None, seconds: float = 90) -> None:
        super().__init__(daemon=True)
        self.url, self.topics, self.deadline = url, topics, time.monotonic() + seconds
        self.done = threading.Event()
        self.subprotocol: str | None = None
        self.advertised: dict[str, dict] = {}
        self.messages: list[tuple[float, str, bytes]] = []
        self.error: Exception | None = None

    def run(self) -> None:
        subscribed: dict[int, str] = {}
        try:
            with connect(self.url, subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
                self.subprotocol = ws.subprotocol
                while not self.done.is_set() and time.monotonic() < self.deadline:
                    try:
                        frame = ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        op = json.loads(frame)
                        if op["op"] != "advertise":
                            continue
                        wanted = [c for c in op["channels"] if self.topics is None or c["topic"] in self.topics]
                        for c in wanted:
                            self.advertised[c["topic"]] = c
                            subscribed[len(subscribed)] = c["topic"]
                        if wanted:
                            ids = {t: i for i, t in subscribed.items()}
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": ids[c["topic"]], "channelId": c["id"]} for c in wanted]}))
                    elif frame[0] == 0x01:  # message data: subscription id, receive time, payload
                        sub_id, _ = struct.unpack_from("<IQ", frame, 1)
                        self.messages.append((time.monotonic(), subscribed[sub_id], frame[13:]))
        except Exception as err:  # reported by the test that reads the client
            self.error = err

    def decoder(self, topic: str):
        """The advertised protobuf schema of ``topic``, as mcap-protobuf-support decodes it."""
        c = self.advertised[topic]
        schema = Schema(id=1, name=c["schemaName"], encoding=c["schemaEncoding"], data=base64.b64decode(c["schema"]))
        return DecoderFactory().decoder_for(c["encoding"], schema)


def decode_message(message):
    """An SDK message read back through its own protobuf schema (the SDK's objects have no getters)."""
    schema = type(message).get_schema()
    record = Schema(id=1, name=schema.name, encoding=schema.encoding, data=schema.data)
    return DecoderFactory().decoder_for("protobuf", record)(message.encode())


def occupancy(grid) -> tuple[np.ndarray, int, int]:
    """A foxglove.Grid's occupancy field as map cells, and the team-frame cell of its [0, 0]."""
    field = next(f for f in grid.fields if f.name == "occupancy")
    w, stride = grid.column_count, grid.cell_stride
    raw = np.frombuffer(grid.data, dtype=np.uint8).reshape(-1, grid.row_stride)[:, :w * stride]
    cells = raw.reshape(raw.shape[0], w, stride)[..., field.offset].view(np.int8)
    return cells, round(grid.pose.position.x / grid.cell_size.x), round(grid.pose.position.y / grid.cell_size.y)


def final_map(team: ZenohTeam, x0: int, y0: int, shape: tuple[int, int]) -> np.ndarray:
    """What the team's boards held at the end, as its task draws them, over a window."""
    return team.task.draw(team.view()).window(x0, y0, shape[1], shape[0])


def decoded(path: Path, topics: list[str]) -> list:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(c.topic, m, d) for _, c, m, d in reader.iter_decoded_messages(topics=topics)]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("foxglove")
    endpoint = free_endpoint()
    procs: dict[str, subprocess.Popen] = {}
    held: dict = {}
    try:
        procs["record"] = spawn(folder, "record", "record", "--connect", endpoint, "--out", str(folder / "run.mcap"))
        procs["cut"] = spawn(folder, "cut", "record", "--connect", endpoint, "--out", str(folder / "cut.mcap"))
        procs["bridge"] = spawn(folder, "bridge", "foxglove", "--connect", endpoint, "--port", "0")
        procs["watch"] = spawn(folder, "watch", "watch", "--connect", endpoint, "--rate", "2",
                               "--png", str(folder / "watch.png"))
        for name in procs:  # every one is up, and waits, before there is a team
            wait_for(folder / f"{name}.err", "waiting for the team at")
        port = re.search(r"ws://127\.0\.0\.1:(\d+)", (folder / "bridge.err").read_text()).group(1)
        url = f"ws://127.0.0.1:{port}"
        live = FoxgloveClient(url)
        live.start()
        recorder = Recorder(folder / "run.rec", "sim")

        def before_robots() -> None:
            for name, line in (("record", "recording team"), ("cut", "recording team"), ("bridge", "bridging team")):
                wait_for(folder / f"{name}.err", line)
            held["session"] = zenoh.open(ZenohSettings(mode="client", connect=[endpoint]).to_config())
            held["subs"] = hear_team(held["session"], TeamKeys("sim"), recorder.write)
            assert wait_for_peer(held["session"], threading.Event())

        killed: dict[str, int] = {}

        def kill_mid_run() -> None:
            # SIGKILL one recorder once it has written a good part of the run (about a
            # fifth of it), wherever it is in writing, and a map tile is among what a reader
            # gets of it (on a loaded machine the first 30 kB once held only poses).
            # (Read again only every fifth of a second: reading takes the processor the
            # recorders and the team need.)
            deadline = time.monotonic() + 60
            looked, read_at = 0, 0.0
            while not killed and procs["cut"].poll() is None and time.monotonic() < deadline:
                size = (folder / "cut.mcap").stat().st_size
                if size > 30000 and size != looked and time.monotonic() - read_at > 0.2:
                    looked, read_at = size, time.monotonic()
                    if any("/bb/map" in topic for topic in _readable_topics(folder / "cut.mcap")):
                        os.killpg(procs["cut"].pid, signal.SIGKILL)
                        killed["size"] = size
                time.sleep(0.01)

        killer = threading.Thread(target=kill_mid_run, daemon=True)
        killer.start()
        (folder / "team").mkdir()
        team = ZenohTeam(SimOptions(load_world("office"), 2, 1, "none"), endpoint, workdir=str(folder / "team"),
                         before_robots=before_robots)
        done = team.run()
        ended = time.monotonic()
        # A loaded machine delays the monitors: let each take in what it was sent.
        settle(lambda: recorder.count)
        held["session"].close()
        recorder.close()
        settle(lambda: re.findall(r"(\d+) samples", (folder / "record.err").read_text())[-1:])
        # A client that comes after the run still gets the last map.
        late = FoxgloveClient(url, topics={"/map"}, seconds=30)
        late.start()
        settle(lambda: len(late.messages), still=1.5, at_least=1)
        live.done.set()
        late.done.set()
        live.join(10)
        late.join(10)
        killer.join(60)
        procs["cut"].wait(timeout=10)
        # Ctrl-C for the recorder, a service manager's SIGTERM for the others.
        codes = {name: stop(proc, signal.SIGINT if name == "record" else signal.SIGTERM)
                 for name, proc in procs.items()}
        yield {"folder": folder, "team": team, "done": done, "ended": ended, "live": live, "late": late,
               "killed": killed, "codes": codes}
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def test_a_recording_read_with_mcap_has_grid_scene_and_plot_channels_and_the_final_map(run):
    path = run["folder"] / "run.mcap"
    assert run["done"] in ("met", "explored"), run["done"]  # the team mapped the office to the end
    assert run["codes"]["record"] == 0
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert {t: schemas.get(t) for t in DERIVED} == DERIVED
    assert {"/r1/bb/pose", "/r1/bb/map", "/r2/bb/attention", "/r1/ring", "/r2/alive"} <= set(schemas)
    grids = decoded(path, ["/map"])
    assert len(grids) >= 2
    cells, x0, y0 = occupancy(grids[-1][2])
    assert np.array_equal(cells, final_map(run["team"], x0, y0, cells.shape))
    assert (cells == FULL).sum() > 20 and (cells != UNKNOWN).sum() > 200
    # The scene has both robots with their heading arrows and tracks; the frames chain map -> team -> robot.
    scene = decoded(path, ["/scene"])[-1][2]
    assert {e.id for e in scene.entities} == {"robot/r1", "robot/r2"}
    assert all(e.arrows and e.lines and e.frame_id == "team" for e in scene.entities)
    frames = decoded(path, ["/tf"])[-1][2]
    assert {(t.parent_frame_id, t.child_frame_id) for t in frames.transforms} == \
        {("map", "team"), ("team", "r1"), ("team", "r2")}
    # The plot channels: JSON a Plot or State Transitions panel reads by path.
    with open(path, "rb") as f:
        states = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/team/state"])]
    assert {s["holder"] for s in states} - {""} == {"r1", "r2"}  # "": before the first token
    assert states[-1]["cells"] == (final_map(run["team"], x0, y0, cells.shape) != UNKNOWN).sum()
    with open(path, "rb") as f:
        ratings = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/r1/attention"])]
    assert set(ratings[-1]) == {"mapping", "recognition"}
    # `collective map` draws from the MCAP file what the team ended with.
    drawn, dx, dy = map_of(path, None).observer.grid()
    assert np.array_equal(drawn, final_map(run["team"], dx, dy, drawn.shape))


def _readable_topics(path: Path) -> set[str]:
    """The topics of the messages a reader gets from an MCAP file being written, up to
    where the writing has got."""
    topics: set[str] = set()
    try:
        with open(path, "rb") as f:
            for _, channel, _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                topics.add(channel.topic)
    except (McapError, struct.error, EOFError, ValueError):
        pass  # the part not written yet
    return topics


def test_a_recorder_killed_mid_run_leaves_a_file_read_up_to_the_cut(run, tmp_path):
    folder = run["folder"]
    assert run["killed"], "the run ended before the recorder to kill had flushed anything"
    assert run["codes"]["cut"] == -signal.SIGKILL
    whole = sum(1 for _ in NonSeekingReader(open(folder / "run.mcap", "rb")).iter_messages(log_time_order=False))
    # Cut where the kill left it, and a clean file cut again in the middle of a chunk.
    data = (folder / "run.mcap").read_bytes()
    halved = tmp_path / "halved.mcap"
    halved.write_bytes(data[:len(data) // 2])
    for path in (folder / "cut.mcap", halved):
        read: list = []
        # The cut, once the messages before it are read: mcap raises what its parser hit there.
        with pytest.raises((McapError, struct.error)), open(path, "rb") as f:
            for message in NonSeekingReader(f).iter_messages(log_time_order=False):
                read.append(message)
        assert 0 < len(read) <= whole  # (a loaded machine may kill it only once the run is in)
        assert any(c.topic == "/r1/bb/pose" for _, c, _ in read)
        shown = collective("map", str(path), "--png", str(tmp_path / f"{path.stem}.png"))
        assert shown.returncode == 0, shown.stderr
        drawn = shown.stdout.split("map written")[0]
        assert "cut short" in shown.stderr and drawn.count("#") + drawn.count(".") > 10, shown.stdout
        assert (tmp_path / f"{path.stem}.png").stat().st_size > 500


def test_a_plain_websocket_client_reads_the_bridge_while_the_team_runs(run):
    live, late = run["live"], run["late"]
    assert live.error is None and late.error is None, (live.error, late.error)
    assert live.subprotocol in SUBPROTOCOLS
    assert {t: live.advertised[t]["schemaName"] for t in DERIVED if t in live.advertised} == DERIVED
    assert {"/r1/bb/pose", "/r2/ring"} <= set(live.advertised)
    grids = [(at, data) for at, topic, data in live.messages if topic == "/map"]
    assert [at for at, _ in grids if at < run["ended"]], "no Grid came while the team ran"
    decode = live.decoder("/map")
    cells, _, _ = occupancy(decode(grids[-1][1]))
    assert (cells == FULL).sum() > 20
    states = [json.loads(data) for _, topic, data in live.messages if topic == "/team/state"]
    assert {s["holder"] for s in states} - {""} == {"r1", "r2"}
    # A client that subscribed after the end got the last map: the team's final one.
    cells, x0, y0 = occupancy(late.decoder("/map")(late.messages[-1][2]))
    assert np.array_equal(cells, final_map(run["team"], x0, y0, cells.shape))


def test_monitors_started_before_the_team_waited_said_so_once_and_stopped_cleanly(run):
    folder = run["folder"]
    endpoint = f"waiting for the team at {run['team'].listen}"
    for name in ("record", "cut", "bridge", "watch"):
        assert (folder / f"{name}.err").read_text().count(endpoint) == 1, name
    assert run["codes"]["record"] == run["codes"]["bridge"] == run["codes"]["watch"] == 0
    record = (folder / "record.err").read_text()
    assert re.search(r"\b(\d{3,}) samples written to .*run\.mcap", record), record
    assert (folder / "watch.png").stat().st_size > 500
    _, records = read(folder / "run.rec")
    assert sum(1 for _ in records) > 500


def test_export_turns_a_rec_file_into_the_same_mcap_channels(run, tmp_path):
    out = tmp_path / "exported.mcap"
    out.write_bytes(b"an older export")
    done = collective("export", str(run["folder"] / "run.rec"), str(out), "--force")  # replaced, as asked
    assert done.returncode == 0, done.stderr
    _, records = read(run["folder"] / "run.rec")
    count = sum(1 for _ in records)
    assert f"{count} samples" in done.stdout
    with open(out, "rb") as f:
        raw = [m for s, _, m in make_reader(f).iter_messages() if s.name == "collective.Sample"]
    assert len(raw) == count
    cells, x0, y0 = occupancy(decoded(out, ["/map"])[-1][2])
    assert np.array_equal(cells, final_map(run["team"], x0, y0, cells.shape))


def test_plot_writes_the_three_panel_timeline(run, tmp_path):
    png = tmp_path / "timeline.png"
    drawn = collective("plot", str(run["folder"] / "run.mcap"), "--png", str(png))
    assert drawn.returncode == 0, drawn.stderr
    turns = int(re.search(r"(\d+) token turns", drawn.stdout).group(1))
    assert turns >= 10 and "attention of r1 (2 behaviors)" in drawn.stdout and "2 robots" in drawn.stdout
    with Image.open(png) as image:
        assert image.size == (1100, 900)
        colours = {tuple(c) for c in np.asarray(image.convert("RGB")).reshape(-1, 3)}
    assert set(ROBOT_COLOURS[:2]) <= colours  # both robots' lines and swimlanes are drawn
    # From a .rec file the same timeline is derived on the spot.
    from_rec = timeline(run["folder"] / "run.rec")
    assert from_rec.robots() == ["r1", "r2"] and len(from_rec.holders) > 10
    assert "attention of r2 (2 behaviors)" in draw(from_rec, tmp_path / "rec.png", "r2")
    with pytest.raises(PlotError, match="no robot 'r9'"):
        draw(from_rec, tmp_path / "r9.png", "r9")


def test_the_layout_names_only_channels_a_recording_has(run):
    layout = json.loads((ROOT / "deploy" / "foxglove" / "collective.json").read_text())
    panels = {pid.split("!")[0] for pid in layout["configById"]}
    assert panels == {"3D", "Plot", "StateTransitions"}
    named = set()
    for pid, config in layout["configById"].items():
        named |= set(config.get("topics", {}))
        named |= {p["value"].split(".")[0] for p in config.get("paths", [])}
    with open(run["folder"] / "run.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert named and named <= topics, named - topics

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])


def test_bad_files_are_one_line_errors(tmp_path):
    junk = tmp_path / "notes.txt"
    junk.write_text("not a recording\n")
    import foxglove

    other = tmp_path / "other.mcap"
    with foxglove.open_mcap(other, context=foxglove.Context()):
        pass
    for args, message in ((("plot", str(junk)), "not a collective recording"),
                          (("export", str(tmp_path / "missing.rec"), str(tmp_path / "x.mcap")), "no such recording"),
                          (("map", str(other)), "not a collective recording"),
                          (("export", str(other), str(tmp_path / "no" / "x.mcap")), "no such directory"),
                          (("plot", str(other)), "not a collective recording"),
                          (("export", str(other), str(other)), "is the recording being exported"),
                          (("export", str(other), str(tmp_path / "x.rec")), "an MCAP file's name must end in .mcap"),
                          (("export", str(junk), str(other)), "exists; give another name, or --force to replace it"),
                          (("record", "--out", "", "--connect", free_endpoint()), "--out: give a file name"),
                          (("record", "--out", str(junk), "--connect", free_endpoint()), "exists; give another name")):
        done = collective(*args)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and message in done.stderr, (args, done.stderr)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = str(taken.getsockname()[1])
        done = collective("foxglove", "--port", port, "--connect", free_endpoint(), "--seconds", "5")
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert f"could not start on 127.0.0.1:{port}: Failed to bind port" in done.stderr


def test_samples_keep_their_payload_and_show_decoded_values_but_not_tiles():
    keys = TeamKeys("sim")
    entry = encode({"v": [3, 4, 1], "o": "r1", "s": 7, "t": 1.5, "w": "mapping"})
    pose = sample_message(2.25, "put", "collective/sim/r1/bb/pose", entry)
    assert pose["value"]["v"] == [3, 4, 1]
    assert sample_from_message(json.loads(json.dumps(pose))).payload == entry
    tile = sample_message(2.5, "put", "collective/sim/r2/bb/map/0/1", encode({"v": {"cells": b"\x00"}}))
    assert "value" not in tile and sample_from_message(tile).key.endswith("map/0/1")
    assert sample_topic(keys, "collective/sim/r1/bb/attention/mapping") == "/r1/bb/attention"
    assert sample_topic(keys, "collective/sim/r2/ring") == "/r2/ring"
    assert sample_topic(keys, "collective/other/r2/ring") == "/unparsed"
    assert jsonable({"x": float("nan"), 1: (2, float("-inf"))}) == {"x": "nan", "1": [2, "-inf"]}
    garbage = sample_message(3.0, "put", "collective/sim/r1/bb/pose", b"\xc1")
    assert "value" not in garbage and sample_from_message(garbage).payload == b"\xc1"
    with pytest.raises(ValueError):
        sample_from_message({"kind": "put", "t": 1.0, "key": "k", "payload": "not base64!"})


def test_a_robot_turning_moves_its_frame_a_quarter_turn_per_heading():
    channels = TeamChannels("sim", started=1000.0)
    poses = {}
    for seq, heading in enumerate((0, 1, 2, 3), start=1):
        outs = channels.take(float(seq), "put", "collective/sim/r1/bb/pose",
                             encode({"v": [2, 5, heading], "o": "r1", "s": seq, "t": 1.0}))
        tf = decode_message(next(o for o in outs if o.topic == "/tf").message)
        robot = next(t for t in tf.transforms if t.child_frame_id == "r1")
        poses[heading] = (round(robot.rotation.z, 3), round(robot.rotation.w, 3))
        assert next(o for o in outs if o.topic == "/r1/state").message["heading"] == \
            ("north", "east", "south", "west")[heading]
        assert outs[0].log_time == int((1000.0 + seq) * 1e9)
    # The team frame's z points down: east is no turn, south a quarter turn from east towards +y.
    assert poses == {1: (0.0, 1.0), 2: (0.707, 0.707), 3: (1.0, 0.0), 0: (-0.707, 0.707)}


def test_a_recording_started_before_the_team_holds_its_first_step(run):
    from collective.foxglove.mcap_file import read_recording
    from collective.transport.codec import decode

    _, records = read_recording(run["folder"] / "run.mcap")
    first = next(r for r in records if r.key == "collective/sim/r1/bb/pose")
    x, y, h = run["team"].starts[0]
    assert decode(first.payload)["v"] == [x, y, int(h)]  # where r1 stood before its first step
