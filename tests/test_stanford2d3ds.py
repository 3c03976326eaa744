"""2D-3D-S semantic OBJ: reader, writer, mesh sampling and floor-plan agreement."""

from __future__ import annotations

import numpy as np
import pytest

from indoornav.classes import CLASS_COLORS, CLASS_ID
from indoornav.floorplan import FloorPlan
from indoornav.mesh import LabelledMesh, load_mesh
from indoornav.scenes.stanford2d3ds import (
    format_face_lines,
    format_vertex_lines,
    ObjError,
    SceneWarning,
    convert_area_mesh,
    floorplan_agreement,
    obj_to_world,
    parse_obj,
    read_semantic_obj,
    sample_mesh_points,
    world_to_obj,
    write_semantic_obj,
)

from mesh_utils import box


def box_scene():
    """Two rooms: floors, walls, a chair; names as in 2D-3D-S; instance ids by hand."""
    parts = [
        # (lo, hi, class, material, room id, instance id)
        ((0, 0, -0.05), (4, 3, 0), "floor", "floor_1_office_1_1", 1, 1),
        ((4, 0, -0.05), (7, 3, 0), "floor", "floor_1_office_2_1", 2, 4),
        ((0, -0.1, 0), (7, 0, 2.5), "wall", "wall_1_office_1_1", 1, 2),
        ((1, 1, 0), (1.5, 1.5, 0.9), "chair", "chair_3_office_1_1", 1, 3),
        ((5, 1, 0), (5.4, 1.6, 0.9), "chair", "chair_3_office_2_1", 2, 5),
    ]
    V, T, cls, room, inst, names, col = [], [], [], [], [], [], []
    n = 0
    rng = np.random.default_rng(0)
    for lo, hi, c, name, rid, iid in parts:
        v, t = box(lo, hi)
        V.append(v)
        T.append(t + n)
        n += len(v)
        col.append(rng.integers(0, 256, size=(len(v), 3)))
        cls += [CLASS_ID[c]] * len(t)
        room += [rid] * len(t)
        inst += [iid] * len(t)
        names += [name] * len(t)
    mesh = LabelledMesh(np.concatenate(V), np.concatenate(T), np.concatenate(col), cls, inst, room)
    return mesh, names


def test_round_trip_box_scene(tmp_path):
    mesh, names = box_scene()
    obj, mtl = write_semantic_obj(mesh, names, tmp_path / "area_1" / "3d" / "semantic.obj")
    assert mtl.is_file() and "newmtl chair_3_office_1_1" in mtl.read_text()
    back, rooms = read_semantic_obj(obj)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-5)
    np.testing.assert_array_equal(back.triangles, mesh.triangles)
    np.testing.assert_array_equal(back.face_cls, mesh.face_cls)
    np.testing.assert_array_equal(back.face_room, mesh.face_room)
    np.testing.assert_array_equal(back.face_instance, mesh.face_instance)
    np.testing.assert_array_equal(back.vertex_colors, mesh.vertex_colors)
    assert list(rooms["name"]) == ["office_1", "office_2"] and list(rooms["id"]) == [1, 2]


def test_written_file_is_y_up_and_open3d_agrees(tmp_path):
    """An independent reader (open3d / tinyobjloader) sees the same y-up geometry."""
    import open3d as o3d

    mesh, names = box_scene()
    obj, _ = write_semantic_obj(mesh, names, tmp_path / "semantic.obj")
    ref = o3d.io.read_triangle_mesh(str(obj))
    rv = np.asarray(ref.vertices)
    # y-up: obj (x, y, z) = world (x, z, -y)
    w = mesh.vertices.astype(np.float64)
    expect = np.stack([w[:, 0], w[:, 2], -w[:, 1]], axis=1)

    # open3d groups faces by material and may duplicate vertices: compare the sets of
    # triangles by their corner coordinates.
    def rows(a):
        a = np.round(a.reshape(len(a), 9), 4)
        return a[np.lexsort(a.T[::-1])]

    assert len(ref.triangles) == mesh.n_faces
    np.testing.assert_allclose(rows(rv[np.asarray(ref.triangles)]), rows(expect[mesh.triangles]), atol=1e-4)
    raw = parse_obj(obj)
    np.testing.assert_allclose(raw.vertices[raw.triangles], expect[mesh.triangles], atol=1e-5)


HAND_OBJ = b"""# hand-written: polygons, negative indices, slash forms, bad names
mtllib semantic.mtl
v 0 0 0
v 1 0 0
v 1 0 -1
v 0 0 -1 0.2 0.4 0.6
vt 0 0
vn 0 1 0
usemtl floor_1_office_1_1
f 1 2 3 4
usemtl not-a-label
f 1/1 2/1 3/1
usemtl chair_2_office_1_1
f -4/1/1 -3/1/1 -2/1/1
f 1//1 3//1 4//1
v 0 2 0
usemtl spaceship_1_office_1_1\r
f 1 2 -1
usemtl floor_1_office_1_1
f 2 3 5
"""


def test_hand_written_obj(tmp_path):
    p = tmp_path / "semantic.obj"
    p.write_bytes(HAND_OBJ)
    with pytest.warns(SceneWarning) as rec:
        mesh, rooms = read_semantic_obj(p)
    msgs = [str(r.message) for r in rec]
    assert any("semantic.obj:11" in m and "not-a-label" in m for m in msgs)
    assert any("semantic.obj:17" in m and "spaceship" in m for m in msgs)
    # World = (x, -z, y)_obj, written out by hand.
    expect_v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 2]], float)
    np.testing.assert_allclose(mesh.vertices, expect_v, atol=1e-6)
    # Quad fan (1,2,3),(1,3,4); triangle; negative -4..-2 with 4 vertices -> 1,2,3; a//n form;
    # after the fifth vertex -1 -> 5.
    expect_t = np.array([[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 1, 2], [0, 2, 3], [0, 1, 4], [1, 2, 4]])
    np.testing.assert_array_equal(mesh.triangles, expect_t)
    F, W, CH, CL = CLASS_ID["floor"], CLASS_ID["wall"], CLASS_ID["chair"], CLASS_ID["clutter"]
    np.testing.assert_array_equal(mesh.face_cls, [F, F, CL, CH, CH, CL, F])
    np.testing.assert_array_equal(mesh.face_room, [1, 1, 0, 1, 1, 1, 1])
    # Instances: one per (class, instance, room); same material -> same id, bad name -> its own.
    i = mesh.face_instance
    assert i[0] == i[1] == i[6] and i[3] == i[4] and len({i[0], i[2], i[3], i[5]}) == 4
    assert list(rooms["name"]) == ["office_1"]
    # Vertex 4 had a colour; the others take their class colour.
    np.testing.assert_array_equal(mesh.vertex_colors[3], np.rint(np.array([0.2, 0.4, 0.6]) * 255))
    assert tuple(mesh.vertex_colors[4]) in {CLASS_COLORS[F], CLASS_COLORS[CL]}


def test_chunk_boundaries_do_not_matter(tmp_path):
    mesh, names = box_scene()
    obj, _ = write_semantic_obj(mesh, names, tmp_path / "semantic.obj")
    whole = parse_obj(obj)
    for chunk in (17, 64, 1000):
        part = parse_obj(obj, chunk_bytes=chunk)
        np.testing.assert_array_equal(part.vertices, whole.vertices)
        np.testing.assert_array_equal(part.triangles, whole.triangles)
        np.testing.assert_array_equal(part.tri_material, whole.tri_material)
        assert part.materials == whole.materials
    p = tmp_path / "hand.obj"
    p.write_bytes(HAND_OBJ)
    a, b = parse_obj(p), parse_obj(p, chunk_bytes=30)
    np.testing.assert_array_equal(a.triangles, b.triangles)
    np.testing.assert_array_equal(a.tri_material, b.tri_material)


def test_room_map_and_unknown_room(tmp_path):
    mesh, names = box_scene()
    obj, _ = write_semantic_obj(mesh, names, tmp_path / "semantic.obj")
    csv = tmp_path / "rooms.csv"
    csv.write_text("id,name,type\n7,office_1,office\n")
    with pytest.warns(SceneWarning, match="office_2"):
        back, rooms = read_semantic_obj(obj, room_map={"office_1": 7})
    assert set(np.unique(back.face_room)) == {0, 7}
    assert (back.face_room[mesh.face_room == 1] == 7).all()


@pytest.mark.parametrize(
    "text,line,what",
    [
        (b"v 0 0 0\nv 1 0 0\nv 1 x 0\nf 1 2 3\n", 3, "vertex"),
        (b"v 0 0 0\nv 1 0 0\nv 1 1 0\nusemtl a\nf 1 2 4\n", 5, "not defined"),
        (b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2\n", 4, "at least 3"),
        (b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nf 1 2.5 3\n", 5, "face"),
        (b"v 0 0\n", 1, "fewer than 3"),
        (b"v 0 0 0\nf 0 1 1\n", 2, "index 0"),
    ],
)
def test_bad_obj_names_the_line(tmp_path, text, line, what):
    p = tmp_path / "bad.obj"
    p.write_bytes(text)
    with pytest.raises(ObjError, match=rf"bad\.obj:{line}:.*{what}"):
        parse_obj(p)


def test_area_5b_frame():
    obj = np.array([[1.0, 2.0, 3.0]])
    w = obj_to_world(obj)
    np.testing.assert_allclose(w, [[1.0, -3.0, 2.0]])
    w5 = obj_to_world(obj, area_5b=True)
    np.testing.assert_allclose(w5, [[-3.0 - 4.09703582, -1.0 + 6.22617759, 2.0]])
    np.testing.assert_allclose(world_to_obj(w5, area_5b=True), obj)


def test_convert_area_mesh_caches_ply(tmp_path):
    mesh, names = box_scene()
    obj, _ = write_semantic_obj(mesh, names, tmp_path / "semantic.obj")
    info = convert_area_mesh(
        obj, tmp_path / "mesh.ply", tmp_path / "mesh_labels.parquet", out_rooms_csv=tmp_path / "rooms.csv"
    )
    back = load_mesh(tmp_path / "mesh.ply", tmp_path / "mesh_labels.parquet")
    assert info["n_faces"] == mesh.n_faces
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-5)
    np.testing.assert_array_equal(back.face_instance, mesh.face_instance)
    assert (tmp_path / "rooms.csv").read_text().splitlines()[1] == "1,office_1,office"


def test_sample_mesh_points_on_surface_with_labels():
    mesh, _ = box_scene()
    t = sample_mesh_points(mesh, 400.0, seed=3)
    x, y, z = (t.column(k).to_numpy().astype(np.float64) for k in "xyz")
    cls = t.column("cls").to_numpy()
    # Expected count: total area x density (stratified: within one point per face).
    v = mesh.vertices.astype(np.float64)
    tri = v[mesh.triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert abs(t.num_rows - area * 400) <= mesh.n_faces
    # Every chair point lies on its box surface, every floor point inside its slab.
    ch = cls == CLASS_ID["chair"]
    on_box = (
        (np.minimum(np.abs(x - 1), np.abs(x - 1.5)) < 1e-4)
        | (np.minimum(np.abs(y - 1), np.abs(y - 1.5)) < 1e-4)
        | (np.minimum(np.abs(z - 0), np.abs(z - 0.9)) < 1e-4)
        | (np.minimum(np.abs(x - 5), np.abs(x - 5.4)) < 1e-4)
        | (np.minimum(np.abs(y - 1), np.abs(y - 1.6)) < 1e-4)
    )
    assert on_box[ch].all() and ch.sum() > 100
    fl = cls == CLASS_ID["floor"]
    assert ((z[fl] >= -0.05 - 1e-5) & (z[fl] <= 1e-5)).all()
    room = t.column("room").to_numpy()
    assert (room[fl & (x < 3.99)] == 1).all() and (room[fl & (x > 4.01)] == 2).all()
    again = sample_mesh_points(mesh, 400.0, seed=3)
    assert again.equals(t)


def test_floorplan_agreement_resamples_and_transforms():
    rng = np.random.default_rng(1)
    free = np.zeros((40, 60), bool)
    free[5:30, 10:50] = True
    free[rng.random(free.shape) < 0.02] = False
    a = FloorPlan(free=free, resolution=0.05, origin=(1.0, 2.0))
    # Same free space on a grid with a different origin and shape (padded by 7 / 3 cells).
    padded = np.zeros((50, 70), bool)
    padded[3:43, 7:67] = free
    b = FloorPlan(free=padded, resolution=0.05, origin=(1.0 - 7 * 0.05, 2.0 - 7 * 0.05))
    r = floorplan_agreement(a, b)
    assert r["iou"] == pytest.approx(1.0)
    # B in a frame shifted by (+10, -4): the agreement needs the transform.
    c = FloorPlan(free=free, resolution=0.05, origin=(11.0, -2.0))
    assert floorplan_agreement(a, c)["iou"] == 0.0
    b2a = np.array([[1, 0, -10.0], [0, 1, 4.0], [0, 0, 1]])
    assert floorplan_agreement(a, c, b_to_a=b2a)["iou"] == pytest.approx(1.0)
    # Half the free space removed: iou = recall = 1/2 (by construction), precision 1.
    d = free.copy()
    d[:, 30:] = False
    r = floorplan_agreement(a, FloorPlan(free=d, resolution=0.05, origin=(1.0, 2.0)))
    assert r["precision"] == pytest.approx(1.0)
    assert r["iou"] == pytest.approx(d.sum() / free.sum())


def test_mesh_floorplan_matches_synthetic_truth(tmp_path):
    """A floor plan built on points sampled from the synthetic area's mesh matches its true free space."""
    synth = pytest.importorskip("indoornav.scenes.synthetic")
    from indoornav.floorplan import FloorPlanParams, build_floorplan, free_space_iou
    from indoornav.scenes.stanford2d3ds import write_points

    area = synth.generate_area(
        "Area_1", seed=0, params=synth.SyntheticParams(width_range=(14.0, 16.0), depth_range=(10.0, 12.0))
    )
    mesh, names = synth.area_mesh(area)
    obj, _ = write_semantic_obj(mesh, names, tmp_path / "area_1" / "3d" / "semantic.obj")
    back, rooms = read_semantic_obj(obj)
    pts = sample_mesh_points(back, 2500.0, seed=0, exclude_classes=("ceiling",))
    assert CLASS_ID["ceiling"] not in set(pts.column("cls").to_numpy().tolist())
    write_points(pts, tmp_path / "points.parquet", seed=0)
    params = FloorPlanParams()
    plan = build_floorplan(tmp_path / "points.parquet", None, params)
    gt = synth.ground_truth_free(
        area, plan.origin, plan.shape, plan.resolution, params.robot_height, params.floor_epsilon
    )
    iou = free_space_iou(plan.free, gt)
    assert iou >= 0.9, iou


def test_interleaved_lines_crlf_and_trailing_spaces(tmp_path, monkeypatch):
    """vt/vn lines between every vertex, CRLF endings, trailing blanks, tabs: same mesh."""
    import indoornav.scenes.stanford2d3ds as s2

    mesh, names = box_scene()
    obj, _ = write_semantic_obj(mesh, names, tmp_path / "semantic.obj")
    clean = parse_obj(obj)
    lines = obj.read_bytes().split(b"\n")
    messy = []
    for ln in lines:
        if ln.startswith(b"v "):
            messy += [ln.replace(b" ", b"\t", 1) + b"  ", b"vt 0.5 0.5", b"vn 0 0 1"]
        elif ln.startswith(b"f "):
            a, b, c = ln.split()[1:]
            messy.append(b"f " + b" ".join(x + b"/1/1" for x in (a, b, c)) + b" ")
        else:
            messy.append(ln)
    p = tmp_path / "messy.obj"
    p.write_bytes(b"\r\n".join(messy))
    for runs in (100_000, 0):  # slice path and numpy-mask path
        monkeypatch.setattr(s2, "MAX_SLICE_RUNS", runs)
        got = parse_obj(p)
        np.testing.assert_allclose(got.vertices, clean.vertices)
        np.testing.assert_array_equal(got.triangles, clean.triangles)
        np.testing.assert_array_equal(got.tri_material, clean.tri_material)
        np.testing.assert_allclose(got.colors, clean.colors)


def test_vectorised_formatting_matches_printf():
    rng = np.random.default_rng(7)
    v = np.concatenate([rng.normal(0, 30, (2000, 3)), [[0.0, -0.0, -1e-9], [1234567.5, -0.25, 9.9999996]]])
    c = rng.random((len(v), 3))
    want = "".join("v %.6f %.6f %.6f %.6f %.6f %.6f\n" % (*a, *b) for a, b in zip(v, c))
    want = want.replace("-0.000000", "0.000000")  # we never write a signed zero
    assert format_vertex_lines(v, c).decode() == want
    t = rng.integers(1, 10**7, size=(500, 3))
    text, lens = format_face_lines(t)
    lines = ["f %d %d %d\n" % tuple(r) for r in t]
    assert text.decode() == "".join(lines) and lens.tolist() == [len(x) for x in lines]


def test_compare_mesh_floorplan(tmp_path):
    """The plan from mesh samples of the box scene against its free space drawn by hand."""
    from indoornav.mesh import save_mesh
    from indoornav.scenes.stanford2d3ds import compare_mesh_floorplan

    mesh, _ = box_scene()
    save_mesh(mesh, tmp_path / "mesh.ply", tmp_path / "mesh_labels.parquet")
    res, ox, oy, h, w = 0.05, -0.5, -0.5, 80, 160
    xs = ox + (np.arange(w) + 0.5) * res
    ys = oy + (h - np.arange(h) - 0.5) * res
    X, Y = np.meshgrid(xs, ys)
    free = (X > 0) & (X < 7) & (Y > 0) & (Y < 3)  # the two floors; the wall stands at y < 0
    for x0, y0, x1, y1 in ((1, 1, 1.5, 1.5), (5, 1, 5.4, 1.6)):  # chair footprints
        free &= ~((X > x0 - res) & (X < x1 + res) & (Y > y0 - res) & (Y < y1 + res))
    FloorPlan(free=free, resolution=res, origin=(ox, oy)).save(tmp_path / "truth")
    r = compare_mesh_floorplan(
        tmp_path / "mesh.ply", tmp_path / "mesh_labels.parquet", tmp_path / "truth", tmp_path / "cmp.json"
    )
    assert r["iou"] > 0.95, r
    assert (tmp_path / "cmp.json").is_file()
