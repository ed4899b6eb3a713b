"""The `collective` command as a user runs it: a real process, its output and exit code."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from PIL import Image

from collective.sim.zenoh_team import free_endpoint


def command() -> list[str]:
    """How to start `collective`: its script beside the interpreter, or the module."""
    script = Path(sys.executable).with_name("collective")
    return [str(script)] if script.exists() else [sys.executable, "-m", "collective"]


def collective(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*command(), *args], capture_output=True, text=True, timeout=timeout)


def test_sim_prints_map_and_summary_and_with_json_only_the_report_on_stdout(tmp_path):
    png = tmp_path / "map.png"
    run = collective("sim", "--world", "tabletop", "--robots", "2", "--seed", "3", "--json", "--png", str(png),
                     "--listen", free_endpoint())
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)  # nothing else on stdout: `collective sim --json | jq .steps`
    assert run.stdout.count("\n") == 1
    assert report["world"] == "tabletop" and report["robots"] == 2 and report["seed"] == 3
    assert report["coverage"] >= 0.97 and report["done"] in ("met", "explored")  # over Zenoh, meeting is timing
    said = run.stderr.strip().splitlines()
    assert "#" in run.stderr and "coverage" in said[-2] and said[-1] == f"map written to {png}"
    plain = collective("sim", "--transport", "local", "--world", "tabletop", "--noise", "none")
    assert plain.returncode == 0 and "#" in plain.stdout and "coverage" in plain.stdout.strip().splitlines()[-1]
    with Image.open(png) as image:
        assert image.format == "PNG" and image.width >= 8 * 16


def test_sim_on_the_default_world_reports_progress_and_a_picture(tmp_path):
    run = collective("sim", "--noise", "none", "--json", "--png", str(tmp_path / "office.png"),
                     "--listen", free_endpoint())
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert run.returncode == 0 and report["world"] == "office" and report["coverage"] >= 0.99
    assert report["transport"] == "zenoh"
    local = collective("sim", "--transport", "local", "--noise", "none", "--json")
    assert json.loads(local.stdout.strip().splitlines()[-1])["coverage"] >= 0.99
    assert (tmp_path / "office.png").stat().st_size > 1000


def test_sim_reports_steps_x_n_against_one_robot_run_first_or_given():
    run = collective("sim", "--noise", "none", "--solo", "--json", "--listen", free_endpoint())
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    solo = int(run.stderr.split("one robot: explored after ")[1].split()[0])
    assert report["transport"] == "zenoh" and report["steps_x_n"] == round(report["steps"] * 2 / solo, 4)
    summary = run.stderr.strip().splitlines()[-1]
    assert f"steps_x_n {report['steps_x_n']:.3f}" in summary
    # a ratio, which can pass 1, is a number; a share is a percentage
    assert f"overlap {report['overlap']:.3f}," in summary and f"coverage {report['coverage']:.1%}" in summary
    assert {"t90", "travel_overlap", "straggler"} <= set(report)
    given = json.loads(collective("sim", "--transport", "local", "--solo-steps", "400", "--json").stdout
                       .strip().splitlines()[-1])
    assert given["steps_x_n"] == round(given["steps"] * 2 / 400, 4)
    alone = json.loads(collective("sim", "--transport", "local", "--robots", "1", "--solo", "--json").stdout
                       .strip().splitlines()[-1])
    assert alone["steps_x_n"] == 1.0


def test_a_one_robot_run_of_no_steps_is_refused_in_one_line():
    for bad in ("0", "-3", "many"):
        run = collective("sim", "--transport", "local", "--solo-steps", bad)
        assert run.returncode == 2 and run.stderr.strip().count("\n") == 0, run.stderr
        assert "--solo-steps" in run.stderr and not run.stdout
    both = collective("sim", "--transport", "local", "--solo", "--solo-steps", "9")
    assert both.returncode == 2 and "not allowed with" in both.stderr
    for flag, bad in (("--robots", "0"), ("--robots", "-1"), ("--max-steps", "0")):
        run = collective("sim", "--transport", "local", flag, bad)
        assert run.returncode == 2 and run.stderr.strip().count("\n") == 0, run.stderr
        assert f"argument {flag}: must be at least 1, got {bad}" in run.stderr and not run.stdout


def test_flags_that_cannot_work_together_or_a_picture_not_named_png_are_refused_before_the_run(tmp_path):
    cases = [
        (("sim", "--png", str(tmp_path / "map")), "a picture's name must end in .png"),
        (("bench", "team", "--world", "tabletop", "--png", str(tmp_path / "b.txt")), "must end in .png"),
        (("sim", "--zenoh-config", str(tmp_path / "z.json5"), "--listen", "tcp/127.0.0.1:7"), "give one"),
        (("sim", "--transport", "local", "--listen", "tcp/127.0.0.1:7"), "--listen is for the Zenoh transport"),
        (("sim", "--listen", "tcp/127.0.0.1:0"), "port 0 would be a port no robot can be told"),
        (("world", "--listen", "tcp/127.0.0.1:0"), "port 0 would be a port no robot can be told"),
        (("sim", "--listen", "tcp/127.0.0.1:00#iface=lo"), "port 0 would be a port no robot can be told"),
        (("router", "--listen", "tcp/127.0.0.1:0"), "port 0 would be a port no robot can be told"),
        (("sim", "--transport", "local", "--zenoh-config", "z.json5"), "--zenoh-config is for the Zenoh"),
        (("sim", "--team", "Lab"), "argument --team: team 'Lab' must match"),
        (("watch", "--team", "a/b"), "argument --team: team 'a/b' must match"),
        (("foxglove", "--team", ""), "argument --team: team '' must match"),
        (("watch", "--rate", "inf"), "argument --rate: must be a finite number, got 'inf'"),
        (("export", str(Path(__file__)), ""), "output: give a file name"),
        (("sim", "--png", f"{__file__}/map.png"), f"{__file__} is not a directory"),
        (("bench", "sim", "--large", "nowhere"), "nowhere: no such world file"),  # before any mission
        (("bench", "ring", "--world", "nowhere"), "nowhere: no such world file"),
        (("bench", "ring", "--robots", "1"), "argument --robots: must be at least 2, got 1"),
        (("sim", "--seed", "-1"), "argument --seed: must be at least 0, got -1"),  # the sign would be ignored
        (("sim", "--targets", "-1"), "argument --targets: must be at least 0, got -1"),
        (("run", "--config", "x.toml", "--bogus"), "unrecognized arguments: --bogus"),  # its task is in the TOML
        # 192.0.2.0/24 is for documentation: no machine has it, and a bind fails at once
        (("sim", "--listen", "tcp/192.0.2.1:7447"), "that address is not one of this machine's"),
        (("sim", "--transport", "local", "--kill", "r2@5"), "only the Zenoh transport has: give --transport zenoh"),
        (("sim", "--body", "brainstem", "--kill", "r2@5"), "--body brainstem runs on the local transport for now"),
    ]
    for args, said in cases:
        run = collective(*args)
        assert run.returncode == 2 and run.stderr.strip().count("\n") == 0, (args, run.stderr)
        assert said in run.stderr and not run.stdout, (args, run.stderr)
    assert not any(tmp_path.iterdir())


def test_missing_and_malformed_worlds_exit_2_with_one_line(tmp_path):
    run = collective("sim", "--world", str(tmp_path / "absent.world"))
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0 and "absent.world: no such world file" in run.stderr
    bad = tmp_path / "bad.world"
    bad.write_text("#####\n#.?.#\n#####\n")
    run = collective("sim", "--world", str(bad))
    assert run.returncode == 2 and f"{bad}:2: unexpected character '?'" in run.stderr
    crowded = tmp_path / "crowded.world"
    crowded.write_text("####\n#..#\n####\n")
    run = collective("sim", "--world", str(crowded), "--robots", "4")
    assert run.returncode == 2 and "no room along its outer wall to place 4 robots" in run.stderr
    header = tmp_path / "bad.map"
    header.write_text("type octile\nheight x\nwidth 4\nmap\n....\n")
    for world, said in (("", "'': no world given: a bundled one (tabletop,"),
                        ("rooms:", "rooms:: a generated map is rooms:SIDE:ROOM:SEED"),
                        ("scatter:64:100:1", "scatter:64:100:1: has 0 start cells"),
                        (str(header), f"{header}:2: 'height' must be a whole number, got 'x'")):
        run = collective("sim", "--transport", "local", "--world", world)
        assert run.returncode == 2 and said in run.stderr and run.stderr.count("\n") == 1, (world, run.stderr)
    run = collective("bench", "team", "--world", "tabletop", "--robots", "100")
    assert run.returncode == 2 and "nothing to measure" in run.stderr, run.stderr


def test_bench_sim_prints_figures():
    run = collective("bench", "sim", "--world", "tabletop", "--robots", "1", "--robots", "2", "--small", "tabletop",
                     "--large", "rooms:40:7:1", "--rounds", "1", "--seconds", "0.2")
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("machine: ") and "processors" in run.stdout.splitlines()[0]
    sizes = [line for line in run.stdout.splitlines() if line.endswith("a mission)")]
    assert len(sizes) == 4 and " x1.00 " in sizes[0] and "tabletop,  2 robots" in sizes[1]
    assert "rooms-40-7-s1" in sizes[3] and "robot-cycles/s" in run.stdout and "control cycle" in run.stdout


def test_a_reader_that_goes_away_ends_the_command_quietly():
    # `collective sim ... | head`: the pipe's reader is gone before the map is printed.
    read, write = os.pipe()
    os.close(read)
    proc = subprocess.Popen([*command(), "sim", "--transport", "local", "--world", "tabletop", "--noise", "none"],
                            stdout=write, stderr=subprocess.PIPE, text=True, start_new_session=True)
    os.close(write)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + signal.SIGPIPE, err
    assert "Traceback" not in err and "BrokenPipeError" not in err


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_an_output_the_disk_will_not_take_is_a_one_line_error():
    with open("/dev/full", "w") as full:  # every write: no space left on device
        run = subprocess.run([*command(), "sim", "--transport", "local", "--world", "tabletop", "--noise", "none",
                              "--json"], stdout=full, stderr=subprocess.PIPE, text=True, timeout=120,
                             start_new_session=True)
    assert run.returncode == 1 and "Traceback" not in run.stderr, run.stderr
    assert run.stderr.strip().splitlines()[-1] == "collective: error: could not write the output: No space left on device"


def test_a_logs_folder_that_is_a_file_and_a_fault_at_step_0_are_one_line_errors(tmp_path):
    file = tmp_path / "logs"
    file.write_text("")
    for args, said in ((["--logs", str(file)], f"--logs {file}: a file, not a folder"),
                       (["--kill", "r1@0"], "with STEP 1 or more")):
        run = subprocess.run([*command(), "sim", "--transport", "zenoh", "--world", "tabletop", *args],
                             capture_output=True, text=True, timeout=120, start_new_session=True)
        assert run.returncode == 2 and run.stderr.count("\n") == 1 and said in run.stderr, run.stderr


def test_the_live_map_fits_the_terminal_it_is_drawn_on_with_stdout_in_a_file(tmp_path):
    import fcntl
    import pty
    import re
    import select
    import struct
    import termios

    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 15, 40, 0, 0))  # 15 rows, 40 columns
    with open(tmp_path / "out.txt", "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "collective", "sim", "--transport", "local", "--world",
                                 "rooms:64:7:1", "--robots", "2", "--noise", "none"], stdout=out, stderr=follower,
                                start_new_session=True)
    os.close(follower)
    drawn = b""
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:  # until the run ends and the pty closes
            if not select.select([leader], [], [], 1.0)[0]:
                continue
            try:
                chunk = os.read(leader, 65536)
            except OSError:
                break
            if not chunk:
                break
            drawn += chunk
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        os.close(leader)
    assert proc.returncode == 0
    frames = [re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", f) for f in drawn.decode(errors="replace").split("\x1b[H")[1:]]
    assert frames, drawn[-500:]
    for frame in frames:
        lines = frame.replace("\r", "").rstrip("\n").split("\n")
        assert len(lines) <= 15 and max(len(line) for line in lines) <= 40, (len(lines), lines)


def test_a_taken_port_or_a_broken_zenoh_config_is_said_before_the_one_robot_run(tmp_path):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = collective("sim", "--world", "rooms:128:7:1", "--solo", "--listen", f"tcp/127.0.0.1:{port}")
    assert run.returncode == 2 and "is that port taken" in run.stderr, run.stderr
    assert "one robot:" not in run.stderr, run.stderr  # said before the one-robot run, not after it
    bad = tmp_path / "z.json5"
    bad.write_text("{ mode: ")
    run = collective("sim", "--world", "rooms:128:7:1", "--solo", "--zenoh-config", str(bad))
    assert run.returncode == 2 and "one robot:" not in run.stderr and run.stderr.count("\n") == 1, run.stderr
