"""Where the shared MovingAI maps are, for every test that maps them.

They live outside the repository (``../shared/worlds/movingai`` beside the checkout, as
CI lays it out); ``COLLECTIVE_MOVINGAI`` points elsewhere. The suite stops with a clear
message rather than skipping the maps the issues' acceptance bars are measured on.
It also puts this folder on the path, for the tests' shared harness (``team_harness``).
"""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # for team_harness


def _movingai() -> Path | None:
    if os.environ.get("COLLECTIVE_MOVINGAI"):
        return Path(os.environ["COLLECTIVE_MOVINGAI"])
    for base in (ROOT, *ROOT.parents):
        candidate = base / "shared" / "worlds" / "movingai"
        if candidate.is_dir():
            return candidate
    return None


def pytest_configure(config: pytest.Config) -> None:
    found = _movingai()
    if found is None or not (found / "room-32-32-4.map").is_file():
        raise pytest.UsageError("MovingAI maps not found: put the project's shared/ folder beside the "
                                "checkout (../shared/worlds/movingai) or set COLLECTIVE_MOVINGAI")
    os.environ["COLLECTIVE_MOVINGAI"] = str(found)
