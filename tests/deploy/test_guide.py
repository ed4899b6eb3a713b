"""deploy/GUIDE.md's "Try it on one machine", run as written (on free ports), and an impostor.

The commands are read from the guide's ``sh`` block, so the guide cannot drift from what
works: only the port (7447) is replaced by a free one and ``--seconds`` shortened. Every
process runs in its own process group and is killed with it on every way out.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import zenoh

from collective.sim.zenoh_team import free_endpoint

ROOT = Path(__file__).resolve().parents[2]
GUIDE = ROOT / "deploy" / "GUIDE.md"


def guide_commands() -> list[str]:
    text = GUIDE.read_text()
    section = text.split("## Try it on one machine", 1)[1]
    block = section.split("```sh\n", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def _argv(line: str, port: str) -> list[str]:
    words = shlex.split(line.replace("7447", port).rstrip("& "))
    assert words[0] == "collective", line
    return [sys.executable, "-m", "collective", *words[1:]]


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def test_the_one_machine_tls_team_of_the_guide_runs_and_an_impostor_is_refused(tmp_path):
    port = free_endpoint().rsplit(":", 1)[1]
    work = tmp_path / "top"
    work.mkdir()
    (work / "deploy").symlink_to(ROOT / "deploy")  # the guide runs from the repository's top folder
    background: list[subprocess.Popen] = []
    logs = tmp_path / "logs"
    logs.mkdir()
    try:
        watch = None
        for i, line in enumerate(guide_commands()):
            argv = _argv(line, port)
            if line.rstrip().endswith("&"):
                with open(logs / f"{i}.log", "w") as log:
                    background.append(subprocess.Popen(argv, cwd=work, stdout=log, stderr=subprocess.STDOUT,
                                                       stdin=subprocess.DEVNULL, start_new_session=True))
                if "router" in line or "world" in line:
                    time.sleep(0.5)  # (the robots and the world retry, but the guide runs them in this order)
            elif " watch " in f" {line} ":
                argv = [re.sub(r"^30$", "20", a) for a in argv]
                watch = subprocess.run(argv, cwd=work, capture_output=True, text=True, timeout=90,
                                       start_new_session=True)
            else:
                run = subprocess.run(argv, cwd=work, capture_output=True, text=True, timeout=60)
                assert run.returncode == 0, (line, run.stderr)
        assert watch is not None and watch.returncode == 0, watch and watch.stderr
        frame = watch.stdout.split("map written to")[0]  # into a pipe: the state once, at the end
        for robot in ("r1", "r2", "r3"):
            assert re.search(rf"^{robot} +yes ", frame, re.M), frame
        assert "token: r" in frame and frame.count("#") > 50, frame
        assert (work / "lab.png").stat().st_size > 500
        assert all(p.poll() is None for p in background), [p.args for p in background if p.poll() is not None]

        # An impostor: robot r3's TOML with r1's certificate, while the real r3 is stopped.
        real_r3 = next(p for p in background if "r3.toml" in " ".join(p.args))
        os.killpg(real_r3.pid, signal.SIGTERM)
        real_r3.wait(timeout=10)
        toml = (ROOT / "deploy" / "robots" / "onebox" / "r3.toml").read_text().replace("lab-certs/r3/", "lab-certs/r1/")
        (work / "impostor.toml").write_text(toml)
        with open(logs / "impostor.log", "w") as log:
            impostor = subprocess.Popen([sys.executable, "-m", "collective", "run", "--config", "impostor.toml"],
                                        cwd=work, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        background.append(impostor)
        monitor = zenoh.open(zenoh.Config.from_file(str(work / "lab-certs" / "monitor" / "zenoh.json5")))
        try:
            deadline = time.monotonic() + 8
            seen: set[str] = set()
            while time.monotonic() < deadline:
                seen |= {str(r.ok.key_expr).split("/")[2] for r in monitor.liveliness().get("collective/lab/*/alive",
                                                                                             timeout=1) if r.ok}
                time.sleep(0.3)
        finally:
            monitor.close()
        # Its token and its body queries are refused (r1 may speak only for r1): the team
        # never hears of an r3, and the impostor waits for a world that never answers it.
        assert seen == {"r1", "r2"}, seen
        assert impostor.poll() is None and "waiting for a world" in (logs / "impostor.log").read_text()
    finally:
        _stop(background)
