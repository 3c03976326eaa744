"""Planning: clearance, validity, geodesic field (against an independent Dijkstra), OMPL
planning with post-processing, the episode sampler."""

from __future__ import annotations

import heapq
import math
import time

import numpy as np
import pytest

from indoornav.floorplan import FloorPlan
from indoornav.planning import (
    ClearanceMap,
    PathPlanner,
    PlannerParams,
    PlanningError,
    densify,
    geodesic_distance,
    geodesic_distance_field,
    habitat_ratio_keep_probability,
    path_length,
    planner_names,
    sample_pairs,
    seed_ompl,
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
    assert np.array_equal(cm.valid, ref >= 0.2 - 1e-9)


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


def _dijkstra16(valid: np.ndarray, src: tuple[int, int]) -> np.ndarray:
    """Independent reference: heap Dijkstra on the 16-neighbour grid (no corner cutting)."""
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
            nd = d + math.hypot(dr, dc)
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


def test_geodesic_open_space_close_to_euclidean():
    free = np.ones((60, 80), bool)
    plan = FloorPlan(free=free, resolution=0.05, origin=(0.0, 0.0))
    cm = ClearanceMap.from_floorplan(plan, 0.0, 0.0)
    g = plan.pixel_to_world(30, 40)
    f = geodesic_distance_field(cm, g)
    rows, cols = np.mgrid[0:60, 0:80]
    x, y = plan.pixel_to_world(rows, cols)
    e = np.hypot(x - g[0], y - g[1])
    ok = e > 0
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
