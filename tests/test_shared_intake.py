"""What the boards of one process share when they take in a teammate's publication.

Boards that share a team copy (``--transport local``) derive poses, walked cells and the
team's map layers once per publication; every board still ends up where merging its own
copies of the entries, with nothing shared, would have left it (README, "A team in one
process").
"""

import gc
import itertools

import numpy as np
import pytest

from collective.blackboard import Blackboard, Entry
from collective.grid import FULL, TILE, UNKNOWN, Tile
from collective.heading import Heading
from collective.mapping import MappingBoard, MappingConfig
from collective.teamcopy import Log, Shared
from collective.teammap import MergeRule, TeamLayers, TeamMap

TEAM = ["r1", "r2", "r3", "r4", "r5"]


def boards(shared: Shared | None = None, rule: MergeRule = MergeRule.MASTER_COPY) -> dict[str, MappingBoard]:
    """A team's boards, on one clock that counts its readings (the latest rule compares times)."""
    ticks = itertools.count(1)
    return {r: MappingBoard(MappingConfig(r, TEAM, (i, 0, Heading.NORTH), rule=rule, bound=100),
                            clock=lambda: float(next(ticks)), shared=shared) for i, r in enumerate(TEAM)}


def unshared(entries: list[Entry]) -> list[Entry]:
    """The same entries as a robot over the network hears them: fresh objects, no memo."""
    return [Entry.from_wire(e.path, e.to_wire()) for e in entries]


def sees(b: MappingBoard) -> tuple:
    cells = [(x, y) for x in range(-4, 12) for y in range(-4, 12)]
    return (b.map.view.region(-16, -16, 47, 47).tobytes(), b.map.own.region(-16, -16, 47, 47).tobytes(),
            b.map.layers["r1"].region(-16, -16, 47, 47).tobytes(),
            [c for c in cells if c in b.team_walked], sorted(b.teammates().items()))


def publish(sender: MappingBoard, shared: Shared, receivers: list[MappingBoard], base: tuple[int, int]):
    """What a local team does with a robot's publication: the copy takes it once, each
    receiver's board its section."""
    sender.publish()
    pub = sender.blackboard.publication(base)
    for e in pub.delta:
        shared.team.take(e)  # type: ignore[union-attr]
    for b in receivers:
        b.blackboard.adopt(pub, checked=True)
    return pub


@pytest.mark.parametrize("rule", list(MergeRule))
def test_boards_sharing_a_copy_see_what_boards_of_their_own_see(monkeypatch, rule):
    decoded = []
    from_checked = Tile.from_checked.__func__
    monkeypatch.setattr(Tile, "from_checked", classmethod(lambda cls, v: decoded.append(v) or from_checked(cls, v)))
    shared = Shared()
    team = boards(shared, rule)
    twins = boards(rule=rule)
    # r2 saw "a wall" where r1 will drive: r1's track clears it from r2's own layer.
    for b in (team["r2"], twins["r2"]):
        b.map.observe(0, 2, 0, 1, 0, True, now=0.5)
    bases = {r: (0, 0) for r in TEAM}
    tiles = shared_decodes = 0
    moves = [(r, 0, 0) for r in TEAM]  # each robot's start, as a local team shares it first
    moves += [("r1", 0, 1), ("r3", 1, 0), ("r1", 0, 1), ("r2", 1, 0), ("r1", 1, 0)]
    for step, (who, dx, dy) in enumerate(moves):
        for side in (team, twins):
            b = side[who]
            x, y, h = b.pose
            if dx or dy:
                b.map.observe(x, y, dx, dy, step, True, now=float(step + 1))
                b.set_pose(x + dx, y + dy, h)
        before = len(decoded)
        pub = publish(team[who], shared, [team[r] for r in TEAM if r != who], bases[who])
        [b.map.view for b in team.values()]  # every board looks
        bases[who] = pub.top
        tiles += sum(e.path.startswith("map/") for e in pub.delta)
        shared_decodes += len(decoded) - before
        twins[who].publish()
        everything = twins[who].blackboard.delta({}, owners=[who])
        for r in TEAM:
            if r != who:
                twins[r].blackboard.merge(unshared(everything))  # what they hold already is stale
        [b.map.view for b in twins.values()]  # and they look when the others do
    assert tiles and shared_decodes == tiles  # once per tile entry, not once per board
    for r in TEAM:
        assert sees(team[r]) == sees(twins[r]), r
    assert team["r2"].map.view.get(0, 2) == 0
    if rule is MergeRule.MASTER_COPY:  # under the latest rule r1's newer tile already shows it free
        assert team["r2"].map.own.get(0, 2) != FULL
    assert (0, 1) in team["r2"].team_walked and (0, 1) not in team["r1"].team_walked
    assert team["r2"].teammates().keys() == {"r1", "r3", "r4", "r5"}


def test_a_map_made_after_the_team_was_heard_takes_in_all_of_it():
    layers = TeamLayers(["r1", "r2"])
    cells = np.full((TILE, TILE), UNKNOWN, dtype=np.int8)
    cells[3, :5] = 0
    layers.add_tile("r1", Tile(0, 0, cells), 1.0)
    late = TeamMap("r2", ["r1", "r2"], layers=layers)
    assert (late.view.tile(0, 0).cells == cells).all()


def test_a_board_sees_its_own_layer_first_and_the_team_in_order_elsewhere():
    shared = Shared()
    team = boards(shared)
    team["r1"].map.observe(10, 5, 1, 0, 3, False, now=1.0)  # r1: (10..12, 5) free
    team["r3"].map.observe(12, 5, 1, 0, 0, True, now=2.0)  # r3: (12, 5) a wall
    team["r3"].map.observe(40, 40, 1, 0, 2, True, now=3.0)  # far off, where r2 knows nothing
    for who in ("r1", "r3"):  # both publish before anyone looks
        publish(team[who], shared, [team[r] for r in TEAM if r != who], (0, 0))
    assert team["r3"].map.view.get(12, 5) == FULL  # its own copy first
    assert team["r1"].map.view.get(12, 5) == 0 and team["r2"].map.view.get(12, 5) == 0  # r1 before r3
    assert [team["r2"].map.view.get(x, 40) for x in (40, 41, 42)] == [0, 0, FULL]
    assert team["r2"].map.own.get(40, 40) == UNKNOWN  # what the team knows is not r2's own


def test_the_teammate_on_a_cell_is_the_first_named_of_the_live_ones_there():
    team = boards(Shared())
    copy = team["r1"].team
    copy.place("r4", (3, 3, Heading.NORTH))
    copy.place("r2", (3, 3, Heading.EAST))
    assert team["r1"].teammate_at((3, 3)) == "r2" and team["r4"].teammate_at((3, 3)) == "r2"
    assert team["r2"].teammate_at((3, 3)) == "r4"  # not itself
    team["r1"].blackboard.put("team/alive", ["r1", "r3", "r4", "r5"], "runtime")  # r2 is gone
    assert team["r1"].teammate_at((3, 3)) == "r4"
    copy.place("r4", (3, 4, Heading.NORTH))
    assert team["r1"].teammate_at((3, 3)) is None and team["r1"].teammate_at((3, 4)) == "r4"


@pytest.mark.parametrize("how", ["forgets", "changes"])
@pytest.mark.parametrize("changed", [3, 40])
def test_a_tile_that_forgets_or_changes_much_is_composed_afresh(changed, how):
    rng = np.random.default_rng(changed)
    team = ["r1", "r2", "r3"]
    old = rng.integers(-1, 2, (TILE, TILE)).astype(np.int8)
    new = old.copy()
    spots = rng.choice(TILE * TILE, changed, replace=False)
    # A buggy peer's layer forgets cells, or a peer changes its mind about many.
    new.ravel()[spots] = UNKNOWN if how == "forgets" else 1 - np.maximum(old.ravel()[spots], 0)
    m, afresh = TeamMap("r3", team), TeamMap("r3", team)
    afresh.team_layers._update = afresh.team_layers._learn = lambda *args: False  # type: ignore[method-assign]
    for t, cells in enumerate((old, new)):
        for team_map in (m, afresh):
            team_map.add_tile("r1", Tile(0, 0, cells), float(t))
    assert (m.view.tile(0, 0).cells == afresh.view.tile(0, 0).cells).all()
    assert (m.view.tile(0, 0).cells == new).all()


def test_own_listeners_hear_only_own_writes():
    r1, r2 = Blackboard("r1"), Blackboard("r2")
    own, every = [], []
    r2.subscribe(lambda e: own.append(e.owner), own=True)
    r2.subscribe(lambda e: every.append(e.owner))
    r1.put("a", 1)
    r2.put("b", 2)
    r2.adopt(r1.publication(), checked=True)
    r2.merge([Entry("c", 3, "r3", 1, 1.0)])
    assert own == ["r2"] and every == ["r2", "r1", "r3"]


def test_a_record_lets_go_only_of_what_every_reader_has_read(monkeypatch):
    monkeypatch.setattr(Log, "KEPT", 2)
    log: Log[int] = Log()
    ahead, behind = log.cursor(), log.cursor()
    for i in range(6):
        log.append(i)
    assert log.read(ahead) == list(range(6)) and log.start == 0  # ``behind`` has read nothing
    assert log.read(behind) == list(range(6))
    log.append(6)
    assert log.start == 6 and log.items == [6] and log.read(ahead) == [6]
    del behind  # a reader gone holds nothing back
    gc.collect()
    for i in range(7, 12):
        log.append(i)
    assert log.read(ahead) == list(range(7, 12)) and log.start == 7


def test_a_map_made_after_the_record_let_go_composes_what_the_layers_hold(monkeypatch):
    monkeypatch.setattr(Log, "KEPT", 1)
    layers = TeamLayers(["r1", "r2"])
    early = TeamMap("r1", ["r1", "r2"], layers=layers)
    for tx in range(5):
        cells = np.full((TILE, TILE), UNKNOWN, dtype=np.int8)
        cells[1, tx] = FULL
        layers.add_tile("r2", Tile(tx, 0, cells), float(tx))
        early.view  # it keeps up: the record lets go behind it
    assert layers.changes.start > 0
    late = TeamMap("r3", ["r1", "r2", "r3"], layers=layers)
    assert [late.view.get(tx * TILE + tx, 1) for tx in range(5)] == [FULL] * 5
