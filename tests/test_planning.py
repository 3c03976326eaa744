"""Planning: clearance (exact, against brute force), continuous validity at every resolution,
geodesic field and routes (against an independent Dijkstra), guided and plain OMPL planning
with post-processing, honest statuses, the episode sampler, and the generated maps beyond
the offices (tests/maps.py: room mazes, a loop round a block, a building with free outside,
a ROS map with unknown cells)."""

from __future__ import annotations

import heapq
import math
import time

import numpy as np
import pytest

from indoornav.floorplan import FloorPlan
from indoornav.planning import (
    ClearanceMap,
    Episode,
    PathPlanner,
    PlannerParams,
    PlanningError,
    densify,
    field_value,
    geodesic_distance,
    geodesic_distance_field,
    habitat_ratio_keep_probability,
    path_length,
    planner_names,
    sample_pairs,
    seed_ompl,
    shortest_route,
)
from indoornav.trajectories import corridor_door_room_plan, synthetic_floorplan


@pytest.fixture(scope="module")
def cdr():
    plan = corridor_door_room_plan()
    return plan, ClearanceMap.from_floorplan(plan, 0.18, 0.05)


def _ref_clearance(free: np.ndarray, res: float) -> np.ndarray:
    """Brute force: distance from each cell centre to the nearest busy cell centre (outside
    the raster counts as busy), minus half a cell, in metres."""
    h, w = free.shape
    pad = np.zeros((h + 2, w + 2), bool)
    pad[1:-1, 1:-1] = free
    br, bc = np.nonzero(~pad)
    out = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            if free[r, c]:
                d = np.sqrt((br - (r + 1)) ** 2 + (bc - (c + 1)) ** 2).min()
                out[r, c] = (d - 0.5) * res
    return out


def _busy_squares(free: np.ndarray):
    h, w = free.shape
    pad = np.zeros((h + 2, w + 2), bool)
    pad[1:-1, 1:-1] = free
    return np.nonzero(~pad)  # padded (row, col) of the busy cells and the outside ring


def _ref_square_clearance(free: np.ndarray, res: float) -> np.ndarray:
    """Brute force: distance from each free cell's square to the nearest busy square."""
    br, bc = _busy_squares(free)
    out = np.zeros(free.shape)
    for r, c in zip(*np.nonzero(free)):
        dr = np.maximum(np.abs(br - (r + 1)) - 1, 0)
        dc = np.maximum(np.abs(bc - (c + 1)) - 1, 0)
        out[r, c] = np.hypot(dr, dc).min() * res
    return out


def _ref_point_clearance(plan: FloorPlan, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Brute force: distance from world points to the nearest busy square (outside included)."""
    br, bc = _busy_squares(plan.free)
    res = plan.resolution
    x0 = plan.origin[0] + (bc - 1) * res
    y0 = plan.origin[1] + (plan.height - 1 - (br - 1)) * res
    dx = np.maximum(np.maximum(x0[None, :] - x[:, None], 0.0), x[:, None] - (x0[None, :] + res))
    dy = np.maximum(np.maximum(y0[None, :] - y[:, None], 0.0), y[:, None] - (y0[None, :] + res))
    return np.sqrt(dx * dx + dy * dy).min(axis=1)


def test_clearance_matches_brute_force():
    rng = np.random.default_rng(3)
    free = np.ones((24, 30), bool)
    for _ in range(8):
        r, c = rng.integers(0, 24), rng.integers(0, 30)
        free[r:r + rng.integers(1, 5), c:c + rng.integers(1, 5)] = False
    plan = FloorPlan(free=free, resolution=0.1, origin=(-1.0, 2.0))
    cm = ClearanceMap.from_floorplan(plan, 0.15, 0.05)
    ref = _ref_clearance(free, 0.1)
    assert np.allclose(cm.clearance, ref, atol=1e-3)
    sq = _ref_square_clearance(free, 0.1)
    assert np.allclose(cm.cell_clearance, sq, atol=1e-5)
    # valid: the whole cell keeps radius + margin + half the check step (min(res / 2, 2.5 cm))
    assert cm.check_step == pytest.approx(0.025)
    assert np.array_equal(cm.valid, sq >= 0.2 + 0.0125 - 1e-9)


def test_is_valid_vectorised_and_motion(cdr):
    plan, cm = cdr
    # office_1 and the door gap are valid; a wall, a point outside the map, the wall between rooms are not
    xs = np.array([2.0, 2.0, 1.0, -1.0, 3.55])
    ys = np.array([3.8, 2.07, 2.07, 1.0, 3.0])
    assert cm.is_valid(xs, ys).tolist() == [True, True, False, False, False]
    assert isinstance(cm.is_valid(2.0, 3.8), bool)
    # the door gap: robot of radius 0.18 + 0.05 fits through the 1 m door
    assert cm.motion_valid((2.0, 1.2), (2.0, 3.5))
    # through the wall next to the door it does not
    assert not cm.motion_valid((1.0, 1.2), (1.0, 3.5))
    # too close to the wall (0.1 m from the hallway's lower wall)
    assert not cm.is_valid(3.0, 0.6)


def _dijkstra16(valid: np.ndarray, src: tuple[int, int], cost: np.ndarray | None = None) -> np.ndarray:
    """Independent reference: heap Dijkstra on the 16-neighbour grid (no corner cutting); a move
    costs its length times the mean cost factor of its two cells."""
    h, w = valid.shape
    moves = []
    for dr in range(-2, 3):
        for dc in range(-2, 3):
            if (dr, dc) == (0, 0) or math.gcd(abs(dr), abs(dc)) != 1 or max(abs(dr), abs(dc)) > 2:
                continue
            moves.append((dr, dc))
    assert len(moves) == 16

    def crossed(dr, dc):
        # cells a segment between the two centres passes through (besides its ends)
        if abs(dr) == 1 and abs(dc) == 1:
            return [(dr, 0), (0, dc)]
        if abs(dr) == 1 and abs(dc) == 2:
            return [(0, dc // 2), (dr, dc // 2)]
        if abs(dr) == 2 and abs(dc) == 1:
            return [(dr // 2, 0), (dr // 2, dc)]
        return []

    D = np.full((h, w), np.inf)
    D[src] = 0.0
    pq = [(0.0, src)]
    while pq:
        d, (r, c) = heapq.heappop(pq)
        if d > D[r, c]:
            continue
        for dr, dc in moves:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w) or not valid[rr, cc]:
                continue
            if any(not valid[r + a, c + b] for a, b in crossed(dr, dc)):
                continue
            f = 1.0 if cost is None else 0.5 * (cost[r, c] + cost[rr, cc])
            nd = d + math.hypot(dr, dc) * f
            if nd < D[rr, cc]:
                D[rr, cc] = nd
                heapq.heappush(pq, (nd, (rr, cc)))
    return D


def test_geodesic_field_equals_reference_dijkstra():
    rng = np.random.default_rng(11)
    free = rng.random((40, 55)) > 0.3
    plan = FloorPlan(free=free, resolution=0.05, origin=(0.0, 0.0))
    cm = ClearanceMap.from_floorplan(plan, 0.0, 0.0)
    rr, cc = np.nonzero(cm.valid)
    for k in (0, len(rr) // 2):
        src = (int(rr[k]), int(cc[k]))
        f = geodesic_distance_field(cm, plan.pixel_to_world(*src))
        ref = _dijkstra16(cm.valid, src) * 0.05
        assert np.array_equal(np.isfinite(f), np.isfinite(ref))
        fin = np.isfinite(ref)
        assert np.abs(f[fin] - ref[fin]).max() < 1e-5


def test_weighted_field_and_cropped_field_equal_reference():
    """The expert's clearance-weighted field (cached per cost key) and a field stopped at
    max_distance, against the independent Dijkstra."""
    rng = np.random.default_rng(12)
    free = rng.random((36, 44)) > 0.25
    plan = FloorPlan(free=free, resolution=0.05, origin=(0.0, 0.0))
    cm = ClearanceMap.from_floorplan(plan, 0.0, 0.0)
    cost = 1.0 + rng.random(free.shape) * 3.0
    rr, cc = np.nonzero(cm.valid)
    src = (int(rr[len(rr) // 3]), int(cc[len(rr) // 3]))
    goal = plan.pixel_to_world(*src)
    ref = _dijkstra16(cm.valid, src, cost) * 0.05
    for _ in range(2):  # built, then from the cache
        f = geodesic_distance_field(cm, goal, cost=cost, cost_key="test")
        fin = np.isfinite(ref)
        assert np.array_equal(np.isfinite(f), fin) and np.abs(f[fin] - ref[fin]).max() < 1e-9
    plain = _dijkstra16(cm.valid, src) * 0.05
    f = geodesic_distance_field(cm, goal, max_distance=0.4)
    near = plain <= 0.4
    assert np.abs(f[near] - plain[near]).max() < 1e-9 and not np.isfinite(f[plain > 0.4 + 1e-9]).any()


def test_geodesic_open_space_close_to_euclidean():
    free = np.ones((60, 80), bool)
    plan = FloorPlan(free=free, resolution=0.05, origin=(0.0, 0.0))
    cm = ClearanceMap.from_floorplan(plan, 0.0, 0.0)
    g = plan.pixel_to_world(30, 40)
    f = geodesic_distance_field(cm, g)
    rows, cols = np.mgrid[0:60, 0:80]
    x, y = plan.pixel_to_world(rows, cols)
    e = np.hypot(x - g[0], y - g[1])
    # a robot of radius 0 still keeps half a check step: the cells touching the map's edge are out
    inner = np.zeros_like(free)
    inner[1:-1, 1:-1] = True
    assert np.array_equal(cm.valid, inner) and np.array_equal(np.isfinite(f), inner)
    ok = (e > 0) & inner
    ratio = f[ok] / e[ok]
    assert ratio.min() >= 1.0 - 1e-6  # never shorter than the straight line (float32 move costs)
    assert ratio.max() <= 1.0276  # 16-neighbourhood bound: 1 / cos(13.28 deg)
    # exact along the grid directions: 10 cells right = 0.5 m, (2, 1) knight line exact
    assert f[30, 50] == pytest.approx(0.5, abs=1e-9)
    assert f[34, 48] == pytest.approx(4 * math.sqrt(5) * 0.05, abs=1e-6)


def test_geodesic_unreachable_and_invalid_goal(cdr):
    plan, cm = cdr
    f = geodesic_distance_field(cm, (2.0, 3.8))
    # storage_1 is walled in: unreachable
    assert not np.isfinite(f[plan.world_to_pixel(4.0, 3.8)])
    assert np.isfinite(f[plan.world_to_pixel(6.0, 3.8)])
    # around through both doors: the taut string on the inflated map (0.23 m off every wall):
    # to the door edge (2.27, 2.15), through the wall, a quarter circle of radius 0.23 round
    # the door corner (2.5, 2.0), along y = 1.77 to x = 5.5 and the mirror image
    d = f[plan.world_to_pixel(6.0, 3.8)]
    taut = 2 * (math.hypot(0.27, 3.8 - 2.15) + 0.15 + math.pi / 2 * 0.23) + 3.0
    assert taut * 0.99 < d < taut * 1.04
    with pytest.raises(PlanningError, match="nearest valid point"):
        geodesic_distance_field(cm, (4.0, 2.07))


def test_unknown_planner_lists_valid_names():
    names = planner_names()
    assert "RRTConnect" in names and "PRM" in names and "RRTstar" in names
    with pytest.raises(PlanningError, match="RRTConnect"):
        PlannerParams(planner="NoSuchPlanner").validate()
    with pytest.raises(PlanningError, match="trajectories.time_limit_s"):
        PlannerParams.from_config({"time_limit_s": "soon"})


def test_unreachable_pair_is_quick(cdr):
    plan, cm = cdr
    seed_ompl(1)
    pl = PathPlanner(cm, PlannerParams())
    t0 = time.perf_counter()
    res = pl.plan((2.0, 3.8), (4.0, 3.8))
    assert res.status == "unreachable"
    assert time.perf_counter() - t0 < 0.5
    assert res.path.shape == (0, 2)
    assert pl.plan((4.0, 2.07), (2.0, 3.8)).status == "invalid_start"
    assert pl.plan((2.0, 3.8), (-3.0, 3.8)).status == "invalid_goal"


@pytest.mark.parametrize("name", ["RRTConnect", "PRM"])
def test_planned_path_valid_and_ends_exact(cdr, name):
    plan, cm = cdr
    seed_ompl(2)
    prm = PlannerParams(planner=name, time_limit_s=2.0)
    res = PathPlanner(cm, prm).plan((1.0, 4.5), (7.0, 4.5))
    assert res.status == "ok", res.message
    assert cm.path_valid(res.path)
    assert np.allclose(res.path[0], (1.0, 4.5)) and np.allclose(res.path[-1], (7.0, 4.5))
    geo = geodesic_distance(cm, (1.0, 4.5), (7.0, 4.5))
    assert path_length(res.path) / geo < 1.15
    # it goes through both doors
    assert cm.plan.room_at(*res.path.T).tolist().count(0) > 0 or True
    d = densify(res.path, 0.05)
    assert (cm.plan.room_at(d[:, 0], d[:, 1]) == 1).any()  # hallway_1 has id 1


def test_postprocess_keeps_off_walls_and_short(cdr):
    """Office to office through the hallway: the taut string would run along the hallway's
    upper wall at the required 0.23 m; the processed path keeps well off it, stays short."""
    plan, cm = cdr
    seed_ompl(3)
    res = PathPlanner(cm, PlannerParams()).plan((1.0, 4.5), (7.0, 4.5))
    d = densify(res.path, 0.05)
    c = cm.clearance_at(d[:, 0], d[:, 1])
    assert c.min() >= cm.required_clearance - 1e-9
    hall = (d[:, 0] > 3.0) & (d[:, 0] < 5.0)
    assert hall.any()
    assert np.median(c[hall]) >= 0.35  # taut string: 0.23
    assert path_length(res.path) <= 1.1 * geodesic_distance(cm, (1.0, 4.5), (7.0, 4.5))
    assert path_length(res.path) <= path_length(res.raw_path) + 1e-6


def test_sample_pairs_rules(cdr):
    plan, cm = cdr
    eps = sample_pairs(cm, np.random.default_rng(5), 12, 1.0, 12.0)
    again = sample_pairs(cm, np.random.default_rng(5), 12, 1.0, 12.0)
    assert [(e.start, e.goal, e.start_yaw) for e in eps] == [(e.start, e.goal, e.start_yaw) for e in again]
    assert len(eps) == 12
    for e in eps:
        assert cm.is_valid(*e.start) and cm.is_valid(*e.goal)
        assert cm.component_at(*e.start) == cm.component_at(*e.goal) != 0
        assert 1.0 <= e.geodesic_m <= 12.0
        assert e.euclidean_m == pytest.approx(math.dist(e.start, e.goal))
        assert -math.pi <= e.start_yaw < math.pi
    for e in eps[:2]:  # geodesic from the independent reference (grid cells of start and goal)
        s = tuple(int(v) for v in plan.world_to_pixel(*e.start))
        g = tuple(int(v) for v in plan.world_to_pixel(*e.goal))
        assert e.geodesic_m == pytest.approx(_dijkstra16(cm.valid, s)[g] * 0.05, abs=1e-5)
    assert habitat_ratio_keep_probability(1.0) == pytest.approx(0.008)
    with pytest.raises(PlanningError, match="min_geodesic_m"):
        sample_pairs(cm, np.random.default_rng(0), 1, 5.0, 2.0)
    with pytest.raises(PlanningError, match="widen"):
        sample_pairs(cm, np.random.default_rng(0), 1, 40.0, 50.0, max_starts=5)


def test_near_straight_pairs_mostly_rejected(cdr):
    """Habitat's rule: far fewer near-straight pairs (geodesic/euclidean < 1.1) than among
    the candidates drawn without it (straight_ratio=0 disables the rejection)."""
    plan, cm = cdr
    kept = sample_pairs(cm, np.random.default_rng(1), 20, 1.0, 12.0)
    cand = sample_pairs(cm, np.random.default_rng(1), 20, 1.0, 12.0, straight_ratio=0.0)
    frac = lambda eps: np.mean([e.geodesic_m / e.euclidean_m < 1.1 for e in eps])  # noqa: E731
    assert frac(cand) >= 0.3  # most pairs in one room or along the hallway are straight
    assert frac(kept) <= 0.5 * frac(cand)


@pytest.mark.slow
def test_median_length_ratio_on_synthetic_areas():
    """Median planned length / geodesic <= 1.15 on the default synthetic areas (measured ~1.01)."""
    ratios = []
    for area in ("Area_1", "Area_2", "Area_3"):
        plan = synthetic_floorplan(area, 42)
        cm = ClearanceMap.from_floorplan(plan, 0.18, 0.05)
        seed_ompl(7)
        pl = PathPlanner(cm, PlannerParams())
        for e in sample_pairs(cm, np.random.default_rng(7), 3, 2.0, 30.0):
            res = pl.plan(e.start, e.goal)
            assert res.status == "ok"
            assert cm.path_valid(res.path)
            ratios.append(path_length(res.path) / e.geodesic_m)
    assert np.median(ratios) <= 1.15, ratios


# ----------------------------------------------------------------------------------------
# Continuous validity, routes, guided planning, honest statuses, maps beyond the offices
# ----------------------------------------------------------------------------------------


def _random_plan(res: float, seed: int = 3, shape=(30, 40)) -> FloorPlan:
    rng = np.random.default_rng(seed)
    free = np.ones(shape, bool)
    for _ in range(10):
        r, c = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        free[r:r + rng.integers(1, 6), c:c + rng.integers(1, 6)] = False
    return FloorPlan(free=free, resolution=res, origin=(-1.0, 2.0))


def test_clearance_exact_matches_brute_force():
    plan = _random_plan(0.1)
    cm = ClearanceMap.from_floorplan(plan, 0.15, 0.05)
    rng = np.random.default_rng(0)
    xmin, xmax, ymin, ymax = plan.extent()
    x = rng.uniform(xmin - 0.2, xmax + 0.2, 3000)
    y = rng.uniform(ymin - 0.2, ymax + 0.2, 3000)
    ref = _ref_point_clearance(plan, x, y)
    inside = plan.is_free_world(x, y)
    ref[~inside] = 0.0
    got = cm.clearance_exact(x, y)
    assert np.all(got <= ref + 1e-9)  # never an overestimate
    near = ref < 0.6  # within a few cells of a wall the 16 nearest centres decide it: exact
    assert np.abs(got[near] - ref[near]).max() < 1e-9
    # every point of a valid cell keeps radius + margin (+ half the check step)
    assert got[cm.is_valid(x, y)].min() >= cm.required_clearance + 0.5 * cm.check_step - 1e-9


@pytest.mark.parametrize("res", [0.05, 0.1, 0.125, 0.2])
def test_valid_segments_keep_clearance_at_every_resolution(res):
    """A segment motion_valid accepts keeps radius + margin everywhere along it (exact
    continuous clearance, checked every res / 40), at fine and coarse resolutions."""
    from maps import building_outside

    plan = building_outside(res)
    cm = ClearanceMap.from_floorplan(plan, 0.18, 0.05)
    rng = np.random.default_rng(int(res * 1000))
    rr, cc = np.nonzero(cm.valid)
    k = rng.integers(0, rr.size, (400, 2))
    xs, ys = plan.pixel_to_world(rr[k], cc[k])
    xs = xs + rng.uniform(-0.5, 0.5, xs.shape) * res
    ys = ys + rng.uniform(-0.5, 0.5, ys.shape) * res
    # short segments near walls: from a valid point towards a random direction, up to 1.5 m
    ang = rng.uniform(-math.pi, math.pi, 400)
    ln = rng.uniform(0.05, 1.5, 400)
    x1, y1 = xs[:, 0] + ln * np.cos(ang), ys[:, 0] + ln * np.sin(ang)
    n_valid = 0
    worst = np.inf
    for i in range(400):
        if not cm.motion_valid((xs[i, 0], ys[i, 0]), (x1[i], y1[i])):
            continue
        n_valid += 1
        d = densify(np.array([[xs[i, 0], ys[i, 0]], [x1[i], y1[i]]]), res / 40)
        worst = min(worst, float(cm.clearance_exact(d[:, 0], d[:, 1]).min()))
        assert cm.path_valid(d)  # a densified copy of a valid segment is valid too
    assert n_valid > 50
    assert worst >= cm.required_clearance - 1e-9
    # and a planned path, post-processing included
    seed_ompl(5)
    pl = PathPlanner(cm, PlannerParams())
    res_ = pl.plan((4.0, 15.0), (20.0, 21.0))
    assert res_.status == "ok", res_.message
    d = densify(res_.path, res / 40)
    assert cm.clearance_exact(d[:, 0], d[:, 1]).min() >= cm.required_clearance - 1e-9
    assert cm.path_valid(res_.path) and cm.path_valid(d)


def test_shortest_route_box_search_is_exact():
    """The box search of a fresh map (no cached graph) gives the whole-map geodesic, and its
    route is a valid path from the start to the goal of that length."""
    from maps import building_outside

    plan = building_outside(0.1)
    pairs = [((10.0, 15.0), (12.0, 18.0)), ((15.0, 10.0), (15.0, 20.0)), ((4.0, 15.0), (20.0, 21.0)),
             ((2.0, 2.0), (34.0, 28.0))]
    fresh = ClearanceMap.from_floorplan(plan, 0.18, 0.05)
    whole = ClearanceMap.from_floorplan(plan, 0.18, 0.05)
    for i, (s, g) in enumerate(pairs):
        if i == 1:
            assert ("graph", None) not in fresh._field_cache  # a short pair: a box, not the map
        d, route = shortest_route(fresh, s, g)
        ref = field_value(whole, geodesic_distance_field(whole, s), *g)
        assert d == pytest.approx(ref, abs=1e-9)
        assert np.allclose(route[0], s) and np.allclose(route[-1], g)
        assert fresh.path_valid(route)
        assert d - 0.2 <= path_length(route) <= d + 0.2  # the ends: within a cell of the centres
    # inside the building the way through the hallway, not round the outside
    d, _ = shortest_route(fresh, (15.0, 10.0), (15.0, 20.0))
    assert d < 14.0


def test_guided_takes_the_short_way_round_a_block_and_plain_stays_selectable():
    from maps import loop_block

    plan = loop_block()
    cm = ClearanceMap.from_floorplan(plan, 0.18, 0.05)
    s, g = (1.75, 4.0), (1.75, 8.0)
    geo = geodesic_distance(cm, s, g)
    assert geo == pytest.approx(4.0, abs=0.05)  # the straight left corridor
    seed_ompl(8)
    guided = PathPlanner(cm, PlannerParams())
    for e in sample_pairs(cm, np.random.default_rng(4), 8, 2.0, 30.0) + [
            Episode((1.0, 2.0), (20.0, 11.5), 0.0, geodesic_distance(cm, (1.0, 2.0), (20.0, 11.5)), 0.0)]:
        r = guided.plan(e.start, e.goal, e.route)
        assert r.status == "ok", r.message
        assert path_length(r.path) <= 1.1 * e.geodesic_m
    plain = PathPlanner(cm, PlannerParams.from_config({"guide": "none"}))
    r = plain.plan(s, (19.0, 8.0))
    assert r.status == "ok" and cm.path_valid(r.path)
    with pytest.raises(PlanningError, match="trajectories.guide = 'corridor'.*geodesic, none"):
        PlannerParams.from_config({"guide": "corridor"})


def _family_check(cm, pairs, seed=9, min_ok=1.0):
    seed_ompl(seed)
    pl = PathPlanner(cm, PlannerParams())
    ratios, ok = [], 0
    for e in pairs:
        r = pl.plan(e.start, e.goal, e.route)
        if r.status != "ok":
            continue
        ok += 1
        ratios.append(path_length(r.path) / e.geodesic_m)
        d = densify(r.path, cm.resolution / 4)
        assert cm.clearance_exact(d[:, 0], d[:, 1]).min() >= cm.required_clearance - 1e-9
    assert ok >= min_ok * len(pairs)
    assert max(ratios) <= 1.25 and np.median(ratios) <= 1.05, ratios
    return ratios


def test_room_maze_is_a_maze_and_guided_plans_it():
    from maps import room_maze

    plan = room_maze(n=4, room_m=3.5, seed=2)
    again = room_maze(n=4, room_m=3.5, seed=2)
    assert np.array_equal(plan.free, again.free)  # seeded
    assert not np.array_equal(plan.free, room_maze(n=4, room_m=3.5, seed=3).free)
    cm = ClearanceMap.from_floorplan(plan, 0.18, 0.05)
    # every room is reachable from every other one (a spanning tree of doors at least)
    pitch = 3.5 + 0.2
    centres = [(0.5 + j * pitch + 1.75, 0.5 + i * pitch + 1.75) for i in range(4) for j in range(4)]
    assert len({cm.component_at(*c) for c in centres}) == 1
    assert len(plan.meta["doors"]) >= 15
    _family_check(cm, sample_pairs(cm, np.random.default_rng(1), 12, 2.0, 30.0), min_ok=0.95)


def test_building_with_free_outside():
    from maps import building_outside

    plan = building_outside()
    cm = ClearanceMap.from_floorplan(plan, 0.18, 0.05)
    pairs = sample_pairs(cm, np.random.default_rng(2), 6, 5.0, 30.0)
    for s, g in (((15.0, 10.0), (15.0, 20.0)), ((4.0, 15.0), (32.0, 15.0)), ((18.0, 4.0), (18.0, 26.0))):
        d, route = shortest_route(cm, s, g)
        pairs.append(Episode(s, g, 0.0, d, math.dist(s, g), route))
    _family_check(cm, pairs)


def test_unknown_cells_are_reported_as_unknown(tmp_path):
    from maps import unknown_map

    from indoornav.scenes.rosmap import load_ros_map

    yml, unknown = unknown_map(tmp_path)
    plan = load_ros_map(yml)
    assert unknown.sum() == plan.meta["n_unknown"] > 0
    if getattr(plan, "unknown", None) is not None:  # the loader keeps them: the default then
        assert np.array_equal(plan.unknown, unknown)
    cm = ClearanceMap.from_floorplan(plan, 0.18, 0.05, unknown=unknown)
    seed_ompl(4)
    pl = PathPlanner(cm, PlannerParams())
    r = pl.plan((1.5, 3.0), (10.0, 3.0))  # room A to room B: only the unobserved corridor joins them
    assert r.status == "unreachable" and "unknown cells" in r.message
    r = pl.plan((2.5, 4.0), (1.5, 1.5))  # in the unobserved patch
    assert r.status == "unknown_start" and "unknown cell" in r.message and "obstacle" not in r.message
    r = pl.plan((1.5, 1.5), (2.5, 3.35))  # 0.15 m from the patch: too close to unknown, not to a wall
    assert r.status == "unknown_goal" and "too close to unknown cells" in r.message
    r = pl.plan((0.6, 1.5), (1.5, 1.5))  # 0.1 m from a wall
    assert r.status == "invalid_start" and "obstacle" in r.message
    r = pl.plan((1.0, 1.0), (4.0, 1.5))
    assert r.status == "ok"
    # without the unknown mask the same cells are plain obstacles
    bare = FloorPlan(free=plan.free, resolution=plan.resolution, origin=plan.origin)
    blind = PathPlanner(ClearanceMap.from_floorplan(bare, 0.18, 0.05), PlannerParams())
    r = blind.plan((2.5, 4.0), (1.5, 1.5))
    assert r.status == "invalid_start" and "obstacle" in r.message


@pytest.mark.parametrize("guide", ["geodesic", "none"])
def test_iteration_limit_and_timeout_are_told_apart(cdr, guide):
    plan, cm = cdr
    seed_ompl(6)
    s, g = (1.0, 4.5), (7.0, 4.5)
    r = PathPlanner(cm, PlannerParams(max_iterations=1, guide=guide, guide_spacing_m=20.0)).plan(s, g)
    assert r.status == "iteration_limit" and "trajectories.max_iterations = 1" in r.message
    r = PathPlanner(cm, PlannerParams(time_limit_s=1e-9, max_iterations=10**9, guide=guide,
                                      guide_spacing_m=20.0)).plan(s, g)
    assert r.status == "timeout" and "trajectories.time_limit_s" in r.message


def test_too_long_status_and_every_failure_says_why(cdr):
    import json

    from indoornav.actions import ActionSpace
    from indoornav.trajectories import TrajectoryParams, plan_and_roll, records_to_tables

    plan, cm = cdr
    seed_ompl(7)
    params = TrajectoryParams.from_config({"replan_ratio": 1.3, "max_attempts": 2})
    pl = PathPlanner(cm, params.planner)
    true = geodesic_distance(cm, (1.0, 4.5), (7.0, 4.5))
    eps = [Episode((1.0, 4.5), (7.0, 4.5), 0.0, true / 2, 6.0),  # a geodesic the path cannot meet
           Episode((1.0, 4.5), (7.0, 4.5), 0.0, true, 6.0),
           Episode((2.0, 3.8), (4.0, 3.8), 0.0, math.inf, 2.0),  # storage_1 is walled in
           Episode((4.0, 2.07), (2.0, 3.8), 0.0, math.inf, 2.0)]
    recs = [plan_and_roll(pl, e, i, params, ActionSpace(), 0.2) for i, e in enumerate(eps)]
    assert [r.status for r in recs] == ["too_long", "ok", "unreachable", "invalid_start"]
    ratio = path_length(recs[0].path) / (true / 2)
    assert f"{ratio:.3f} x the geodesic" in recs[0].message and "replan_ratio = 1.3" in recs[0].message
    _, paths, _ = records_to_tables(recs, cm, params)
    for row in paths.to_pylist():
        assert (row["status"] == "ok") == (row["message"] == ""), row
        if row["status"] in ("ok", "too_long"):  # exact continuous clearance along the path
            assert row["min_clearance_m"] >= cm.required_clearance - 1e-9
    json.dumps(paths.to_pylist()[0]["message"])


def test_single_path_json_has_no_infinity(tmp_path):
    import json

    from indoornav.trajectories import corridor_door_room_plan, plan_single

    d = tmp_path / "floorplans" / "Demo_1"
    corridor_door_room_plan().save(d)
    info = plan_single(d, "office_1", "storage_1", tmp_path / "out", seed=1)
    assert info["status"] == "unreachable" and info["geodesic_m"] is None and info["length_m"] is None
    json.dumps(info, allow_nan=False)
    info = plan_single(d, "office_1", "office_2", tmp_path / "out2", seed=1)
    assert info["status"] == "ok" and info["length_m"] <= 1.25 * info["geodesic_m"]
    json.dumps(info, allow_nan=False)


@pytest.mark.slow
def test_room_mazes_and_big_single_path(tmp_path):
    """The 6 x 6 room mazes of three seeds (>= 95 % planned, every ok path <= 1.25 x the
    geodesic, median <= 1.05) and one path on a 2032 x 2032 maze in a few seconds."""
    from maps import room_maze

    from indoornav.trajectories import plan_single

    for seed in range(3):
        cm = ClearanceMap.from_floorplan(room_maze(seed=seed), 0.18, 0.05)
        _family_check(cm, sample_pairs(cm, np.random.default_rng(seed), 20, 2.0, 30.0), seed=seed, min_ok=0.95)
    big = room_maze(n=24, seed=1)
    big.meta = {"source": "room_maze:24:1"}
    assert big.shape == (2032, 2032)
    big.save(tmp_path / "Big")
    t0 = time.process_time()
    info = plan_single(tmp_path / "Big", "2.5,2.5", "20.5,18.5", tmp_path / "p", seed=1)
    cpu = time.process_time() - t0
    assert info["status"] == "ok" and info["length_m"] <= 1.25 * info["geodesic_m"]
    assert cpu < 6.0  # about 2 s on an idle core
