"""Unlabelled scans: readers, up axis / floor / ceiling detection, floor plans, reconstruction."""

from __future__ import annotations

import numpy as np
import pytest

from indoornav.classes import CLASS_ID
from indoornav.floorplan import FloorPlanParams, build_floorplan
from indoornav.scenes.stanford2d3ds import floorplan_agreement, write_points
from indoornav.scenes.unlabelled import (
    UnlabelledError,
    detect_frame,
    load_unlabelled,
    read_scan,
    reconstruct_mesh,
    rotation_to_z,
    unlabelled_to_scene,
)


def rot(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


@pytest.fixture(scope="module")
def synthetic_points():
    synth = pytest.importorskip("indoornav.scenes.synthetic")
    params = synth.SyntheticParams(width_range=(14.0, 16.0), depth_range=(10.0, 12.0), density=900.0)
    area = synth.generate_area("Area_1", seed=3, params=params)
    xyz, rgb, cls = [], [], []
    for room in area.room_names():
        for key, chunks in synth.sample_room_points(area, room, seed=3).items():
            c = CLASS_ID[key.rsplit("_", 1)[0]]
            for p, col in chunks:
                xyz.append(p)
                rgb.append(col)
                cls.append(np.full(len(p), c, np.uint8))
    return np.concatenate(xyz), np.concatenate(rgb), np.concatenate(cls)


def table(xyz, rgb, cls):
    import pyarrow as pa

    n = len(xyz)
    return pa.table(
        {
            "x": pa.array(xyz[:, 0].astype(np.float32)),
            "y": pa.array(xyz[:, 1].astype(np.float32)),
            "z": pa.array(xyz[:, 2].astype(np.float32)),
            "r": pa.array(rgb[:, 0]),
            "g": pa.array(rgb[:, 1]),
            "b": pa.array(rgb[:, 2]),
            "cls": pa.array(cls),
            "instance": pa.array(np.zeros(n, np.int32)),
            "room": pa.array(np.zeros(n, np.int32)),
        }
    )


def write_ply(path, xyz, rgb=None):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    if rgb is not None:
        pc.colors = o3d.utility.Vector3dVector(rgb / 255.0)
    o3d.io.write_point_cloud(str(path), pc)


@pytest.mark.parametrize("up", ["auto", "z"])
def test_tilted_shifted_scan_gives_the_labelled_floorplan(tmp_path, synthetic_points, up):
    xyz, rgb, cls = synthetic_points
    write_points(table(xyz, rgb, cls), tmp_path / "labelled.parquet")
    params = FloorPlanParams()
    truth = build_floorplan(tmp_path / "labelled.parquet", None, params)

    # Tilt by 12 degrees about a horizontal axis, turn by 30 degrees, shift.
    R = rot([1.0, 2.0, 0.0], 12.0) @ rot([0, 0, 1], 30.0)
    shift = np.array([3.0, -7.0, 1.5])
    A = np.eye(4)
    A[:3, :3], A[:3, 3] = R, shift
    write_ply(tmp_path / "scan.ply", xyz @ R.T + shift, rgb)

    t, frame, mesh = load_unlabelled(tmp_path / "scan.ply", up=up)
    assert mesh is None and t.num_rows == len(xyz)
    # The detected frame undoes the tilt: C = frame o applied is a turn about z plus a shift.
    C = frame.transform @ A
    assert np.degrees(np.arccos(np.clip(C[2, 2], -1, 1))) < 0.3
    floor_truth = float(np.median(xyz[cls == CLASS_ID["floor"], 2]))
    assert abs(C[2, 3] + floor_truth) < 0.01  # the true floor lands at z = 0
    # Floor / ceiling labels agree with the truth on most points.
    got = t.column("cls").to_numpy()
    for name in ("floor", "ceiling"):
        true = cls == CLASS_ID[name]
        assert (got[true] == CLASS_ID[name]).mean() > 0.97, name
    write_points(t, tmp_path / "unlabelled.parquet")
    plan = build_floorplan(tmp_path / "unlabelled.parquet", None, params)
    # Compare in the truth's frame: b_to_a maps the new frame back (inverse of C in x-y).
    Ci = np.linalg.inv(C)
    r = floorplan_agreement(truth, plan, b_to_a=Ci)
    assert r["iou"] >= 0.9, r


def test_y_up_mesh_with_auto_up(tmp_path):
    """A box room as a y-up OBJ mesh: the up axis is found and floor/ceiling labelled."""
    from indoornav.mesh import LabelledMesh
    from indoornav.scenes.stanford2d3ds import write_semantic_obj

    from mesh_utils import box

    parts = [box((0, 0, 0), (8, 6, 2.8)), box((2, 2, 0), (3, 3.5, 0.75)), box((5, 1, 0), (6.2, 1.6, 1.8))]
    v = np.concatenate([p[0] for p in parts])
    t = np.concatenate([p[1] + 8 * i for i, p in enumerate(parts)])
    m = LabelledMesh(v, t, np.full((len(v), 3), 128), np.zeros(len(t)), np.zeros(len(t)), np.zeros(len(t)))
    write_semantic_obj(m, ["clutter_1_office_1_1"] * len(t), tmp_path / "scan.obj")  # written y-up
    tab, frame, mesh = load_unlabelled(tmp_path / "scan.obj", up="auto", mesh_density_per_m2=400)
    # The y axis of the file is up (written y-up), and the floor is at y = 0 there.
    np.testing.assert_allclose(np.abs(frame.up_in_source), [0, 1, 0], atol=1e-3)
    assert frame.ceiling_z == pytest.approx(2.8, abs=0.02)
    z = mesh.vertices[:, 2]
    assert z.min() == pytest.approx(0.0, abs=0.02) and z.max() == pytest.approx(2.8, abs=0.02)
    fc = mesh.vertices[mesh.triangles].mean(axis=1)[:, 2]
    assert (mesh.face_cls[fc < 0.01] == CLASS_ID["floor"]).all()
    assert (mesh.face_cls[fc > 2.79] == CLASS_ID["ceiling"]).all()


def test_readers_agree(tmp_path):
    import open3d as o3d

    rng = np.random.default_rng(0)
    xyz = rng.random((500, 3)) * [5, 4, 3]
    rgb = rng.integers(0, 256, (500, 3)).astype(np.uint8)
    np.savetxt(tmp_path / "a.xyz", np.c_[xyz, rgb], fmt="%.6f %.6f %.6f %d %d %d")
    np.savetxt(tmp_path / "b.csv", xyz, fmt="%.6f", delimiter=",", header="x,y,z", comments="")
    write_ply(tmp_path / "c.ply", xyz, rgb)
    o3d.io.write_point_cloud(str(tmp_path / "d.pcd"), o3d.io.read_point_cloud(str(tmp_path / "c.ply")))
    for name in ("a.xyz", "b.csv", "c.ply", "d.pcd"):
        s = read_scan(tmp_path / name)
        np.testing.assert_allclose(s.xyz, xyz, atol=1e-5, err_msg=name)
        if name != "b.csv":
            np.testing.assert_array_equal(s.rgb, rgb, err_msg=name)
    with pytest.raises(UnlabelledError, match="unknown scan format"):
        (tmp_path / "e.las").write_bytes(b"x")
        read_scan(tmp_path / "e.las")
    (tmp_path / "f.xyz").write_text("1 2 3\n4 nan 6\n" + "1 1 1\n" * 10)
    with pytest.raises(UnlabelledError, match="line 2"):
        read_scan(tmp_path / "f.xyz")


def test_rotation_to_z():
    for u in ([0, 0, 1], [0, 0, -1], [1, 0, 0], [0.3, -0.2, 0.9]):
        u = np.asarray(u, float) / np.linalg.norm(u)
        R = rotation_to_z(u)
        np.testing.assert_allclose(R @ u, [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_too_few_points():
    with pytest.raises(UnlabelledError, match="at least 100"):
        detect_frame(np.zeros((5, 3)))


def test_reconstruct_mesh_of_a_box_room(tmp_path):
    """Poisson surface of a sampled box room lies on the room's walls, floor and ceiling."""
    rng = np.random.default_rng(1)
    W, D, H = 4.0, 3.0, 2.5

    def face(n, fixed_axis, value, a, b, la, lb):
        p = np.zeros((n, 3))
        p[:, fixed_axis] = value
        p[:, a] = rng.random(n) * la
        p[:, b] = rng.random(n) * lb
        return p

    pts = np.concatenate(
        [
            face(6000, 2, 0.0, 0, 1, W, D),
            face(6000, 2, H, 0, 1, W, D),
            face(4000, 0, 0.0, 1, 2, D, H),
            face(4000, 0, W, 1, 2, D, H),
            face(5000, 1, 0.0, 0, 2, W, H),
            face(5000, 1, D, 0, 2, W, H),
        ]
    )
    cls = np.full(len(pts), CLASS_ID["wall"], np.uint8)
    cls[pts[:, 2] == 0] = CLASS_ID["floor"]
    cls[pts[:, 2] == H] = CLASS_ID["ceiling"]
    rgb = np.full((len(pts), 3), 100, np.uint8)
    mesh = reconstruct_mesh(table(pts, rgb, cls), method="poisson", depth=6, voxel=0.08)
    v = mesh.vertices.astype(np.float64)
    dist = np.min(np.abs(np.stack([v[:, 0], W - v[:, 0], v[:, 1], D - v[:, 1], v[:, 2], H - v[:, 2]], 1)), axis=1)
    assert np.mean(dist < 0.1) > 0.9, np.mean(dist < 0.1)
    c = v[mesh.triangles].mean(axis=1)
    low = (c[:, 2] < 0.05) & (c[:, 0] > 0.3) & (c[:, 0] < W - 0.3) & (c[:, 1] > 0.3) & (c[:, 1] < D - 0.3)
    assert low.sum() > 10 and (mesh.face_cls[low] == CLASS_ID["floor"]).mean() > 0.9


def test_unlabelled_to_scene_writes_the_stage_files(tmp_path, synthetic_points):
    xyz, rgb, _ = synthetic_points
    sub = xyz[::4]
    write_ply(tmp_path / "scan.ply", sub, rgb[::4])
    doc = unlabelled_to_scene(tmp_path / "scan.ply", tmp_path / "scene", up="z")
    assert (tmp_path / "scene" / "points.parquet").is_file() and (tmp_path / "scene" / "rooms.csv").is_file()
    assert doc["mesh"] is False and abs(doc["floor_z"]) < 1e-9 and doc["ceiling_z"] > 2.5
    before = (tmp_path / "scene" / "points.parquet").read_bytes()
    unlabelled_to_scene(tmp_path / "scan.ply", tmp_path / "scene", up="z")
    assert (tmp_path / "scene" / "points.parquet").read_bytes() == before  # deterministic


def test_georeferenced_scan_keeps_millimetres(tmp_path, synthetic_points):
    """A scan at a UTM-like offset (5e5 m east, 5e6 m north, 300 m up) gives the floor plan of
    the scan at the origin: coordinates are re-centred in float64 before they become float32."""
    xyz, rgb, cls = synthetic_points
    params = FloorPlanParams()
    write_ply(tmp_path / "local.ply", xyz, rgb)
    write_ply(tmp_path / "utm.ply", xyz + np.array([5e5, 5e6, 300.0]), rgb)
    plans = {}
    for k in ("local", "utm"):
        t, frame, _ = load_unlabelled(tmp_path / f"{k}.ply", up="z")
        write_points(t, tmp_path / f"{k}.parquet", extra={"world_origin": frame.info["world_origin"]})
        plans[k] = build_floorplan(tmp_path / f"{k}.parquet", None, params)
        if k == "utm":
            assert frame.info["world_origin"] == [5e5, 5e6, 0.0]
            # frame.transform still maps the source's own coordinates.
            back = (frame.transform[:3, :3] @ (xyz[:5] + [5e5, 5e6, 300.0]).T).T + frame.transform[:3, 3]
            assert np.abs(back - np.stack([t.column(c).to_numpy()[:5] for c in "xyz"], 1)).max() < 1e-3
    assert plans["utm"].meta["world_origin"] == [5e5, 5e6, 0.0]
    assert plans["local"].origin == pytest.approx(plans["utm"].origin)
    # (Not cell for cell: the seeded RANSAC sees float64 values rounded differently, so the
    # detected tilt differs by a few hundredths of a degree.) Stored as float32 at 5e6 m the
    # plan was stripes (IoU 0.08, issue 14).
    r = floorplan_agreement(plans["local"], plans["utm"])
    print(f"unlabelled scan at (5e5, 5e6, 300) m: free-space IoU {r['iou']:.3f} against the scan at the origin")
    assert r["iou"] >= 0.97, r
