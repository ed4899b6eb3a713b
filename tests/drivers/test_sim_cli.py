"""A team mapping on emulated BrainStems, the CLI pieces, and robot calibration files."""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from collective.drivers.brainstem.calibration import Calibration
from collective.drivers.brainstem.devices import probe
from collective.drivers.brainstem.errors import ParameterError
from collective.drivers.brainstem.link import Link, LinkConfig
from collective.drivers.brainstem.bodies import brainstem_team, emulated_bodies, emulated_spec, run_brainstem_sim
from collective.drivers.cli import register
from collective.sim.body import team_bodies
from collective.sim.models import NOISE
from collective.sim.team import LocalTeam, SimOptions
from collective.sim.world import load_world

ROOT = Path(__file__).resolve().parents[2]


def test_a_team_on_emulated_brainstems_maps_the_tabletop_with_realistic_noise() -> None:
    report = run_brainstem_sim(SimOptions(load_world("tabletop"), robots=2, seed=1, noise="realistic",
                                          max_steps=300))
    assert report["done"] in ("met", "explored")  # the tabletop is whole before they meet
    assert report["coverage"] >= 0.97 and report["accuracy"] >= 0.95


@pytest.mark.parametrize("seed", [1, 8])
def test_every_pose_a_team_on_emulated_brainstems_reports_is_where_its_robot_is(seed: int) -> None:
    # The "pose on a wall": a robot reports the pose it believes, moved a cell per
    # successful forward. Before forwards' results followed the cell the robot ended in,
    # both of these runs had robots believing themselves cells off, some inside walls.
    options = SimOptions(load_world("office"), robots=3, seed=seed, noise="realistic", max_steps=400)
    world = options.world
    starts = world.with_robots(options.robots, seed)
    physics, _ = team_bodies(world, starts, [f"r{i + 1}" for i in range(len(starts))], NOISE["realistic"], seed)
    wrong = []
    with emulated_bodies(physics, NOISE["realistic"], seed) as bodies:
        team = LocalTeam.build(options, bodies=[(b, emulated_spec(physics)) for b in bodies])
        while team.rotations < options.max_steps and team.step():
            for i, robot in enumerate(team.robots):
                if robot.board.pose != (*physics.cells[i], physics.headings[i]):
                    wrong.append((team.rotations, robot.name, robot.board.pose, physics.cells[i]))
    assert not wrong[:3]
    assert all(r.done for r in team.robots)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="collective")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def test_brainstem_probe_lists_what_answers(capsys: pytest.CaptureFixture[str]) -> None:
    args = _parser().parse_args(["brainstem", "probe", "--port", "brainstem://tabletop?scale=20&heartbeat=0"])
    assert args.func(args) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:2] == ["module", "0x02"]
    assert sum(line.startswith("srf08") for line in out) == 4 and out[-1].startswith("cmps03")


def test_brainstem_probe_tells_a_port_that_cannot_open_from_a_stem_that_does_not_answer(
        tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    args = _parser().parse_args(["brainstem", "probe", "--port", str(tmp_path / "no-such-port")])
    assert args.func(args) == 2 and "could not open port" in capsys.readouterr().err
    args = _parser().parse_args(["brainstem", "probe", "--port", "loop://"])  # our own packets back
    assert args.func(args) == 1 and "did not answer" in capsys.readouterr().err


def test_brainstem_emulate_prints_its_pty_and_serves_until_interrupted() -> None:
    script = ("import argparse, sys\n"
              "from collective.drivers.cli import register\n"
              "p = argparse.ArgumentParser(); register(p.add_subparsers(dest='command'))\n"
              "a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))\n")
    proc = subprocess.Popen([sys.executable, "-c", script, "brainstem", "emulate", "--world", "office",
                             "--robot", "2", "--noise", "none", "--time-scale", "20"],
                            stdout=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/")
        with Link.open(path, LinkConfig(flush_quiet_s=0.02)) as link:
            link.resync()
            assert len(probe(link, srf08s=(0xE0, 0xE6))) == 5
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0


def test_the_example_robot_file_loads_the_thesis_constants() -> None:
    cal = Calibration.from_toml(ROOT / "deploy" / "robots" / "r1.toml")
    assert cal.port == "/dev/ttyS0" and cal.forward == (118, 140) and cal.turn_right == (150, 142)
    assert cal.sonars["front"] == 0xE6 and cal.cell_inches == 16 and cal.sonar_range_inches == 240


@pytest.mark.parametrize("table", [{"forwrd": [118, 140]}, {"forward": [118]}, {"forward": [118, 300]},
                                   {"right_servo": 1}, {"turn_degrees_per_s": 0}, {"sonars": {"up": 0xE0}},
                                   {"baud": "fast"}, {"baud": 0}, {"sonars": {"right": 0xE0, "back": 0xE0}},
                                   {"compass": 0xE6}, {"max_pulse_s": float("nan")}])
def test_bad_calibration_is_rejected(table: dict) -> None:
    with pytest.raises(ParameterError):
        Calibration.from_mapping(table)


def test_a_missing_robot_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="nope.toml"):
        Calibration.from_toml(tmp_path / "nope.toml")


def test_the_run_body_opens_any_pyserial_url_with_the_robot_calibration() -> None:
    from collective.drivers.brainstem.bodies import brainstem_body

    # The calibration is the robot's at life's pace: time_scale makes it the emulator's,
    # so a cell driven is a cell (not twenty).
    with brainstem_body("brainstem://tabletop?robot=2&scale=20", {"time_scale": 20.0}) as body:
        assert body.cal.ranging_s == pytest.approx(0.0035) and body.cal.forward_inches_per_s == 120
        assert body.sonar("left") == 40 and round(body.compass()) == 90
        assert body.sonar("front") == 40 and body.forward("front").ok
        assert body.sonar("front") == 24 and body.sonar("back") == 24


def test_a_team_on_emulated_brainstems_maps_the_office_with_realistic_noise() -> None:
    report = run_brainstem_sim(SimOptions(load_world("office"), robots=2, seed=1, noise="realistic",
                                          max_steps=1000))
    assert report["coverage"] >= 0.97 and report["accuracy"] >= 0.95


def _office_run(seed: int) -> tuple[object, ...]:
    options = SimOptions(load_world("office"), robots=2, seed=seed, noise="realistic", max_steps=1000)
    with brainstem_team(options) as team:
        done = team.run()
        maps = [(layer.origin, layer.cells.tobytes()) for layer in team.task.layers(team.view())]
        return done, team.rotations, [r.board.pose for r in team.robots], maps


def test_the_same_seed_maps_the_same_office_move_for_move() -> None:
    # On virtual time the wall clock plays no part: scheduling, load and thread timing
    # change how long a run takes, never what the robots sense or where they end up.
    assert _office_run(7) == _office_run(7)


def test_a_brainstem_robot_stopped_by_a_signal_counts_no_body_failure(tmp_path: Path) -> None:
    """The signal interrupts the body first (a motion is cut short), then the robot stops:
    the cut-short call is no failure of the body's."""
    import os
    import time

    from collective.sim.zenoh_team import free_endpoint

    toml = (ROOT / "deploy" / "robots" / "r1.toml").read_text().replace('members = ["r1", "r2"]', 'members = ["r1"]')
    config = tmp_path / "r1.toml"
    config.write_text(toml + f'\n[zenoh]\nlisten = ["{free_endpoint()}"]\nmulticast_scouting = false\n')
    log = tmp_path / "r1.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "collective", "-v", "run", "--config", str(config), "--port",
                                 "brainstem://tabletop?robot=1&scale=10"], stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        for _ in range(300):  # bounded: 30 s for it to start and drive
            if "r1: task mapping" in log.read_text():
                break
            time.sleep(0.1)
        time.sleep(1.5)  # cycles under way: most of a cycle is a body call
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = log.read_text()
    assert "r1: task mapping" in text and "r1: stopped" in text and "body failure" not in text, text[-3000:]
