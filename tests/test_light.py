"""Light targets in worlds, the SRF08 light model, and light in the simulator and the emulator."""

import os
import statistics
from pathlib import Path

import pytest

from collective.drivers.brainstem.bodies import emulated_bodies
from collective.heading import SIDES, Heading
from collective.light import PEAK, added_light, in_sight, sight_lines
from collective.sim.body import AMBIENT_LIGHT, team_bodies
from collective.sim.models import NOISE
from collective.sim.world import BUNDLED, WorldError, load_world, parse_world

MOVINGAI = Path(os.environ["COLLECTIVE_MOVINGAI"])  # found by conftest.py
CORRIDOR = "; light_range_cells: 4\n#########\n#>......#\n#########\n"


def bodies(text: str, targets: list[tuple[int, int]] = (), noise: str = "none"):
    world = parse_world(text, "t", "t.world")
    world.targets = list(targets) or world.targets
    return team_bodies(world, world.starts, [f"r{i + 1}" for i in range(len(world.starts))], NOISE[noise], 1)


# -- targets in worlds -------------------------------------------------------------------------
def test_star_cells_are_targets_on_free_cells_and_the_range_is_a_header_setting():
    w = parse_world("; light_range_cells: 4\n######\n#>.*.#\n#*...#\n######\n", "t", "t.world")
    assert w.targets == [(3, 1), (1, 2)] and w.light_range_cells == 4
    assert not w.is_blocked(3, 1) and not w.is_blocked(1, 2)
    assert parse_world("###\n#>#\n###\n", "t", "t.world").light_range_cells == 6  # the documented default
    assert all(load_world(name).targets == [] for name in BUNDLED)


@pytest.mark.parametrize("text, line, message", [
    ("#####\n#>#*#\n#####\n", 2, "target in column 4 is walled in"),
    ("; light_range_cells: 2.5\n###\n#>#\n###\n", 1, "whole number"),
    ("; light_range_cells: 0\n###\n#>#\n###\n", 1, "must be more than 0"),
])
def test_a_bad_target_or_range_names_file_and_line(text, line, message):
    with pytest.raises(WorldError, match=message) as err:
        parse_world(text, "bad", "bad.world")
    assert str(err.value).startswith(f"bad.world:{line}: ") and "\n" not in str(err.value)


@pytest.mark.parametrize("name", [*BUNDLED, str(MOVINGAI / "room-32-32-4.map"), str(MOVINGAI / "maze-32-32-4.map")],
                         ids=lambda w: Path(w).stem)
def test_placed_targets_are_reachable_distinct_apart_and_follow_the_seed(name):
    world = load_world(name)
    placed = world.with_targets(3, seed=5)
    region = world.target_region()
    assert len(placed.targets) == 3 and all(region[y, x] for x, y in placed.targets)
    assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) >= 2
               for i, a in enumerate(placed.targets) for b in placed.targets[i + 1:])
    assert not {(x, y) for x, y, _ in world.starts} & set(placed.targets)
    assert world.with_targets(3, seed=5).targets == placed.targets
    assert world.with_targets(3, seed=6).targets != placed.targets
    assert world.targets == []  # the world itself is left as it was


def test_more_targets_than_room_is_a_clear_error():
    tiny = parse_world("######\n#>.*.#\n######\n", "tiny", "tiny.world")
    assert len(tiny.with_targets(0, 1).targets) == 1
    with pytest.raises(WorldError, match=r"^tiny.world: has 4 reachable cells, room for only 0 more targets"):
        tiny.with_targets(1, 1)
    with pytest.raises(WorldError, match="cannot place -1"):
        tiny.with_targets(-1, 1)


# -- the model ---------------------------------------------------------------------------------
def test_light_rises_as_a_target_gets_closer_and_only_toward_it():
    far_to_near = [added_light(d, 0, Heading.EAST, 6) for d in range(7, -1, -1)]
    assert far_to_near[0] == 0.0 and far_to_near == sorted(far_to_near) and far_to_near[-1] == PEAK
    assert added_light(-2, 0, Heading.EAST, 6) == 0.0 and added_light(0, 3, Heading.EAST, 6) == 0.0
    assert 0 < added_light(2, 2, Heading.EAST, 6) < added_light(2, 0, Heading.EAST, 6)
    assert added_light(0, 0, Heading.NORTH, 6) == added_light(0, 0, Heading.WEST, 6) == PEAK


def test_walls_block_light_but_it_squeezes_past_a_single_corner():
    def walls(*cells):
        return lambda x, y: (x, y) in cells

    assert in_sight(walls(), (0, 0), (3, 0)) and not in_sight(walls((2, 0)), (0, 0), (3, 0))
    assert in_sight(walls((1, 0)), (0, 0), (1, 1))            # one corner cell blocked: through the other
    assert not in_sight(walls((1, 0), (0, 1)), (0, 0), (1, 1))  # both blocked: no light
    a, b = sight_lines(3, 1)  # passes exactly through the corner between (1, 1) and (2, 0)
    assert {a[1], b[1]} == {(1, 1), (2, 0)} and a[0] == b[0] == (1, 0) and a[2] == b[2] == (2, 1)


def test_a_simulated_sensor_reads_ambient_plus_what_targets_in_sight_add():
    _, (body,) = bodies(CORRIDOR, [(4, 1)])
    assert body.spec().light_range_cells == 4
    readings = []
    for _ in range(3):
        readings.append(body.light("front"))
        assert body.light("back") == AMBIENT_LIGHT  # the target is ahead
        body.forward(None)
    assert readings == [round(AMBIENT_LIGHT + added_light(d, 0, Heading.EAST, 4)) for d in (3, 2, 1)]
    assert readings == sorted(readings)
    # now on it
    assert [body.light(s) for s in SIDES] == [AMBIENT_LIGHT + PEAK] * 4


def test_beyond_the_range_or_behind_a_wall_a_target_adds_nothing():
    _, (body,) = bodies(CORRIDOR, [(6, 1)])  # five cells ahead, range four
    assert body.light("front") == AMBIENT_LIGHT
    _, (walled,) = bodies("#######\n#>.#..#\n#######\n", [(4, 1)])
    assert walled.light("front") == AMBIENT_LIGHT


def test_realistic_light_has_fixed_photocell_biases_noise_and_rare_glints():
    _, (body,) = bodies("#####\n#>..#\n#####\n", noise="realistic")
    samples = {s: [body.light(s) for _ in range(3000)] for s in SIDES}
    means = {s: statistics.mean(v) for s, v in samples.items()}
    assert all(abs(m - AMBIENT_LIGHT) < 15 for m in means.values()) and len({round(m) for m in means.values()}) > 1
    assert all(2 < statistics.pstdev([v for v in vs if v < AMBIENT_LIGHT + 30]) < 4 for vs in samples.values())
    glints = sum(v > AMBIENT_LIGHT + PEAK / 2 for vs in samples.values() for v in vs)
    assert 0 < glints < 60  # about one reading in 740
    _, (again,) = bodies("#####\n#>..#\n#####\n", noise="realistic")
    assert statistics.mean(again.light("front") for _ in range(3000)) == pytest.approx(means["front"], abs=0.5)


def test_the_emulated_srf08_answers_register_1_with_the_same_model():
    world = parse_world(CORRIDOR, "t", "t.world")
    world.targets = [(3, 1)]
    physics, (sim,) = team_bodies(world, world.starts, ["r1"], NOISE["none"], 1)
    with emulated_bodies(physics, NOISE["none"], 1) as (stem_body,):
        over_bytes = [stem_body.light(s) for s in SIDES]
    assert over_bytes == [sim.light(s) for s in SIDES]
    assert over_bytes[0] == round(AMBIENT_LIGHT + added_light(2, 0, Heading.EAST, 4)) > AMBIENT_LIGHT
