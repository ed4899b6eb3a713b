"""The Zenoh edge's pure parts: key space, codec, settings, and the asyncio bridge."""

import asyncio
import json
import os
import threading
from pathlib import Path

import msgpack
import pytest

from collective.blackboard import Blackboard
from collective.body import BodyError, BodySpec
from collective.mapping.rays import SonarMargin
from collective.robot_config import load_robot_config, robot_toml
from collective.transport.bridge import Inbox
from collective.transport.codec import MAX_PAYLOAD, CodecError, decode, decode_entry, encode_entry
from collective.transport.config import ConfigError, ZenohSettings
from collective.transport.keys import KeySpaceError, TeamKeys
from collective.transport.link import RUNTIME_ENV, reserve_rx_workers


def test_key_space_builds_and_parses_keys():
    k = TeamKeys("sim")
    assert k.entry("r1", "map/0/-1") == "collective/sim/r1/bb/map/0/-1"
    assert k.parse("collective/sim/r1/bb/map/0/-1") == ("r1", "bb", "map/0/-1")
    assert k.parse(k.ring("r2")) == ("r2", "ring", "")
    assert k.parse(k.alive("r3")) == ("r3", "alive", "")
    assert k.parse(k.body("r1", "sense")) == ("r1", "body", "sense")
    for bad in ("collective/other/r1/bb/x", "collective/sim/R1/bb/x", "collective/sim/r1/bb/../x",
                "collective/sim/r1/ring/extra", "collective/sim/r1/what", "elsewhere"):
        with pytest.raises(KeySpaceError):
            k.parse(bad)
    with pytest.raises(KeySpaceError):
        TeamKeys("Bad Team")


def test_entries_round_trip_and_bad_payloads_say_why():
    e = Blackboard("r1").put("pose", [1, 2, 3], "actuators")
    assert decode_entry("r1", "pose", encode_entry(e)) == e
    with pytest.raises(CodecError, match="claims owner 'r1' on 'r2'"):
        decode_entry("r2", "pose", encode_entry(e))
    with pytest.raises(CodecError, match="not msgpack"):
        decode(b"\xc1")
    with pytest.raises(CodecError, match="limit"):
        decode(b"\x00" * (MAX_PAYLOAD + 1))
    with pytest.raises(CodecError, match="must be a map"):
        decode_entry("r1", "pose", msgpack.packb([1, 2]))


def test_zenoh_settings_make_a_config_or_pass_a_file_through(tmp_path):
    config = ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=["tcp/127.0.0.1:7447"]).to_config()
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("transport/link/tx/lease")) == 1000
    # A router without multicast scouting does not wait on opening for what it cannot find.
    router = ZenohSettings(mode="router", listen=["tcp/127.0.0.1:0"]).to_config()
    assert json.loads(router.get_json("scouting/delay")) == 0
    assert json.loads(config.get_json("scouting/delay")) is None  # a peer's is left as zenoh has it
    file = tmp_path / "router.json5"
    file.write_text('{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:0"] } }')
    assert json.loads(ZenohSettings(config_file=str(file)).to_config().get_json("mode")) == "router"
    # How long a killed twin's token may outlive it: the file's lease, not the TOML's default.
    assert ZenohSettings(config_file=str(Path(__file__).resolve().parents[2] / "deploy" / "zenoh" /
                                         "pan-peer.json5")).lease() == 3.0
    assert ZenohSettings(lease_ms=1500).lease() == 1.5 and ZenohSettings(config_file=str(file)).lease() == 10.0
    with pytest.raises(ConfigError, match="no such zenoh config"):
        ZenohSettings(config_file=str(tmp_path / "missing.json5")).to_config()
    with pytest.raises(ConfigError, match=f"^{tmp_path}: a folder, not a zenoh config file$"):
        ZenohSettings(config_file=str(tmp_path)).to_config()
    broken = tmp_path / "broken.json5"
    broken.write_text('{ mode: "peer", listen: { endpoints: [ "tcp/127.0.0.1:7447" ')
    with pytest.raises(ConfigError) as said:
        ZenohSettings(config_file=str(broken)).to_config()
    assert str(said.value).startswith(f"{broken}:1:40: ") and "\n" not in str(said.value), said.value
    assert ".rs:" not in str(said.value)  # zenoh's own source location is no help to a user
    broken.write_text('{ mode: "banana" }')
    with pytest.raises(ConfigError) as said:  # Rust's debug form of the error is no help either
        ZenohSettings(config_file=str(broken)).to_config()
    assert str(said.value) == f"{broken}:1:9: unknown variant `banana`, expected one of `router`, `peer`, `client`"
    with pytest.raises(ConfigError, match="mode"):
        ZenohSettings(mode="mesh")
    with pytest.raises(ConfigError, match="unknown"):
        ZenohSettings.from_dict({"modes": "peer"})


def test_a_process_says_where_it_listens_even_when_a_config_file_says_it(tmp_path):
    assert ZenohSettings(listen=["tcp/127.0.0.1:7447"]).where() == "tcp/127.0.0.1:7447"
    listed = tmp_path / "router.json5"
    listed.write_text('{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:7448"] } }')
    assert ZenohSettings(config_file=str(listed)).where() == f"tcp/127.0.0.1:7448 (from {listed})"
    per_mode = tmp_path / "peer.json5"
    per_mode.write_text('{ mode: "peer", listen: { endpoints: { router: ["tcp/0.0.0.0:1"], peer: ["tcp/127.0.0.1:9"] } } }')
    assert ZenohSettings(config_file=str(per_mode)).where().startswith("tcp/127.0.0.1:9 ")


def test_a_robot_keeps_a_receiving_worker_for_each_link_that_can_fail_and_an_operators_choice(monkeypatch):
    monkeypatch.delenv(RUNTIME_ENV, raising=False)
    # three robots: two links to each of two teammates, and two more
    assert reserve_rx_workers(2) == "(rx: (worker_threads: 6))"
    assert os.environ[RUNTIME_ENV] == "(rx: (worker_threads: 6))"
    monkeypatch.setenv(RUNTIME_ENV, "(rx: (worker_threads: 3), app: (worker_threads: 2))")
    assert reserve_rx_workers(15) == "(rx: (worker_threads: 3), app: (worker_threads: 2))"


def test_robot_configs_round_trip_and_errors_name_the_file(tmp_path):
    path = tmp_path / "r1.toml"
    path.write_text((Path(__file__).resolve().parents[2] / "deploy" / "robots" / "sim-r1.toml").read_text())
    config = load_robot_config(path)
    assert (config.robot, config.team, config.members, config.body) == ("r1", "sim", ["r1", "r2"], "sim")
    again = tmp_path / "again.toml"
    again.write_text(robot_toml(config))
    assert load_robot_config(again) == config
    broken = tmp_path / "broken.toml"
    broken.write_text('robot = "r3"\n[team]\nname = "sim"\nmembers = ["r1", "r2"]\n')
    with pytest.raises(ConfigError, match=r"broken.toml: robot 'r3' is not among"):
        load_robot_config(broken)
    broken.write_text("robot = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_robot_config(broken)
    base = 'robot = "r1"\n[team]\nname = "sim"\nmembers = ["r1"]\n'
    for extra, message in (("robto = 1\n", r"unknown \[team\] settings: robto"), ("[typo]\n", "unknown settings: typo"),
                           ("[ring]\nhop_timeout_ms = -5\n", r"\[ring\].hop_timeout_ms must be above 0"),
                           ("[body]\ncell_inches = \"abc\"\n", r"\[body\].cell_inches must be a finite number"),
                           # nan compares false with every bound: a robot given it spun without end
                           ("[ring]\nhop_timeout_ms = nan\n", r"\[ring\].hop_timeout_ms must be a finite number, got nan"),
                           ("[ring]\nidle_hold_ms = inf\n", r"\[ring\].idle_hold_ms must be a finite number, got inf"),
                           ("[start]\nx = 99999999999999999999\n", r"\[start\].x must be at most 4095, got 9{20}"),
                           ("[start]\ny = -4096\n", r"\[start\].y must be at least -4095, got -4096"),
                           ("[body]\nsonar_margin_inches = -1\n", r"\[body\].sonar_margin_inches must be at least 0"),
                           ("[body]\ncell_inches = 12\nsonar_margin_inches = 12\n", r"\[body\] sonar margin must be under a cell \(12 in\).*inches = 12, .*fraction = 0.01$"),
                           ("[body]\nsonar_margin_fraction = 1\n", r"\[body\] sonar margin .* under a whole reading \(1\).*inches = 3, .*fraction = 1$"),
                           ("[start]\nheading = \"up\"\n", "not north, east"),
                           ("order = [\"r2\"]\n", r"\[team\].order must list the members \['r1'\], each once"),
                           ("[start]\ny = 1.5\n", r"\[start\].y must be a whole number of cells, got 1.5"),
                           ("[ring]\nhop = 1\n", r"unknown \[ring\] settings: hop"),
                           ("[ring]\nidle_hold_max_ms = 250\n",
                            r"\[ring\].idle_hold_max_ms \(250\) must be under hop_timeout_ms \(250\): a token held"),
                           ("[ring]\nloss_timeout_ms = 20\nidle_hold_ms = 30\n",
                            r"\[ring\].idle_hold_ms \(30\) must be under loss_timeout_ms \(20\)"),
                           ("[zenoh]\nlease_ms = \"x\"\n", "broken.toml: zenoh lease_ms must be a positive whole number .* got 'x'"),
                           ("[zenoh]\nmulticast_scouting = \"no\"\n", "multicast_scouting must be true or false"),
                           ("[zenoh]\nconnect = \"tcp/127.0.0.1:7447\"\n", "connect must be a list of endpoints")):
        broken.write_text(base + extra)
        with pytest.raises(ConfigError, match=message):
            load_robot_config(broken)


def test_robot_toml_writes_every_setting_back_calibration_and_all(tmp_path):
    """tomli-w writes it: a real robot's config (BrainStem, nested calibration tables, hex
    addresses) and every optional setting read back equal."""
    config = load_robot_config(Path(__file__).resolve().parents[2] / "deploy" / "robots" / "r1.toml")
    config.loss_timeout, config.zenoh.config_file = 0.75, str(tmp_path / "a \"quoted\" path.json5")
    config.calibration["note"] = 'says "hi"\n'
    path = tmp_path / "r1.toml"
    path.write_text(robot_toml(config))
    again = load_robot_config(path)
    assert again == config
    assert again.calibration["sonars"] == {"right": 0xE0, "back": 0xE2, "left": 0xE4, "front": 0xE6}
    assert (again.spec.sonar_margin_inches, again.spec.sonar_margin_fraction) == (3.0, 0.01)


def test_a_body_spec_carries_its_sonar_margin_over_the_wire_and_a_bad_one_is_refused():
    spec = BodySpec(12, 180, 4, 2.5, 0.02)
    assert BodySpec.from_wire(spec.to_wire()) == spec
    assert SonarMargin.of(spec) == SonarMargin(2.5, 0.02)
    assert BodySpec.from_wire({"cell_inches": 16}) == BodySpec()  # a world that says no margin: the default
    for bad in ({"sonar_margin_inches": -1}, {"sonar_margin_inches": 16}, {"sonar_margin_fraction": 1.5},
                {"sonar_margin_fraction": "x"}):
        with pytest.raises(BodyError, match="bad body spec"):
            BodySpec.from_wire(bad)


def test_a_burst_from_another_thread_wakes_the_loop_once_or_a_few_times():
    async def main() -> tuple[int, int]:
        inbox: Inbox[int] = Inbox(asyncio.get_running_loop())
        pusher = threading.Thread(target=lambda: [inbox.push(i) for i in range(5000)])
        pusher.start()
        pusher.join()
        got = []
        while len(got) < 5000:
            got += await inbox.batch(timeout=1.0)
        assert got == list(range(5000))
        return len(got), inbox.wakeups
    count, wakeups = asyncio.run(main())
    assert count == 5000 and wakeups < 50


@pytest.mark.parametrize("kind, endpoint, ok", [
    ("connect", "tcp/127.0.0.1:7447", True),
    ("connect", "tcp/[::1]:7447#iface=lo", True),
    ("connect", "unixsock-stream/tmp/team.sock", True),  # no port in that protocol's address
    ("connect", "tcp/127.0.0.1:notaport", False),  # zenoh would retry it for ever, silently
    ("connect", "tcp/127.0.0.1", False),
    ("connect", "tcp/127.0.0.1:0", False),
    ("connect", "tcp/127.0.0.1:70000", False),
    ("connect", "tcp/127.0.0.1:\u0663", False),  # a digit, but not one a port is written in
    ("listen", "tcp/127.0.0.1:0", True),  # the system picks one
])
def test_an_endpoint_s_port_is_checked_where_the_settings_are_made(kind, endpoint, ok):
    if ok:
        ZenohSettings(**{kind: [endpoint]})
    else:
        with pytest.raises(ConfigError, match=f"{kind} endpoint .* needs a port"):
            ZenohSettings(**{kind: [endpoint]})
