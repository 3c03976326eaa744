"""FloorPlan geometry: the pixel <-> world transform, files, errors."""

import numpy as np
import pytest
import yaml

from indoornav.floorplan import FloorPlan, FloorPlanError, FloorPlanParams, build_floorplan, grid_for_bounds


def _plan(h=40, w=60, res=0.05, origin=(-3.2, 1.45)):
    free = np.zeros((h, w), bool)
    free[5:30, 10:50] = True
    rooms = np.zeros((h, w), np.uint16)
    rooms[free] = 3
    return FloorPlan(free=free, resolution=res, origin=origin, rooms=rooms, doors=np.zeros((h, w), bool), room_names={3: "office_1"})


def test_pixel_world_round_trip_is_exact():
    plan = _plan()
    rows, cols = np.meshgrid(np.arange(plan.height), np.arange(plan.width), indexing="ij")
    x, y = plan.pixel_to_world(rows, cols)
    r2, c2 = plan.world_to_pixel(x, y)
    assert np.array_equal(r2, rows) and np.array_equal(c2, cols)
    # World points anywhere inside a cell map to that cell; continuous coords invert exactly.
    rng = np.random.default_rng(0)
    px = rng.uniform(-3.2, -3.2 + 60 * 0.05, 1000)
    py = rng.uniform(1.45, 1.45 + 40 * 0.05, 1000)
    rf, cf = plan.world_to_pixel_float(px, py)
    bx, by = plan.pixel_to_world(rf, cf)
    assert np.allclose(bx, px, atol=1e-12) and np.allclose(by, py, atol=1e-12)


def test_ros_convention_lower_left_corner():
    """origin is the lower-left corner of the bottom-left pixel; row 0 is the top of the image."""
    plan = _plan()
    x, y = plan.pixel_to_world(plan.height - 1, 0)
    assert np.isclose(x, -3.2 + 0.025) and np.isclose(y, 1.45 + 0.025)
    x, y = plan.pixel_to_world(0, plan.width - 1)
    assert np.isclose(x, -3.2 + 59.5 * 0.05) and np.isclose(y, 1.45 + 39.5 * 0.05)


def test_save_and_load_round_trip(tmp_path):
    plan = _plan()
    plan.meta = {"floor_z": 0.1, "robot_height": 1.0}
    plan.save(tmp_path)
    doc = yaml.safe_load((tmp_path / "floorplan.yaml").read_text())
    for k in ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"):
        assert k in doc
    back = FloorPlan.load(tmp_path)
    assert np.array_equal(back.free, plan.free)
    assert np.array_equal(back.rooms, plan.rooms)
    assert back.origin == pytest.approx(plan.origin) and back.resolution == plan.resolution
    assert back.room_names == {3: "office_1"}
    assert back.meta["floor_z"] == 0.1


def test_raster_too_large_is_refused_before_allocating():
    p = FloorPlanParams(resolution=0.0001)
    with pytest.raises(FloorPlanError, match="floorplan.resolution.*max_cells"):
        grid_for_bounds(0, 100, 0, 100, p)


@pytest.mark.parametrize("key,value", [("resolution", 0), ("resolution", -0.05), ("robot_height", 0), ("min_points", 0)])
def test_bad_parameters_name_the_key(key, value):
    p = FloorPlanParams(**{key: value})
    with pytest.raises(FloorPlanError, match=f"floorplan.{key}"):
        p.validate()


def test_area_without_floor_points_is_a_clear_error(tmp_path):
    import pyarrow as pa

    from indoornav.artifacts import write_parquet_atomic

    n = 100
    t = pa.table({"x": np.zeros(n, np.float32), "y": np.zeros(n, np.float32), "z": np.zeros(n, np.float32),
                  "cls": np.full(n, 2, np.uint8), "room": np.ones(n, np.int32)})
    write_parquet_atomic(t, tmp_path / "points.parquet")
    with pytest.raises(FloorPlanError, match="no floor points"):
        build_floorplan(tmp_path / "points.parquet", None)


def test_points_on_the_upper_bound_get_a_cell_with_zero_margin():
    p = FloorPlanParams(resolution=0.05, margin=0.0)
    origin, (h, w) = grid_for_bounds(0.0, 1.0, 0.0, 0.5, p)
    plan = FloorPlan(free=np.zeros((h, w), bool), resolution=0.05, origin=origin)
    r, c = plan.world_to_pixel(np.array([0.0, 1.0]), np.array([0.0, 0.5]))
    assert plan.in_bounds(r, c).all()


# -- coverage-aware plans (real scans as they come) --------------------------------------

SPARSE = {"width_range": [14.0, 16.0], "depth_range": [11.0, 13.0], "density": 400.0}


def _robot_pieces(free, radius_cells=3, min_m2=0.5, res=0.05):
    """Connected pieces of the space a robot of about radius_cells can stand in."""
    import cv2

    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_cells + 1,) * 2)
    n, _, st, _ = cv2.connectedComponentsWithStats(cv2.erode(free.astype(np.uint8), k), connectivity=8)
    return int((st[1:, cv2.CC_STAT_AREA] * res * res >= min_m2).sum())


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_sparse_occluded_scan_gives_the_true_free_space(tmp_path, seed):
    """About 100 floor points per m^2 with scan shadows behind furniture (one scanner per room):
    free-space IoU >= 0.9 against ground truth at the default 0.05 m and one connected free space."""
    from indoornav.floorplan import free_space_iou
    from indoornav.artifacts import write_parquet_atomic
    from indoornav.scenes.synthetic import SyntheticParams, generate_area, ground_truth_free, sparse_scan_points

    area = generate_area(f"Area_{seed}", seed=seed, params=SyntheticParams.from_config(SPARSE))
    t = sparse_scan_points(area, floor_density=100.0, seed=seed)
    write_parquet_atomic(t, tmp_path / "points.parquet")
    p = FloorPlanParams()
    plan = build_floorplan(tmp_path / "points.parquet", None, p)
    gt = ground_truth_free(area, plan.origin, plan.shape, plan.resolution, p.robot_height, p.floor_epsilon)
    n_floor = int((t.column("cls").to_numpy() == 1).sum())
    assert 80 <= n_floor / (gt.sum() * 0.05**2) <= 110  # floor points per m^2 of true free floor
    iou = free_space_iou(plan.free, gt)
    print(f"sparse scan Area_{seed}: {n_floor / (gt.sum() * 0.05**2):.0f} floor points/m^2, coverage "
          f"{plan.meta['coverage']:.0%}, free-space IoU {iou:.3f}, robot-connected pieces {_robot_pieces(plan.free)}")
    assert iou >= 0.9, iou
    assert _robot_pieces(plan.free) == _robot_pieces(gt) == 1
    assert not (plan.free & plan.unknown).any()
    # The unknown outside the building stays unknown (205), not busy.
    assert plan.unknown[0].all() and plan.unknown[:, -1].all()
    # Low coverage is said, with the keys to change.
    assert any("floor coverage is low" in w and "floorplan.resolution" in w and "floorplan.hole_size" in w
               for w in plan.meta["warnings"])
    # Without the coverage handling (the old rule: free only where a floor point is) the plan is speckle.
    old = build_floorplan(tmp_path / "points.parquet", None, FloorPlanParams(hole_size=0, support_radius=0))
    print(f"  without closing: IoU {free_space_iou(old.free, gt):.3f}, {old.meta['free_pieces']} pieces")
    assert free_space_iou(old.free, gt) < 0.5
    assert any("free space falls into" in w and "pieces" in w for w in old.meta["warnings"])


def test_unknown_is_205_in_the_png_and_never_free(tmp_path):
    from indoornav.artifacts import read_png

    plan = _plan()
    unknown = np.zeros(plan.shape, bool)
    unknown[30:, :] = True
    plan.free[unknown] = False
    plan.unknown = unknown
    plan.save(tmp_path)
    img = read_png(tmp_path / "floorplan.png")
    assert set(np.unique(img)) == {0, 205, 255}
    assert (img[unknown] == 205).all()
    back = FloorPlan.load(tmp_path)
    assert np.array_equal(back.free, plan.free) and np.array_equal(back.unknown, unknown)
    assert np.array_equal(back.busy, ~plan.free & ~unknown)
    x, y = back.pixel_to_world(np.array([10, 35, 2, 0]), np.array([20, 20, 2, 1000]))
    assert list(back.cell_state(x, y)) == ["free", "unknown", "busy", "outside"]


def test_holes_are_closed_within_the_floor_only():
    """A shadow beside free floor is closed; a pocket enclosed by obstacles alone (inside a
    bookcase) and a pocket wider than hole_size stay unknown; unknown touching the border stays."""
    from indoornav.floorplan import supported_free_space

    h, w = 120, 160
    floor = np.zeros((h, w), bool)
    floor[10:110, 10:150] = True
    busy = np.zeros((h, w), bool)
    busy[9, 9:151] = busy[110, 9:151] = busy[9:111, 9] = busy[9:111, 150] = True  # outer walls
    floor[20:30, 20:40] = False  # a shadow 0.5 m wide beside free floor
    floor[60:100, 60:110] = False  # an unscanned patch 2 m wide
    floor[20:30, 100:120] = False
    busy[19, 99:121] = busy[30, 99:121] = busy[19:31, 99] = busy[19:31, 120] = True  # a bookcase's sides
    p = FloorPlanParams(hole_size=1.5)
    free, unknown, _, stats = supported_free_space(floor, busy, p, support=0.0)
    assert free[20:30, 20:40].all()
    assert unknown[20:30, 100:120].all() and unknown[65:95, 65:105].all()
    assert unknown[0].all() and not free[0].any()
    assert stats["filled_cells"] == 200
