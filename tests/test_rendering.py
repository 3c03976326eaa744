"""Renderer and keyframes against a hand-built box room with known geometry."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from indoornav.actions import MOVE_FORWARD, STOP, TURN_LEFT
from indoornav.classes import CLASS_ID
from indoornav.floorplan import FloorPlan
from indoornav.artifacts import read_parquet_metadata, read_png, sha256_file
from indoornav.data import open_shard
from indoornav.keyframes import KeyframeSpec, select_keyframes
from indoornav.mesh import LabelledMesh, save_mesh
from indoornav.rendering import (
    AMBIENT,
    DIFFUSE,
    LIGHT_DIR,
    CameraSpec,
    DatasetSpec,
    Renderer,
    RenderError,
    project,
    render_shard,
)

# Box room: x in [0, LX], y in [0, LY], z in [0, LZ]; the floor is at z = 0.
LX, LY, LZ = 4.0, 3.0, 2.5


def quad(p0, p1, p2, p3, color, cls, inst, room=1, n=1, colors=None):
    """Planar quad with corners p0..p3 in order, as an n x n grid (2 n^2 triangles)."""
    p0, p1, p2, p3 = (np.asarray(p, float) for p in (p0, p1, p2, p3))
    s = np.linspace(0.0, 1.0, n + 1)
    a, b = np.meshgrid(s, s, indexing="ij")
    a, b = a[..., None], b[..., None]
    v = ((1 - a) * (1 - b) * p0 + a * (1 - b) * p1 + a * b * p2 + (1 - a) * b * p3).reshape(-1, 3)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    i00, i10, i01, i11 = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    t = np.concatenate([np.stack([i00, i10, i11], -1).reshape(-1, 3), np.stack([i00, i11, i01], -1).reshape(-1, 3)])
    m = len(t)
    vc = np.tile(np.asarray(color, np.uint8), (len(v), 1)) if colors is None else colors(v)
    return LabelledMesh(v, t, vc, np.full(m, cls), np.full(m, inst), np.full(m, room))


# Planes of the box: (name, axis, value, class, colour, instance, inward normal)
PLANES = [
    ("floor", 2, 0.0, CLASS_ID["floor"], (120, 90, 60), 1),
    ("ceiling", 2, LZ, CLASS_ID["ceiling"], (200, 200, 200), 2),
    ("wall_x0", 0, 0.0, CLASS_ID["wall"], (200, 50, 50), 3),
    ("wall_x1", 0, LX, CLASS_ID["door"], (50, 200, 50), 4),
    ("wall_y0", 1, 0.0, CLASS_ID["board"], (50, 50, 200), 5),
    ("wall_y1", 1, LY, CLASS_ID["window"], (220, 220, 40), 6),
]


def box_room(n: int = 2) -> LabelledMesh:
    parts = []
    for _name, axis, val, cls, col, inst in PLANES:
        ext = [(0.0, LX), (0.0, LY), (0.0, LZ)]
        o = [k for k in range(3) if k != axis]
        (a0, a1), (b0, b1) = ext[o[0]], ext[o[1]]
        corners = []
        for ua, ub in ((a0, b0), (a1, b0), (a1, b1), (a0, b1)):
            p = [0.0, 0.0, 0.0]
            p[axis], p[o[0]], p[o[1]] = val, ua, ub
            corners.append(p)
        parts.append(quad(*corners, col, cls, inst, n=n))
    return LabelledMesh.concatenate(parts)


def analytic_hits(cam: CameraSpec, x, y, z, yaw):
    """Per pixel: z-depth, index of the plane hit and the distance of the hit to the nearest
    box edge, by intersecting each pixel ray with the six planes (independent of Embree)."""
    H, W = cam.height, cam.width
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    # Pixel ray in the camera frame through the pixel centre (OpenCV); camera axes in the world.
    ang_x = (uu - (W - 1) / 2) / ((W / 2) / math.tan(math.radians(cam.fov_deg) / 2))
    ang_y = (vv - (H - 1) / 2) / ((W / 2) / math.tan(math.radians(cam.fov_deg) / 2))
    fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    d = fwd + ang_x[..., None] * right + ang_y[..., None] * down  # (H, W, 3)
    o = np.array([x, y, z])
    best = np.full((H, W), np.inf)
    which = np.full((H, W), -1)
    for k, (_n, axis, val, *_rest) in enumerate(PLANES):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (val - o[axis]) / d[..., axis]
        t[~np.isfinite(t) | (t <= 0)] = np.inf
        better = t < best
        best[better], which[better] = t[better], k
    p = o + best[..., None] * d
    # distance to the nearest edge = second smallest distance to the six planes (the first is 0)
    dist = np.stack([p[..., 0], LX - p[..., 0], p[..., 1], LY - p[..., 1], p[..., 2], LZ - p[..., 2]], -1)
    edge = np.sort(np.abs(dist), axis=-1)[..., 1]
    # z-depth = component along the forward axis; d has unit forward component.
    return best * (d @ fwd), which, edge


def shade_of(normal) -> float:
    l = np.asarray(LIGHT_DIR, float)
    l /= np.linalg.norm(l)
    return AMBIENT + DIFFUSE * abs(float(np.dot(normal, l)))


POSES = [(1.0, 1.5, 0.0), (2.0, 1.0, math.radians(37.0)), (3.1, 2.2, math.radians(-160.0)), (0.7, 0.6, math.pi / 2)]


@pytest.fixture(scope="module")
def mesh():
    return box_room(n=3)


@pytest.fixture(scope="module")
def cam():
    return CameraSpec(width=48, height=36, fov_deg=90.0, height_m=0.8)


def test_depth_equals_analytic(mesh, cam):
    r = Renderer(mesh, cam, nthreads=1, floor_z=0.0)
    out = r.render(np.array(POSES), modalities=("depth",))
    assert out["depth"].shape == (len(POSES), cam.height, cam.width) and out["depth"].dtype == np.float32
    for i, (x, y, yaw) in enumerate(POSES):
        zd, _which, _edge = analytic_hits(cam, x, y, 0.8, yaw)
        assert np.isfinite(zd).all()
        np.testing.assert_allclose(out["depth"][i], zd, atol=1e-3, rtol=0)


def test_wall_facing_camera_has_constant_depth(mesh, cam):
    # Looking along +x from x = 1: the far wall x = LX is a plane at z-depth LX - 1 exactly.
    r = Renderer(mesh, cam, nthreads=1, floor_z=0.0)
    d = r.render([(1.0, 1.5, 0.0)], modalities=("depth",))["depth"][0]
    mid = d[cam.height // 2 - 2 : cam.height // 2 + 2, cam.width // 2 - 2 : cam.width // 2 + 2]
    np.testing.assert_allclose(mid, LX - 1.0, atol=1e-4)


def test_semantic_matches_faces_hit(mesh, cam):
    r = Renderer(mesh, cam, nthreads=1, floor_z=0.0)
    out = r.render(np.array(POSES), modalities=("semantic", "instance", "room"))
    classes = np.array([p[3] for p in PLANES])
    insts = np.array([p[5] for p in PLANES])
    for i, (x, y, yaw) in enumerate(POSES):
        _zd, which, edge = analytic_hits(cam, x, y, 0.8, yaw)
        clear = edge > 1e-3  # pixels whose ray does not graze a box edge
        assert clear.mean() > 0.95
        np.testing.assert_array_equal(out["semantic"][i][clear], classes[which][clear])
        np.testing.assert_array_equal(out["instance"][i][clear], insts[which][clear])
        assert (out["room"][i] == 1).all()


def test_uniform_wall_renders_its_colour_times_shading(mesh, cam):
    r = Renderer(mesh, cam, nthreads=1, floor_z=0.0)
    normals = {0: np.array([1.0, 0.0, 0.0]), 1: np.array([0.0, 1.0, 0.0]), 2: np.array([0.0, 0.0, 1.0])}
    out = r.render(np.array(POSES), modalities=("rgb",))
    seen = set()
    for i, (x, y, yaw) in enumerate(POSES):
        _zd, which, edge = analytic_hits(cam, x, y, 0.8, yaw)
        for k, (_n, axis, _v, _c, col, _inst) in enumerate(PLANES):
            m = (which == k) & (edge > 1e-3)
            if not m.any():
                continue
            seen.add(k)
            expect = np.clip(np.asarray(col, float) * shade_of(normals[axis]), 0, 255)
            got = out["rgb"][i][m].astype(float)
            assert np.abs(got - expect).max() <= 1.0, (PLANES[k][0], got[:3], expect)
    assert len(seen) == len(PLANES)
    # Walls facing x and walls facing y are told apart by the shading alone.
    assert abs(shade_of(normals[1]) - shade_of(normals[2])) > 0.1


def test_vertex_colours_interpolate_barycentrically(cam):
    # A wall whose red channel grows linearly with y: the rendered red follows the hit's y.
    grad = quad((LX, 0, 0), (LX, LY, 0), (LX, LY, LZ), (LX, 0, LZ), None, CLASS_ID["wall"], 1, n=4,
                colors=lambda v: np.stack([np.rint(v[:, 1] / LY * 240), np.full(len(v), 60), np.full(len(v), 60)], 1))
    floor = quad((0, 0, 0), (LX, 0, 0), (LX, LY, 0), (0, LY, 0), (100, 100, 100), CLASS_ID["floor"], 2)
    r = Renderer(LabelledMesh.concatenate([grad, floor]), cam, nthreads=1, floor_z=0.0)
    out = r.render([(1.0, 1.5, 0.0)], modalities=("rgb", "semantic"))
    row = cam.height // 2 - 3  # above the horizon: the wall
    u = np.arange(cam.width)
    y_hit = 1.5 - (u - cam.cx) / cam.fx * (LX - 1.0)  # right = -y when looking along +x
    on = (y_hit > 0.02) & (y_hit < LY - 0.02)
    assert on.sum() >= cam.width // 2
    assert (out["semantic"][0][row][on] == CLASS_ID["wall"]).all()
    assert (out["semantic"][0][row][~on] == 255).all()
    expect = y_hit / LY * 240 * shade_of([1.0, 0, 0])
    assert np.abs(out["rgb"][0][row, on, 0] - expect[on]).max() <= 1.5
    np.testing.assert_allclose(out["rgb"][0][row, on, 1], 60 * shade_of([1.0, 0, 0]), atol=1.0)


def test_no_hit_values():
    cam = CameraSpec(8, 8, 60.0, 0.8)
    floor = quad((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (100, 100, 100), CLASS_ID["floor"], 7)
    r = Renderer(floor, cam, nthreads=1, floor_z=0.0)
    out = r.render([(0.5, 0.5, 0.0)], modalities=("rgb", "depth", "semantic", "instance", "room"))
    # Looking horizontally over a 1 m floor patch: the upper half of the image sees nothing.
    top = slice(0, 4)
    assert (out["depth"][0][top] == 0).all() and (out["semantic"][0][top] == 255).all()
    assert (out["instance"][0][top] == -1).all() and (out["rgb"][0][top] == 0).all()
    assert (out["room"][0][top] == 0).all()


def test_bad_input_raises(mesh, cam):
    r = Renderer(mesh, cam, nthreads=1, floor_z=0.0)
    with pytest.raises(RenderError, match=r"\(N, 3\)"):
        r.render(np.zeros((2, 2)))
    with pytest.raises(RenderError, match="modality"):
        r.render([(1, 1, 0)], modalities=("normals",))
    with pytest.raises(RenderError, match="fov_deg"):
        CameraSpec(8, 8, 180.0).validate()
    with pytest.raises(RenderError, match="datasets.x.modalities"):
        DatasetSpec.from_config("x", {"modalities": ["rgb", "heat"]})


# --------------------------------------------------------------------------------------
# Keyframes
# --------------------------------------------------------------------------------------


def _path(n_turn=4, n_fwd=10, step=0.25):
    x, y, yaw, act, beh = [], [], [], [], []
    px, py, pyaw = 0.0, 0.0, 0.0
    for _ in range(n_turn):
        x.append(px), y.append(py), yaw.append(pyaw), act.append(TURN_LEFT), beh.append("turn_in_place")
        pyaw += math.radians(10)
    for _ in range(n_fwd):
        x.append(px), y.append(py), yaw.append(pyaw), act.append(MOVE_FORWARD), beh.append("traverse_room")
        px += step * math.cos(pyaw)
        py += step * math.sin(pyaw)
    x.append(px), y.append(py), yaw.append(pyaw), act.append(STOP), beh.append("stop")
    return np.array(x), np.array(y), np.array(yaw), np.array(act), np.array(beh)


def test_keyframes_every_k_keeps_turn_first_last():
    x, y, yaw, act, beh = _path(n_turn=4, n_fwd=10)
    keep = select_keyframes(x, y, yaw, act, KeyframeSpec("every_k", every_k=4), beh)
    idx = np.flatnonzero(keep).tolist()
    n = len(x)
    # initial turn (steps 0-3) and the first pose after it (4), every 4th, and the last.
    assert idx == sorted(set(range(0, 5)) | set(range(0, n, 4)) | {n - 1})
    assert select_keyframes(x, y, yaw, act, KeyframeSpec("every_k", every_k=1), beh).all()


def test_keyframes_distance_angle():
    x, y, yaw, act, beh = _path(n_turn=0, n_fwd=12, step=0.25)
    keep = select_keyframes(x, y, yaw, act, KeyframeSpec("distance_angle", distance_m=1.0, angle_deg=30), beh)
    # straight line of 0.25 m steps: every 4th pose is 1 m from the last keyframe
    assert np.flatnonzero(keep).tolist() == [0, 4, 8, 12]
    # pure rotation in place by 10 degrees a step: every 3rd pose has turned 30 degrees
    n = 10
    yaw = np.radians(10.0 * np.arange(n))
    keep = select_keyframes(np.zeros(n), np.zeros(n), yaw, np.full(n, 9), KeyframeSpec("distance_angle", distance_m=5, angle_deg=30))
    assert np.flatnonzero(keep).tolist() == [0, 3, 6, 9]


# --------------------------------------------------------------------------------------
# Shards on disk
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def area_dir(tmp_path_factory, mesh):
    d = tmp_path_factory.mktemp("area")
    save_mesh(mesh, d / "mesh.ply", d / "mesh_labels.parquet")
    plan = FloorPlan(free=np.ones((60, 80), bool), resolution=0.05, origin=(0.0, 0.0), meta={"floor_z": 0.0})
    plan.save(d / "fp")
    rows = []
    for pid, (n_turn, n_fwd) in enumerate([(3, 6), (0, 5)]):
        x, y, yaw, act, beh = _path(n_turn, n_fwd)
        for s in range(len(x)):
            rows.append(dict(path_id=pid, step=s, x=x[s] + 1.0 + pid, y=y[s] + 0.8, yaw=yaw[s], action=act[s],
                             room=1, room_name="office_1", behavior=beh[s]))
    df = pd.DataFrame(rows).astype({"path_id": "int32", "step": "int32", "action": "int8"})
    (d / "traj").mkdir()
    df.to_parquet(d / "traj" / "000.parquet")
    return d


def _render(area_dir, out, k=2, mods=("rgb", "depth", "semantic"), writer_threads=1):
    spec = DatasetSpec.from_config("t", {"width": 32, "height": 24, "fov_deg": 90.0, "modalities": list(mods),
                                         "keyframes": {"mode": "every_k", "every_k": k}})
    return render_shard(area_dir / "traj" / "000.parquet", area_dir / "mesh.ply", area_dir / "mesh_labels.parquet",
                        area_dir / "fp", out, spec, camera_height=0.8, nthreads=2, area="Area_T", shard="000",
                        writer_threads=writer_threads)


def test_shard_frames_table_and_projection(area_dir, tmp_path):
    out = tmp_path / "shard"
    summary = _render(area_dir, out)
    fr = pd.read_parquet(out / "frames.parquet")
    assert summary["frames"] == len(fr) > 0
    assert fr.frame.tolist() == list(range(len(fr)))
    shard = open_shard(out)
    steps = pd.read_parquet(area_dir / "traj" / "000.parquet")
    # prev_action is the previous step's action of the full trajectory, -1 at step 0
    for row in fr.itertuples():
        if row.step == 0:
            assert row.prev_action == -1
        else:
            prev = steps[(steps.path_id == row.path_id) & (steps.step == row.step - 1)].action.item()
            assert row.prev_action == prev
        last = steps[steps.path_id == row.path_id].iloc[-1]
        assert (row.goal_x, row.goal_y) == (last.x, last.y)  # goal columns absent -> last step
    # first and last step of every path
    for pid, g in steps.groupby("path_id"):
        got = set(fr[fr.path_id == pid].step)
        assert {0, g.step.max()} <= got
    # A known 3D point (a corner region of the far walls), projected with the saved K and pose,
    # lands on the pixel where the depth image sees it.
    for row in fr.itertuples():
        K = np.array([[row.fx, 0, row.cx], [0, row.fy, row.cy], [0, 0, 1]])
        Rt = np.asarray(row.world_to_camera).reshape(3, 4)
        depth = shard.read("depth", row.frame).astype(np.float64) / 1000.0
        sem = shard.read("semantic", row.frame)
        fwd = np.array([math.cos(row.yaw), math.sin(row.yaw)])
        # the point on the wall straight ahead, 0.3 m above the camera
        for ax, val in ((0, LX), (0, 0.0), (1, LY), (1, 0.0)):
            if abs(fwd[ax]) < 0.3:
                continue
            t = (val - (row.x, row.y)[ax]) / fwd[ax]
            if t <= 0:
                continue
            P = np.array([row.x + t * fwd[0], row.y + t * fwd[1], row.camera_z + 0.3])
            if not (0 <= P[0] <= LX and 0 <= P[1] <= LY):
                continue
            (u, v), z = (a[0] for a in project(P[None], K, Rt))
            ui, vi = int(round(u)), int(round(v))
            assert 0 <= ui < 32 and 0 <= vi < 24
            cls = {(0, LX): CLASS_ID["door"], (0, 0.0): CLASS_ID["wall"], (1, LY): CLASS_ID["window"], (1, 0.0): CLASS_ID["board"]}
            assert sem[vi, ui] == cls[(ax, val)]
        # Every pixel back-projected with its depth and the saved K, [R|t] lies on the box
        # surface, and projects back onto its own pixel.
        vv, uu = np.mgrid[0:24, 0:32].astype(np.float64)
        pc = np.stack([(uu - row.cx) / row.fx * depth, (vv - row.cy) / row.fy * depth, depth], -1).reshape(-1, 3)
        pw = (pc - Rt[:, 3]) @ Rt[:, :3]  # R^T (p - t)
        d_plane = np.abs(np.stack([pw[:, 0], LX - pw[:, 0], pw[:, 1], LY - pw[:, 1], pw[:, 2], LZ - pw[:, 2]], 1))
        assert d_plane.min(axis=1).max() < 2e-3  # depth is rounded to 1 mm
        (uv, _z) = project(pw, K, Rt)
        np.testing.assert_allclose(uv, np.stack([uu.ravel(), vv.ravel()], 1), atol=1e-6)
    meta = read_parquet_metadata(out / "frames.parquet")
    assert meta["dataset"]["name"] == "t" and meta["n_frames"] == len(fr) and "mesh_sha256" in meta


def test_shard_is_deterministic_and_replaces_stale_frames(area_dir, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    (a / "rgb").mkdir(parents=True)  # PNG folder of the earlier layout
    (a / "rgb" / "00000_0000.png").write_bytes(b"old")
    _render(area_dir, a, k=1, writer_threads=1)
    _render(area_dir, b, k=1, writer_threads=3)  # more compression threads: same bytes
    for name in ("frames.parquet", "frames.zarr.zip"):
        assert sha256_file(a / name) == sha256_file(b / name), name
    assert sorted(p.name for p in a.iterdir()) == ["frames.parquet", "frames.zarr.zip"]  # stale PNGs gone
    # re-rendering with fewer keyframes and one modality replaces the container
    _render(area_dir, a, k=3, mods=("depth",))
    fa2 = pd.read_parquet(a / "frames.parquet")
    sh = open_shard(a)
    assert sh.modalities == ["depth"] and len(sh.container) == len(fa2)
    assert sorted(p.name for p in a.iterdir()) == ["frames.parquet", "frames.zarr.zip"]  # no temporary left


def test_frame_strip_and_summary(area_dir, tmp_path):
    from indoornav.classes import CLASS_COLORS
    from indoornav.rendering import frame_strip, summarize_renders

    out = tmp_path / "Area_T" / "000"
    _render(area_dir, out, k=1)
    fr = pd.read_parquet(out / "frames.parquet")
    img = frame_strip(out, path_id=0, n=4, scale=1, caption=False)
    # 3 modality rows of 24 px (+2 px border each side), 4 tiles of 32 px (+4)
    assert img.shape == (3 * 28, 4 * 36, 3) and img.dtype == np.uint8
    # the semantic row shows class colours of classes present in the box
    sem_row = img[2 * 28 + 2 : 3 * 28 - 2, 2:34].reshape(-1, 3)
    pal = {tuple(CLASS_COLORS[p[3]]) for p in PLANES}
    assert {tuple(c) for c in np.unique(sem_row, axis=0)} <= pal
    turn = frame_strip(out, path_id=0, n=8, which="turn", scale=1)
    assert turn.shape[0] == 3 * 28 + 16  # with the caption bar
    assert turn.shape[1] == 4 * 36  # 3 turn steps + the first pose after it
    s = summarize_renders([out / "frames.parquet"], tmp_path / "summary.json", dataset="t")
    assert s["frames"] == len(fr) and s["areas"]["Area_T"]["paths"] == 2


def test_threads_do_not_change_pixels(mesh, cam):
    a = Renderer(mesh, cam, nthreads=1, floor_z=0.0).render(np.array(POSES), ("rgb", "depth", "semantic"))
    b = Renderer(mesh, cam, nthreads=2, floor_z=0.0, max_rays=cam.width * cam.height).render(np.array(POSES), ("rgb", "depth", "semantic"))
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_shard_inputs_checked_and_goal_columns_used(area_dir, tmp_path):
    steps = pd.read_parquet(area_dir / "traj" / "000.parquet")
    spec = DatasetSpec.from_config("t", {})  # all defaults: 64x64, every step, rgb+depth+semantic
    assert (spec.width, spec.height, spec.modalities) == (64, 64, ("rgb", "depth", "semantic"))
    args = (area_dir / "mesh.ply", area_dir / "mesh_labels.parquet", area_dir / "fp")
    bad = tmp_path / "bad.parquet"
    steps.drop(columns=["yaw"]).to_parquet(bad)
    with pytest.raises(RenderError, match=r"bad.parquet: column\(s\) \['yaw'\] missing"):
        render_shard(bad, *args, tmp_path / "o1", spec)
    g = steps.assign(goal_x=3.5, goal_y=2.5, behavior=None)
    g.to_parquet(tmp_path / "g.parquet")
    render_shard(tmp_path / "g.parquet", *args, tmp_path / "o2", DatasetSpec.from_config("t", {"modalities": ["semantic"]}))
    fr = pd.read_parquet(tmp_path / "o2" / "frames.parquet")
    assert (fr.goal_x == 3.5).all() and (fr.goal_y == 2.5).all() and (fr.behavior == "").all()
    assert open_shard(tmp_path / "o2").modalities == ["semantic"] and "rgb" not in fr.columns
    # an empty shard gives an empty, well-typed index
    steps.iloc[:0].to_parquet(tmp_path / "e.parquet")
    summ = render_shard(tmp_path / "e.parquet", *args, tmp_path / "o3", spec)
    assert summ["frames"] == 0 and len(pd.read_parquet(tmp_path / "o3" / "frames.parquet")) == 0
    assert len(open_shard(tmp_path / "o3")) == 0 and open_shard(tmp_path / "o3").read_all("depth").shape == (0, 64, 64)


def test_synthetic_area_depth_and_classes_match_its_boxes():
    """Views inside a generated office floor against the generator's true geometry (its boxes)."""
    synthetic = pytest.importorskip("indoornav.scenes.synthetic")
    params = synthetic.SyntheticParams(width_range=(20.0, 22.0), depth_range=(16.0, 18.0))
    area = synthetic.generate_area("Area_1", seed=7, params=params)
    mesh, _ = synthetic.area_mesh(area)
    boxes = [b for b in area.boxes if any(b.faces)]
    lo = np.array([b.lo for b in boxes])
    hi = np.array([b.hi for b in boxes])
    cls = np.array([CLASS_ID[b.cls] for b in boxes])
    cam = CameraSpec(32, 24, 90.0, 0.8)
    z = area.floor_z + 0.8
    rng = np.random.default_rng(3)
    poses = []
    while len(poses) < 12:
        r = area.rooms[rng.integers(len(area.rooms))].rect
        x, y = rng.uniform(r[0] + 0.3, r[2] - 0.3), rng.uniform(r[1] + 0.3, r[3] - 0.3)
        p = np.array([x, y, z])
        if not ((p > lo - 0.05) & (p < hi + 0.05)).all(axis=1).any():  # not in or next to a box
            poses.append((x, y, rng.uniform(-math.pi, math.pi)))
    out = Renderer(mesh, cam, nthreads=1, floor_z=area.floor_z).render(np.array(poses), ("depth", "semantic"))
    agree = total = 0
    for i, (x, y, yaw) in enumerate(poses):
        # slab test of every pixel ray against every box: first entry distance
        vv, uu = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
        a, b = (uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy
        d = np.stack([a * math.sin(yaw) + math.cos(yaw), -a * math.cos(yaw) + math.sin(yaw), -b], -1).reshape(-1, 1, 3)
        o = np.array([x, y, z])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo[None] - o) / d, (hi[None] - o) / d
        tn = np.nanmax(np.minimum(t1, t2), axis=2)
        tf = np.nanmin(np.maximum(t1, t2), axis=2)
        tn[(tf < tn) | (tf <= 0)] = np.inf
        k = np.argmin(tn, axis=1)
        t = tn[np.arange(len(k)), k]  # d has unit forward component: t is the z-depth
        got = out["depth"][i].ravel().astype(np.float64)
        ok = np.isfinite(t) & (np.abs(got - t) < 1e-3)
        agree += ok.sum()
        total += len(t)
        # where the depth agrees, the class is the box's (boxes of different classes can touch)
        assert (out["semantic"][i].ravel()[ok] == cls[k[ok]]).mean() > 0.97
    assert agree / total > 0.99, agree / total
    assert len(np.unique(out["semantic"])) >= 5  # walls, floor, ceiling, doors, furniture...


def test_compiled_rays_and_shading_equal_the_numpy_reference(cam):
    """The numba pass (rays, then every modality from one read of the hit) against the numpy code."""
    from indoornav.rendering import depth_to_png

    m = box_room(n=3)
    m.vertex_colors[:] = np.random.default_rng(4).integers(0, 256, m.vertex_colors.shape)  # interpolated colours
    mods = ("rgb", "depth", "semantic", "instance", "room")
    fast = Renderer(m, cam, nthreads=2, floor_z=0.0)
    ref = Renderer(m, cam, nthreads=2, floor_z=0.0, fused=False)
    assert fast.fused and not ref.fused
    poses = np.array(POSES + [(0.3, 0.4, 2.5), (3.9, 2.9, -0.7)])
    np.testing.assert_array_equal(fast.rays(poses), ref.rays(poses))
    for stored in (False, True):
        a, b = fast.render(poses, mods, stored=stored), ref.render(poses, mods, stored=stored)
        for k in mods:
            assert a[k].dtype == b[k].dtype
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # stored depth is the float depth in millimetres, rounded (to within the float32 rounding)
    d = fast.render(poses, ("depth",))["depth"]
    assert np.abs(fast.render(poses, ("depth",), stored=True)["depth"].astype(int) - depth_to_png(d)).max() <= 1
