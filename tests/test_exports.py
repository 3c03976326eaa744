"""Exports read back: per-frame PNGs (by the PNG reader and load_frames), the LeRobot dataset
(against the LeRobotDataset v3.0 layout: `lerobot` itself does not install beside this
project's torch, see README), Habitat PointNav episodes (against the PointNav v1 json layout
and the floor plan) and the scene .glb (read with trimesh)."""

from __future__ import annotations

import gzip
import json
import math

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from indoornav.data import open_shard
from indoornav.artifacts import read_png
from indoornav.mesh import load_mesh

from test_data import rendered  # noqa: F401  (the module fixture: two rendered shards)


def test_png_export_holds_the_container_frames(rendered, tmp_path):  # noqa: F811
    from indoornav.cli import main
    from indoornav.learning import load_frames

    d, _, _ = rendered
    out = tmp_path / "png"
    assert main(["export", "png", str(d / "renders"), "--out", str(out)]) == 0
    for area in ("Area_A", "Area_B"):
        sh = open_shard(d / "renders" / area / "shard_000")
        fr = pd.read_parquet(out / area / "shard_000" / "frames.parquet")
        assert len(fr) == len(sh) and "frame" not in fr.columns
        for i in (0, len(fr) - 1):
            np.testing.assert_array_equal(read_png(out / area / "shard_000" / fr.rgb[i]), sh.read("rgb", i))
            np.testing.assert_array_equal(read_png(out / area / "shard_000" / fr.depth[i]), sh.read("depth", i))
            np.testing.assert_array_equal(read_png(out / area / "shard_000" / fr.semantic[i]), sh.read("semantic", i))
        # the exported layout is the file-per-frame one that load_frames also reads
        a = load_frames([out / area / "shard_000" / "frames.parquet"], ["depth", "rgb"])
        b = load_frames([sh.index_path], ["depth", "rgb"])
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.rgb, b.rgb)
    # a second export replaces the first whole
    assert main(["export", "png", str(d / "renders" / "Area_A"), "--out", str(out), "--modalities", "depth"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["Area_A"]
    assert sorted(p.name for p in (out / "Area_A" / "shard_000").iterdir()) == ["depth", "frames.parquet"]


def test_lerobot_export_follows_the_v3_layout(rendered, tmp_path):  # noqa: F811
    import cv2

    from indoornav.exports import export_lerobot

    d, _, _ = rendered
    root = tmp_path / "lerobot"
    summ = export_lerobot([d / "renders"], root, fps=10)
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["total_tasks"] == 1
    shards = [open_shard(d / "renders" / a / "shard_000") for a in ("Area_A", "Area_B")]
    n = sum(len(s) for s in shards)
    n_paths = sum(s.frames.path_id.nunique() for s in shards)
    assert info["total_frames"] == n == summ["frames"] and info["total_episodes"] == n_paths
    assert info["splits"] == {"train": f"0:{n_paths}"}
    for k in ("timestamp", "frame_index", "episode_index", "index", "task_index"):  # LeRobot's default features
        assert info["features"][k]["dtype"] in ("float32", "int64") and info["features"][k]["shape"] == [1]
    eps = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pandas()
    assert {"episode_index", "tasks", "length", "dataset_from_index", "dataset_to_index", "data/chunk_index",
            "data/file_index"} <= set(eps.columns)
    assert eps.episode_index.tolist() == list(range(n_paths))
    assert (eps.dataset_to_index - eps.dataset_from_index == eps.length).all()
    assert eps.dataset_from_index.iloc[0] == 0 and eps.dataset_to_index.iloc[-1] == n
    assert (eps.dataset_from_index.iloc[1:].to_numpy() == eps.dataset_to_index.iloc[:-1].to_numpy()).all()
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    assert tasks.task_index.tolist() == [0] and list(tasks.index) == ["navigate to the point goal"]
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert set(stats) == set(info["features"])
    assert np.asarray(stats["observation.images.rgb"]["mean"]).shape == (3, 1, 1)
    # every data file named by data_path, with every feature as a column; the frames are the container's
    files = sorted({root / info["data_path"].format(chunk_index=int(c), file_index=int(f))
                    for c, f in zip(eps["data/chunk_index"], eps["data/file_index"])})
    assert all(f.is_file() for f in files)
    t = pd.concat([pq.read_table(f).to_pandas() for f in files], ignore_index=True)
    assert set(t.columns) == set(info["features"]) and len(t) == n
    assert t["index"].tolist() == list(range(n))
    e = eps.iloc[-1]
    rows = t[t.episode_index == e.episode_index]
    assert rows.frame_index.tolist() == list(range(e.length))
    np.testing.assert_allclose(rows.timestamp, np.arange(e.length) / 10, rtol=1e-6)
    sh = shards[[s.meta["area"] for s in shards].index(e["indoornav/area"])]
    g = sh.frames[sh.frames.path_id == e["indoornav/path_id"]].sort_values("step")
    assert rows["observation.step"].tolist() == g.step.tolist() and rows.action.tolist() == g.action.tolist()
    for k in (0, e.length - 1):
        png = rows["observation.images.rgb"].iloc[k]["bytes"]
        rgb = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)[:, :, ::-1]
        np.testing.assert_array_equal(rgb, sh.read("rgb", int(g.frame.iloc[k])))
        depth = np.stack(rows["observation.depth"].iloc[k])
        np.testing.assert_array_equal(depth, sh.read("depth", int(g.frame.iloc[k])))
        state = rows["observation.state"].iloc[k]
        np.testing.assert_allclose(state, g[["x", "y", "yaw"]].iloc[k].to_numpy(), atol=1e-6)


def test_habitat_export_episodes_and_scene(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    from indoornav.cli import main
    from indoornav.exports import habitat_rotation, to_habitat
    from indoornav.floorplan import FloorPlan
    from indoornav.mesh import save_mesh

    from test_rendering import box_room

    res = tmp_path / "results"
    mesh = box_room(n=2)
    save_mesh(mesh, res / "scenes" / "Area_H" / "mesh.ply", res / "scenes" / "Area_H" / "mesh_labels.parquet")
    plan = FloorPlan(free=np.ones((60, 80), bool), resolution=0.05, origin=(0.0, 0.0), meta={"floor_z": 0.25})
    plan.save(res / "floorplans" / "Area_H")
    paths = pd.DataFrame({
        "path_id": [0, 1, 2], "start_x": [1.0, 2.0, 3.0], "start_y": [1.0, 2.5, 0.5],
        "start_yaw": [0.0, math.pi / 2, -2.0], "goal_x": [3.0, 0.5, 1.0], "goal_y": [2.0, 0.5, 2.5],
        "geodesic_m": [2.5, 2.6, 3.1], "euclidean_m": [2.24, 2.5, 2.83], "status": ["ok", "unreachable", "ok"],
    })
    (res / "trajectories" / "Area_H").mkdir(parents=True)
    paths.to_parquet(res / "trajectories" / "Area_H" / "shard_000.paths.parquet")
    out = tmp_path / "habitat"
    assert main(["export", "habitat", "--area", "Area_H", "--results", str(res), "--out", str(out)]) == 0
    data = json.loads(gzip.decompress((out / "pointnav" / "Area_H.json.gz").read_bytes()))
    eps = data["episodes"]
    assert len(eps) == 2  # the unreachable path is left out
    ok = paths[paths.status == "ok"].reset_index(drop=True)
    for e, r in zip(eps, ok.itertuples()):
        assert set(e) >= {"episode_id", "scene_id", "start_position", "start_rotation", "goals", "info"}
        assert isinstance(e["episode_id"], str) and e["scene_id"] == "scenes/Area_H.glb"
        # y-up: height is the floor, -z is world +y
        assert e["start_position"] == pytest.approx([r.start_x, 0.25, -r.start_y])
        assert e["goals"][0]["position"] == pytest.approx([r.goal_x, 0.25, -r.goal_y])
        assert e["info"]["geodesic_distance"] == pytest.approx(r.geodesic_m)
        # the start rotation turns the agent's forward (-z) into the world heading (cos, sin) -> (cos, 0, -sin)
        x, y, z, w = e["start_rotation"]
        assert x == 0 and z == 0 and w * w + y * y == pytest.approx(1.0)
        q = np.array([w, x, y, z])
        fwd = _rotate(q, np.array([0.0, 0.0, -1.0]))
        np.testing.assert_allclose(fwd, to_habitat([math.cos(r.start_yaw), math.sin(r.start_yaw), 0.0]), atol=1e-9)
    assert habitat_rotation(math.pi / 2) == pytest.approx([0, 0, 0, 1])
    glb = trimesh.load(out / "scenes" / "Area_H.glb", force="mesh", process=False)
    ref = load_mesh(res / "scenes" / "Area_H" / "mesh.ply", res / "scenes" / "Area_H" / "mesh_labels.parquet")
    np.testing.assert_allclose(glb.vertices, to_habitat(ref.vertices), atol=1e-6)
    np.testing.assert_array_equal(glb.faces, ref.triangles)
    np.testing.assert_array_equal(glb.visual.vertex_colors[:, :3], ref.vertex_colors)
    # the scene's up axis is y: the floor (world z = 0) is the lowest y
    assert glb.bounds[0][1] == pytest.approx(0.0) and glb.bounds[1][1] == pytest.approx(ref.vertices[:, 2].max())
    # same inputs, same bytes
    first = (out / "pointnav" / "Area_H.json.gz").read_bytes(), (out / "scenes" / "Area_H.glb").read_bytes()
    assert main(["export", "habitat", "--area", "Area_H", "--results", str(res), "--out", str(out)]) == 0
    assert first == ((out / "pointnav" / "Area_H.json.gz").read_bytes(), (out / "scenes" / "Area_H.glb").read_bytes())


def _rotate(q, v):
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return R @ v
