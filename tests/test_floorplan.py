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

    from indoornav.io import write_parquet_atomic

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
