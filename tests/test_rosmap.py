"""ROS map_server maps: loading by map_server's convention, extrusion into a stand-in scene."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from indoornav.classes import CLASS_ID
from indoornav.floorplan import FloorPlan
from indoornav.mesh import load_mesh
from indoornav.scenes.rosmap import (
    RosMapError,
    convert_ros_map,
    extrude_map_mesh,
    load_ros_map,
    wall_segments,
    write_ros_map,
)


def write_pgm(path, img):
    h, w = img.shape
    path.write_bytes(f"P5\n# test map\n{w} {h}\n255\n".encode() + img.astype(np.uint8).tobytes())


def write_yaml(path, **doc):
    path.write_text(yaml.safe_dump(doc))


def test_negate_and_origin_follow_map_server(tmp_path):
    # 3 rows x 4 columns; with negate: 1, p = value / 255.
    img = np.array(
        [
            [0, 255, 100, 10],  # p: 0 (free), 1 (occ), 0.392 (unknown), 0.039 (free)
            [200, 0, 0, 0],  # p: 0.784 (occ), free, free, free
            [50, 49, 170, 166],  # p: 0.196 (not < 0.196 -> unknown), 0.192 (free), 0.667 (occ), 0.651 (occ)
        ],
        np.uint8,
    )
    write_pgm(tmp_path / "map.pgm", img)
    write_yaml(
        tmp_path / "map.yaml",
        image="map.pgm",
        resolution=0.5,
        origin=[-2.5, 1.0, 0.0],
        negate=1,
        occupied_thresh=0.65,
        free_thresh=0.196,
    )
    plan = load_ros_map(tmp_path / "map.yaml")
    expect_free = np.array([[1, 0, 0, 1], [0, 1, 1, 1], [0, 1, 0, 0]], bool)
    np.testing.assert_array_equal(plan.free, expect_free)
    assert plan.meta["n_occupied"] == 4 and plan.meta["n_unknown"] == 2
    # map_server: cell (i, j) with i = column, j = H - 1 - image row; its centre is
    # (ox + (i + 0.5) res, oy + (j + 0.5) res). By hand for three pixels:
    #   image (row 0, col 0): i=0, j=2 -> (-2.25, 2.25)
    #   image (row 2, col 3): i=3, j=0 -> (-0.75, 1.25)
    #   image (row 1, col 2): i=2, j=1 -> (-1.25, 1.75)
    for (r, c), (x, y) in {(0, 0): (-2.25, 2.25), (2, 3): (-0.75, 1.25), (1, 2): (-1.25, 1.75)}.items():
        np.testing.assert_allclose(plan.pixel_to_world(r, c), (x, y))
        assert tuple(int(v) for v in plan.world_to_pixel(x, y)) == (r, c)
        assert plan.is_free_world(x, y) == expect_free[r, c]
    # The lower-left corner of the map is the origin; the map spans 2 m x 1.5 m.
    assert plan.extent() == pytest.approx((-2.5, -0.5, 1.0, 2.5))
    assert tuple(int(v) for v in plan.world_to_pixel(-2.5 + 1e-9, 1.0 + 1e-9)) == (2, 0)


def test_negate_zero_and_colour_png(tmp_path):
    import cv2

    grey = np.array([[254, 0], [205, 100]], np.uint8)  # p = 0.004 free, 1 occ, 0.196 unknown, 0.61 unknown
    rgb = np.stack([grey, grey, grey], axis=2)
    rgb[0, 0] = (250, 255, 255)  # average 253 (integer division): still free
    cv2.imwrite(str(tmp_path / "m.png"), rgb)
    write_yaml(
        tmp_path / "m.yaml",
        image="m.png",
        resolution=0.05,
        origin=[0, 0, 0],
        negate=0,
        occupied_thresh=0.65,
        free_thresh=0.196,
    )
    plan = load_ros_map(tmp_path / "m.yaml")
    np.testing.assert_array_equal(plan.free, [[True, False], [False, False]])
    assert plan.meta["n_occupied"] == 1


def test_our_floorplan_yaml_loads_the_same(tmp_path):
    rng = np.random.default_rng(0)
    free = rng.random((30, 40)) > 0.3
    plan = FloorPlan(free=free, resolution=0.05, origin=(-1.25, 3.5))
    plan.save(tmp_path / "fp")
    again = load_ros_map(tmp_path / "fp" / "floorplan.yaml")
    np.testing.assert_array_equal(again.free, free)
    assert again.origin == plan.origin and again.resolution == plan.resolution
    # and map_server files we write round-trip through both readers
    write_ros_map(plan, tmp_path / "ros" / "map.yaml", negate=1)
    np.testing.assert_array_equal(load_ros_map(tmp_path / "ros" / "map.yaml").free, free)
    np.testing.assert_array_equal(FloorPlan.load(tmp_path / "ros" / "map.yaml").free, free)


@pytest.mark.parametrize(
    "doc,key",
    [
        (dict(image="map.pgm", resolution=0.05, origin=[0, 0, 0.3]), "yaw"),
        (dict(image="map.pgm", origin=[0, 0, 0]), "resolution"),
        (dict(image="map.pgm", resolution=-1, origin=[0, 0, 0]), "resolution"),
        (dict(image="map.pgm", resolution=0.05), "origin"),
        (dict(resolution=0.05, origin=[0, 0, 0]), "image"),
        (dict(image="nope.pgm", resolution=0.05, origin=[0, 0, 0]), "nope.pgm"),
        (dict(image="map.pgm", resolution=0.05, origin=[0, 0, 0], free_thresh=0.9, occupied_thresh=0.5), "free_thresh"),
        (dict(image="map.pgm", resolution=0.05, origin=[0, 0, 0], mode="fancy"), "mode"),
        (dict(image="map.pgm", resolution=0.05, origin=[0, 0, 0], negate=2), "negate"),
    ],
)
def test_bad_yaml_names_the_key(tmp_path, doc, key):
    write_pgm(tmp_path / "map.pgm", np.zeros((2, 2)))
    write_yaml(tmp_path / "map.yaml", **doc)
    with pytest.raises(RosMapError, match=key):
        load_ros_map(tmp_path / "map.yaml")


def room_map():
    free = np.zeros((40, 60), bool)
    free[5:35, 5:30] = True  # room A
    free[10:30, 35:55] = True  # room B
    free[18:22, 30:35] = True  # corridor joining them
    free[12:16, 10:14] = False  # a pillar in room A
    return FloorPlan(free=free, resolution=0.05, origin=(2.0, -1.0))


def boundary_length(free):
    """Free/busy cell edges (outside = busy), counted independently of the mesher."""
    p = np.zeros((free.shape[0] + 2, free.shape[1] + 2), bool)
    p[1:-1, 1:-1] = free
    return int((p[1:] != p[:-1]).sum() + (p[:, 1:] != p[:, :-1]).sum())


def test_extruded_walls_sit_on_the_boundary_and_face_free_space():
    plan = room_map()
    mesh = extrude_map_mesh(plan, wall_height=2.5)
    walls = mesh.face_cls == CLASS_ID["wall"]
    assert set(np.unique(mesh.face_cls)) == {CLASS_ID["wall"], CLASS_ID["floor"], CLASS_ID["ceiling"]}
    v = mesh.vertices.astype(np.float64)
    t = mesh.triangles[walls]
    # Total wall length = number of free/busy cell edges x resolution (each quad = 2 triangles).
    seg, _ = wall_segments(plan)
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).sum()
    assert length == pytest.approx(boundary_length(plan.free) * plan.resolution)
    # Merged runs: far fewer quads than cell edges.
    assert len(t) == 2 * len(seg) and len(seg) < boundary_length(plan.free) / 5
    # Each wall triangle's centroid, nudged along its normal, is free; nudged against it, busy.
    c = v[t].mean(axis=1)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.allclose(n[:, 2], 0)
    eps = 0.25 * plan.resolution
    assert plan.is_free_world(c[:, 0] + eps * n[:, 0], c[:, 1] + eps * n[:, 1]).all()
    assert not plan.is_free_world(c[:, 0] - eps * n[:, 0], c[:, 1] - eps * n[:, 1]).any()
    assert v[t][..., 2].min() == pytest.approx(0.0) and v[t][..., 2].max() == pytest.approx(2.5)
    # Floor faces up and covers exactly the free cells; the ceiling faces down over the map.
    full = plan.width * plan.height * plan.resolution**2
    for name, nz, z, want in (("floor", 1, 0.0, plan.free.sum() * plan.resolution**2), ("ceiling", -1, 2.5, full)):
        f = mesh.triangles[mesh.face_cls == CLASS_ID[name]]
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        assert (np.sign(fn[:, 2]) == nz).all()
        assert np.allclose(v[f][..., 2], z)
        area = 0.5 * np.abs(fn[:, 2]).sum()
        assert area == pytest.approx(want)
    fl = mesh.triangles[mesh.face_cls == CLASS_ID["floor"]]
    fc = v[fl].mean(axis=1)
    assert plan.is_free_world(fc[:, 0], fc[:, 1]).all()


def test_convert_ros_map_runs_the_floorplan_builder(tmp_path):
    from indoornav.floorplan import FloorPlanParams, build_floorplan
    from indoornav.scenes.stanford2d3ds import floorplan_agreement

    plan = room_map()
    write_ros_map(plan, tmp_path / "map.yaml")
    info = convert_ros_map(
        tmp_path / "map.yaml", tmp_path / "scene", tmp_path / "fp", wall_height=2.0, points_density=3000
    )
    mesh = load_mesh(tmp_path / "scene" / "mesh.ply", tmp_path / "scene" / "mesh_labels.parquet")
    assert mesh.n_faces == info["n_faces"]
    exact = FloorPlan.load(tmp_path / "fp")
    np.testing.assert_array_equal(exact.free, plan.free)
    rebuilt = build_floorplan(
        tmp_path / "scene" / "points.parquet", tmp_path / "scene" / "rooms.csv", FloorPlanParams()
    )
    # Walls are zero-thickness quads on cell edges, so the rebuilt plan loses about one cell
    # ring along each wall; the rest must agree.
    assert floorplan_agreement(plan, rebuilt)["iou"] >= 0.88


def test_georeferenced_map_is_recentred(tmp_path):
    """A map whose origin is at UTM-like coordinates: the plan, the extruded mesh and the
    points are in a local frame (world = local + world_origin), the cells unchanged."""
    from indoornav.floorplan import FloorPlanParams, build_floorplan
    from indoornav.scenes.stanford2d3ds import floorplan_agreement

    local = room_map()
    far = FloorPlan(free=local.free, resolution=0.05, origin=(500002.0, 4999999.0))
    write_ros_map(far, tmp_path / "map.yaml")
    convert_ros_map(tmp_path / "map.yaml", tmp_path / "scene", tmp_path / "fp", wall_height=2.0, points_density=3000)
    exact = FloorPlan.load(tmp_path / "fp")
    np.testing.assert_array_equal(exact.free, local.free)
    assert exact.meta["world_origin"] == [500000.0, 5000000.0, 0.0]
    assert exact.origin == pytest.approx((2.0, -1.0))
    mesh = load_mesh(tmp_path / "scene" / "mesh.ply", tmp_path / "scene" / "mesh_labels.parquet")
    assert np.abs(mesh.vertices[:, :2]).max() < 10
    rebuilt = build_floorplan(tmp_path / "scene" / "points.parquet", None, FloorPlanParams())
    assert rebuilt.meta["world_origin"] == [500000.0, 5000000.0, 0.0]
    assert floorplan_agreement(local, rebuilt)["iou"] >= 0.88
