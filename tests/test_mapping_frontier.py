"""Frontier search: cycle counts against a plain breadth-first search, paths, stands."""

from __future__ import annotations

from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from collective.grid import EMPTY, FULL, UNKNOWN, OccupancyGrid
from collective.heading import Heading, step
from collective.mapping.coordination import DRIFT, GAIN, RIVAL_COST, Claim, bound_beyond, choose, value
from collective.mapping.frontier import Planner, is_stand


def grid_of(cells: np.ndarray) -> OccupancyGrid:
    g = OccupancyGrid()
    h, w = cells.shape
    g.region(0, 0, w - 1, h - 1)[...] = cells
    return g


def state_cycles(cells: np.ndarray, start: tuple[int, int], heading: Heading) -> dict[tuple[tuple[int, int], Heading], int]:
    """Cycles to every (cell, heading) state (a move forward or a quarter turn each), by a plain BFS."""
    h, w = cells.shape
    first = (start, heading)
    seen = {first: 0}
    queue = deque([first])
    while queue:
        (cell, hd) = state = queue.popleft()
        nxt = [(cell, hd.left()), (cell, hd.right())]
        ahead = step(cell, hd)
        if 0 <= ahead[0] < w and 0 <= ahead[1] < h and cells[ahead[1], ahead[0]] == EMPTY:
            nxt.append((ahead, hd))
        for s in nxt:
            if s not in seen:
                seen[s] = seen[state] + 1
                queue.append(s)
    return seen


def cycles(cells: np.ndarray, start: tuple[int, int], heading: Heading) -> dict[tuple[int, int], int]:
    """Cycles to every cell, facing any way."""
    out: dict[tuple[int, int], int] = {}
    for (cell, _), d in state_cycles(cells, start, heading).items():
        out[cell] = min(d, out.get(cell, d))
    return out


maps = st.integers(0, 10 ** 6).map(lambda seed: np.random.default_rng(seed).choice(
    np.array([UNKNOWN, EMPTY, EMPTY, EMPTY, FULL], dtype=np.int8), size=(11, 13)))


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(cells=maps, heading=st.sampled_from(list(Heading)), limit=st.sampled_from([3, 6, 40]))
def test_both_searches_count_cycles_like_a_plain_search(cells, heading, limit):
    cells = cells.copy()
    cells[5, 6] = EMPTY
    truth = cycles(cells, (6, 5), heading)
    view = grid_of(cells)
    planner = Planner(sight=1)
    found = planner.reach(view, (6, 5), heading, limit)
    for (x, y), d in truth.items():
        if d <= found.limit:
            assert found.dist[y - found.y0, x - found.x0] == d
    assert np.isfinite(found.dist).sum() == sum(1 for d in truth.values() if d <= found.limit)
    near = planner.near(view, (6, 5), heading, min(limit, 6))
    for (x, y), d in truth.items():
        if d <= near.limit:
            assert near.dist[y - near.y0, x - near.x0] == d
    # A path to any reached stand is a walk of neighbouring free cells, as long as the count says.
    xs, ys, steps = found.reached_stands()
    for x, y, d in list(zip(xs, ys, steps))[:5]:
        path = found.path((int(x), int(y)))
        walk = [(6, 5), *path]
        assert path[-1] == (x, y) and all(cells[c[1], c[0]] == EMPTY for c in path)
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in zip(walk, walk[1:]))
        assert len(path) <= d


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(seed=st.integers(0, 10 ** 6), heading=st.sampled_from(list(Heading)), far=st.booleans())
def test_the_wave_counts_every_state_like_a_plain_search(seed, heading, far):
    """With no stand to stop it, the bit-plane wave reaches exactly the (cell, heading)
    states a plain search reaches within its cycles, each at the same count, and a way
    back from any reached cell is a walk of free neighbours (no row runs into the next,
    no bit falls off the box's edge onto the other side), for the near search's square
    box and for a far search's box clipped by the map's edge off centre."""
    rng = np.random.default_rng(seed)
    limit, side = (9, 17) if far else (6, 13)
    cells = np.where(rng.random((side, side)) < rng.uniform(0.05, 0.4), FULL, EMPTY).astype(np.int8)
    here = (side - 3, 4) if far else (limit, limit)  # far: a 12 x 14 box, cut by the map's edges
    cells[here[1], here[0]] = EMPTY
    truth = {k: d for k, d in state_cycles(cells, here, heading).items() if d <= limit}
    view = grid_of(cells)
    planner = Planner(sight=1)
    found = (planner.reach if far else planner.near)(view, here, heading, limit)
    assert 1 + sum(bin(b).count("1") for planes in found.waves for b in planes) == len(truth)
    for ((x, y), hd), d in truth.items():
        assert found.cycles_to((x, y), int(hd)) == d
    assert found.limit == limit or (found.complete and not far)
    for (x, y), _ in list(truth)[:: max(1, len(truth) // 12)]:
        path = found.path((x, y))
        walk = [here, *path]
        assert (path[-1] if path else here) == (x, y) and len(path) <= found.dist[y - found.y0, x - found.x0]
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in zip(walk, walk[1:]))
        assert all(cells[c[1], c[0]] == EMPTY for c in path)


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(cells=maps, heading=st.sampled_from(list(Heading)))
def test_the_stands_reached_come_in_row_order_with_their_cycles_and_not_the_start(cells, heading):
    """What a choice's ties go by: the stands a search reached, in row-major order,
    each at its cycles, the start left out even when it is a stand itself (a spent
    stand still beside the unknown: the near search goes on to a stand it can move to)."""
    cells = cells.copy()
    cells[5, 6] = EMPTY
    cells[4, 6] = UNKNOWN  # the start is a stand
    view = grid_of(cells)
    planner = Planner(sight=1)
    for found in (planner.reach(view, (6, 5), heading, 40), planner.near(view, (6, 5), heading, 6)):
        ok = found.stands & np.isfinite(found.dist)
        ok[5 - found.y0, 6 - found.x0] = False
        i, j = np.nonzero(ok)
        xs, ys, steps = found.reached_stands()
        assert xs.tolist() == (j + found.x0).tolist() and ys.tolist() == (i + found.y0).tolist()
        assert steps.tolist() == found.dist[i, j].tolist()
        assert (6, 5) not in zip(xs.tolist(), ys.tolist())
    near = planner.near(view, (6, 5), heading, 6)
    assert len(near.reached_stands()[0]) or near.complete or near.limit == 6


def test_a_stand_sees_the_unknown_along_a_row_and_not_through_a_body():
    cells = np.full((3, 12), FULL, dtype=np.int8)
    cells[1, 1:10] = EMPTY
    cells[1, 10] = UNKNOWN
    view = grid_of(cells)
    assert is_stand(view, (2, 1), sight=8) and not is_stand(view, (1, 1), sight=8)
    planner = Planner(sight=8)
    found = planner.reach(view, (1, 1), Heading.EAST, 40)
    xs, _, _ = found.reached_stands()
    assert set(xs.tolist()) == set(range(2, 10))
    # A body at (6, 1) stops the sonar: only cells beyond it would see the unknown, and
    # the body's cell itself cannot be stood on.
    found = planner.reach(view, (1, 1), Heading.EAST, 40, blocked={(6, 1)})
    assert len(found.reached_stands()[0]) == 0
    # A stand the robot stood on without learning counts only if it borders the unknown.
    planner.spent.add((5, 1))
    xs, _, _ = planner.reach(view, (1, 1), Heading.EAST, 40).reached_stands()
    assert 5 not in xs.tolist() and 9 in xs.tolist()


def _far_unknown(seed: int) -> tuple[np.ndarray, list[Claim], np.ndarray]:
    """A 40x44 floor with scattered walls, known but for a few unknown patches (its stands
    are few and mostly far from the middle, where the search starts), teammates' claims
    beside some of the patches, and teammates (rivals) here and there."""
    rng = np.random.default_rng(seed)
    cells = np.where(rng.random((40, 44)) < 0.15, FULL, EMPTY).astype(np.int8)
    claims = []
    for k in range(rng.integers(1, 5)):
        y, x = int(rng.integers(0, 37)), int(rng.integers(0, 41))
        cells[y:y + 3, x:x + 3] = UNKNOWN
        if rng.random() < 0.7:
            claims.append(Claim(f"r{k + 2}", (x + int(rng.integers(-2, 5)), y - 1), int(rng.integers(0, 40))))
    rivals = np.stack([rng.integers(0, 44, 4), rng.integers(0, 40, 4)], axis=1)[:int(rng.integers(0, 5))]
    return cells, claims, rivals


@settings(max_examples=80, deadline=None, derandomize=True, database=None)
@given(world=st.integers(0, 10 ** 6).map(_far_unknown), heading=st.sampled_from(list(Heading)))
def test_a_choice_that_stops_searching_early_is_as_good_as_searching_everything(world, heading):
    """The bounded search (stopped as soon as no stand beyond can do better) picks a
    stand worth as much as the best of a search of the whole map, finds none only when
    that search finds none worth anything, and says nothing is left only when it
    reaches no stand at all."""
    cells, claims, rivals = world
    here = (20, 20)
    cells[here[1], here[0]] = EMPTY
    view = grid_of(cells)
    got = choose(Planner(sight=1), view, here, heading, "r1", claims, rivals=rivals)
    whole = Planner(sight=1).reach(view, here, heading, 10 ** 4)
    assert whole.complete
    xs, ys, steps = whole.reached_stands()
    values = value(xs, ys, steps, claims, rivals, "r1")
    best = values.max(initial=-np.inf)
    if got.target is None:
        assert best == -np.inf
        if not got.standby:  # "nothing is left": a whole-map search reaches no stand either
            assert len(xs) == 0
    else:
        i = next(k for k in range(len(xs)) if (xs[k], ys[k]) == got.target)
        assert values[i] == best
        assert len(got.path) <= steps[i]  # the path to it is a quickest one (turns are not cells)


def test_a_stand_beyond_the_search_is_bounded_by_its_distance_and_the_claims_that_surely_come_first():
    xs, ys = np.array([30]), np.array([0])

    def best(farther, claims):
        bound, low = bound_beyond(xs, ys, (0, 0), farther, claims)
        return bound[0], low[0]
    assert best(5, []) == (GAIN - 30, 30)
    assert best(40, []) == (GAIN - 41, 41)  # at least the radius, plus one
    sure = [Claim("r2", (30, 1), 4)]  # four cycles from it, while we need thirty at least
    assert best(5, sure)[0] == -np.inf
    unsure = [Claim("r2", (30, 1), 35)]  # might come after us: not counted
    assert best(5, unsure)[0] == GAIN - 30
    # A teammate 20 cells from the stand is surely nearer than our thirty; one 31 away may not be.
    nearer, farther = np.array([[30, 20]]), np.array([[30, 31]])
    assert bound_beyond(xs, ys, (0, 0), 5, [], nearer)[0][0] == GAIN - 30 - RIVAL_COST
    assert bound_beyond(xs, ys, (0, 0), 5, [], farther)[0][0] == GAIN - 30


def test_a_stand_ahead_worth_more_than_one_beside_is_taken_though_a_far_claim_discounts_it():
    """The stand ahead (one cycle) loses a seventh to a claim nine cells off; the one
    beside (two cycles) loses nothing. Ahead is still worth more, and is taken."""
    cells = np.full((5, 6), FULL, dtype=np.int8)
    cells[2, 2] = cells[2, 3] = cells[1, 2] = EMPTY  # the robot, the stand ahead, the stand beside (left)
    cells[3, 3] = cells[0, 2] = UNKNOWN
    claim = [Claim("r2", (12, 2), 0)]  # 9 cells from (3, 2), 11 from (2, 1); it gets there first
    got = choose(Planner(sight=1), grid_of(cells), (2, 2), Heading.EAST, "r1", claim)
    ahead, beside = value(np.array([3, 2]), np.array([2, 1]), np.array([1, 2]), claim, np.zeros((0, 2), int), "r1")
    assert beside == GAIN - 2 < ahead < GAIN - 1
    assert got.target == (3, 2)


def test_a_robot_leaves_the_nearer_stand_to_a_teammate_nearer_to_it_and_fans_out():
    """A corridor unknown at both ends: the east stand is nearer (ahead), but a teammate
    in an alcove is nearer to it, wherever that teammate is going; the robot turns west,
    to the stand it is the nearest robot to. Counting no rivals, it goes east."""
    cells = np.full((4, 16), FULL, dtype=np.int8)
    cells[1, 1:15] = EMPTY
    cells[2, 13] = EMPTY  # an alcove off the corridor, where the teammate is
    cells[1, 0] = cells[1, 15] = UNKNOWN  # stands (1, 1) and (14, 1)
    view = grid_of(cells)
    alone = choose(Planner(sight=1), view, (9, 1), Heading.EAST, "r1", [], blocked={(13, 2)})
    assert alone.target == (14, 1)
    mate = np.array([[13, 2]])  # 2 cells from the east stand; the robot needs 5 cycles
    fanned = choose(Planner(sight=1), view, (9, 1), Heading.EAST, "r1", [], blocked={(13, 2)}, rivals=mate)
    assert fanned.target == (1, 1)
    assert fanned.path[-1] == (1, 1) and len(fanned.path) == 8


def test_a_robot_standing_by_is_given_the_first_cells_toward_the_nearest_stand():
    """Every stand is a teammate's (it is nearer): the robot stands by, and the choice
    carries the first DRIFT cells of the way there, from the search it made anyway."""
    cells = np.full((3, 12), FULL, dtype=np.int8)
    cells[1, 1:7] = EMPTY
    cells[1, 7:] = UNKNOWN  # a corridor east, unknown at its end: the stand is (6, 1)
    mate = [Claim("r2", (6, 1), 1)]
    got = choose(Planner(sight=1), grid_of(cells), (1, 1), Heading.EAST, "r1", mate)
    assert got.standby and got.target is None
    assert got.path == [(x, 1) for x in range(2, 2 + DRIFT)]
    cells[1, 7:] = FULL  # nothing is left at all: no way to drift
    got = choose(Planner(sight=1), grid_of(cells), (1, 1), Heading.EAST, "r1", mate)
    assert (got.target, got.path, got.standby) == (None, [], False)
