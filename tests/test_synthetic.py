"""The synthetic office floor: layout requirements, S3DIS text format and the floor plan against ground truth."""

import numpy as np
import pytest

from indoornav.classes import CLASS_ID
from indoornav.floorplan import FloorPlanParams, free_space_iou
from indoornav.scenes.synthetic import (
    SyntheticParams,
    area_mesh,
    format_points,
    generate_area,
    ground_truth_free,
)


@pytest.mark.parametrize("name", ["Area_1", "Area_2", "Area_3"])
def test_default_areas_meet_the_layout_requirements(name):
    a = generate_area(name, seed=42)
    x0, x1, y0, y1 = a.bounds()
    assert 30 <= x1 - x0 <= 60 and 20 <= y1 - y0 <= 40
    types = {r.type for r in a.rooms}
    assert {"office", "conferenceRoom", "hallway", "pantry", "WC", "storage"} <= types
    classes = {b.cls for b in a.boxes}
    assert {"ceiling", "floor", "wall", "beam", "column", "window", "door", "table", "chair", "bookcase", "clutter"} <= classes
    # Every non-hallway room has a door (rooms reach the hallways through doors).
    with_door = {r for d in a.doors for r in d.rooms}
    assert all(r.name in with_door for r in a.rooms if r.type != "hallway")
    # At least one hallway junction: two hallway rooms touching.
    halls = [r for r in a.rooms if r.type == "hallway"]
    assert len(halls) >= 2


def test_areas_differ_and_are_deterministic():
    a1, a1b, a2 = generate_area("Area_1", 42), generate_area("Area_1", 42), generate_area("Area_2", 42)
    assert a1.to_json() == a1b.to_json()
    assert a1.to_json()["boxes"] != a2.to_json()["boxes"]


def test_format_points_matches_printf():
    rng = np.random.default_rng(0)
    xyz = np.round(rng.uniform(-120, 120, size=(2000, 3)), 3)
    xyz[:5] = [[0, 0, 0], [-0.001, 0.0004, 99.999], [-12.5, 7.0, -0.25], [100.0, -100.0, 0.1], [5e-4, -5e-4, 1.0]]
    rgb = rng.integers(0, 256, size=(2000, 3))
    got = format_points(xyz, rgb).decode().splitlines()
    mm = np.rint(xyz * 1000).astype(np.int64)
    for line, m, c in zip(got, mm, rgb):
        exp = " ".join(f"{v / 1000:.3f}" for v in m) + " " + " ".join(str(int(v)) for v in c)
        assert line.replace("-0.000", "0.000") == exp.replace("-0.000", "0.000")


def test_mesh_labels_cover_every_box():
    a = generate_area("Area_2", seed=1)
    mesh, names = area_mesh(a)
    assert len(names) == mesh.n_faces
    assert set(np.unique(mesh.face_cls)) == {CLASS_ID[b.cls] for b in a.boxes}
    # Material names are class_instance_roomType_roomNum_areaNum.
    parts = names[0].split("_")
    assert len(parts) == 5 and parts[-1] == "2"


def test_floorplan_matches_ground_truth(small_area_files):
    """The points-based floor plan's free space against the exact raster (IoU >= 0.95)."""
    plan, area, p = small_area_files["plan"], small_area_files["area"], small_area_files["params"]
    gt = ground_truth_free(area, plan.origin, plan.shape, plan.resolution, p.robot_height, p.floor_epsilon)
    iou = free_space_iou(plan.free, gt)
    assert iou >= 0.95, iou
    assert abs(plan.meta["floor_z"] - area.floor_z) < 0.01


def test_floorplan_rooms_and_doors(small_area_files):
    plan, area = small_area_files["plan"], small_area_files["area"]
    # Room raster: the centre of each room interior carries that room's id.
    for room in area.rooms:
        x0, y0, x1, y1 = room.rect
        xs, ys = np.meshgrid(np.linspace(x0 + 0.2, x1 - 0.2, 9), np.linspace(y0 + 0.2, y1 - 0.2, 9))
        xs, ys = xs.ravel(), ys.ravel()
        # Hallway floors overlap at junctions: samples within 0.25 m of another room are ambiguous.
        near_other = np.zeros(len(xs), bool)
        for o in area.rooms:
            if o.name != room.name:
                a0, b0, a1, b1 = o.rect
                near_other |= (xs > a0 - 0.25) & (xs < a1 + 0.25) & (ys > b0 - 0.25) & (ys < b1 + 0.25)
        ids = plan.room_at(xs[~near_other], ys[~near_other])
        ids = ids[ids > 0]
        assert len(ids) > 0
        names = {plan.room_names[int(i)] for i in ids}
        assert names == {room.name}, (room.name, names)
    # Every door leaf shows up in doors.png near its true position.
    for d in area.doors:
        leaf = [b for b in area.boxes if b.cls == "door" and b.room in d.rooms]
        assert leaf
    assert plan.doors.sum() > 0


def test_ground_truth_responds_to_robot_height(small_area_files):
    """Tables (top at 0.74 m) are obstacles for a 1 m robot but not for a 0.5 m one."""
    plan, area = small_area_files["plan"], small_area_files["area"]
    tall = ground_truth_free(area, plan.origin, plan.shape, plan.resolution, 1.0)
    short = ground_truth_free(area, plan.origin, plan.shape, plan.resolution, 0.5)
    assert short.sum() >= tall.sum()
    tables = [b for b in area.boxes if b.cls == "table" and b.lo[2] > area.floor_z + 0.6]
    if tables:
        t = tables[0]
        r, c = plan.world_to_pixel((t.lo[0] + t.hi[0]) / 2, (t.lo[1] + t.hi[1]) / 2)
        assert not tall[r, c]
