"""Exports of the rendered dataset and the expert episodes into the formats other tools load.

* :func:`export_pngs`: per-frame PNG files (``rgb/``, ``depth/`` uint16 mm, ``semantic/``, ...)
  and a ``frames.parquet`` naming them, per shard: the file-per-frame layout, on request;
* :func:`export_lerobot`: a LeRobotDataset (codebase v3.0: ``meta/info.json``,
  ``meta/stats.json``, ``meta/tasks.parquet``, ``meta/episodes/chunk-000/file-000.parquet``,
  ``data/chunk-000/file-NNN.parquet``), one episode per expert path, the RGB camera as an
  ``image`` feature (PNG bytes inside the data parquet, the format's non-video option), depth as
  a uint16 millimetre ``(H, W)`` array, the point goal and the pose as float32 vectors, the
  Habitat action id as ``action``;
* :func:`export_habitat`: Habitat PointNav episodes (``{area}.json.gz``: episode_id, scene_id,
  start_position, start_rotation, goals[].position, info.geodesic_distance; Habitat's y-up
  frame) and the area's mesh as binary glTF (``{area}.glb``, y-up, vertex colours).

Every export is written under a temporary name beside its target and renamed into place, and
the same inputs give the same bytes. ``indoornav export {png,lerobot,habitat}`` runs them.
"""

from __future__ import annotations

import gzip
import io
import json
import math
import os
import shutil
import struct
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

HABITAT_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # z-up -> y-up
LEROBOT_TASK = "navigate to the point goal"


class ExportError(ValueError):
    """Bad input for an export; the message names the file and the fix."""


@contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; it replaces ``path`` on success (else removed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o755)
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old.", dir=path.parent))
            os.replace(path, old / "x")
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _png(img: np.ndarray, level: int = 1) -> bytes:
    import cv2

    a = np.ascontiguousarray(img[:, :, ::-1] if img.ndim == 3 else img)
    ok, buf = cv2.imencode(".png", a, [cv2.IMWRITE_PNG_COMPRESSION, int(level)])
    if not ok:  # pragma: no cover
        raise ExportError("PNG encoding failed")
    return buf.tobytes()


# ----------------------------------------------------------------------------------------
# PNG files per frame
# ----------------------------------------------------------------------------------------


def export_pngs(index_paths: Sequence[str | os.PathLike], out_dir: str | os.PathLike, modalities: Sequence[str] | None = None,
                compression: int = 1) -> dict:
    """``out_dir/{area}/{shard}/{modality}/{path_id:05d}_{step:04d}.png`` and a frames.parquet
    with one file-name column per modality (the layout :func:`indoornav.learning.load_frames`
    and :class:`indoornav.data.Shard` also read). Depth as uint16 mm, instance as uint16
    (65535 = no hit), room as uint16."""
    from .data import find_shards, open_shard
    from .artifacts import write_parquet_atomic
    from .rendering import encode_for_png, frame_file

    out_dir = Path(out_dir)
    n_files = n_frames = 0
    with atomic_dir(out_dir) as tmp:
        for p in find_shards(index_paths):
            with open_shard(p) as sh:
                mods = list(modalities or sh.modalities)
                missing = [m for m in mods if m not in sh.modalities]
                if missing:
                    raise ExportError(f"{p}: modalities {missing} not rendered (it holds {sh.modalities})")
                df = sh.frames.copy()
                area = str(sh.meta.get("area", p.parent.parent.name))
                shard = str(sh.meta.get("shard", p.parent.name))
                d = tmp / area / shard
                for m in mods:
                    (d / m).mkdir(parents=True, exist_ok=True)
                    names = [frame_file(m, a, s) for a, s in zip(df["path_id"], df["step"])]
                    imgs = sh.read_all(m)
                    if m in ("instance", "room"):  # int32 as stored -> uint16 PNG; depth is stored in mm already
                        imgs = encode_for_png(m, imgs)
                    for name, img in zip(names, imgs[df["frame"].to_numpy()]):
                        (d / name).write_bytes(_png(img, compression))
                    df[m] = names
                    n_files += len(names)
                n_frames += len(df)
                meta = dict(sh.meta)
                meta.pop("container", None)
                meta["png"] = {"depth": "uint16 mm, 0 = no hit", "semantic": "uint8 class id, 255 = no hit",
                               "instance": "uint16, 65535 = no hit", "room": "uint16 room id, 0 = none"}
                write_parquet_atomic(df.drop(columns=["frame"]), d / "frames.parquet", metadata=meta)
    return {"frames": n_frames, "files": n_files}


# ----------------------------------------------------------------------------------------
# LeRobotDataset v3.0
# ----------------------------------------------------------------------------------------


def _image_stats(imgs: np.ndarray) -> dict:
    x = imgs.reshape(-1, imgs.shape[-1]).astype(np.float64) / 255.0
    col = lambda v: [[[float(c)]] for c in v]  # noqa: E731  (3, 1, 1) as LeRobot keeps image stats
    return {"min": col(x.min(0)), "max": col(x.max(0)), "mean": col(x.mean(0)), "std": col(x.std(0)),
            "count": [int(len(imgs))]}


def _vec_stats(a: np.ndarray) -> dict:
    a = np.asarray(a, np.float64).reshape(len(a), -1)
    return {"min": a.min(0).tolist(), "max": a.max(0).tolist(), "mean": a.mean(0).tolist(),
            "std": a.std(0).tolist(), "count": [int(len(a))]}


def export_lerobot(index_paths: Sequence[str | os.PathLike], out_dir: str | os.PathLike, fps: int = 10,
                   robot_type: str = "indoornav_pointnav", max_file_mb: float = 100.0) -> dict:
    """A LeRobotDataset (v3.0) of the rendered frames: one episode per expert path (in area,
    shard, path order). ``fps`` is nominal (one action per frame; ``timestamp = frame_index /
    fps``); the path's own step index is kept as ``observation.step``. Needs rgb and depth."""
    from .data import find_shards, open_shard

    shards = [open_shard(p) for p in find_shards(index_paths)]
    try:
        return _write_lerobot(shards, index_paths, out_dir, fps, robot_type, max_file_mb)
    finally:
        for sh in shards:
            sh.close()


def _write_lerobot(shards, index_paths, out_dir, fps, robot_type, max_file_mb) -> dict:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .actions import N_ACTIONS
    from .data import point_goal

    if not shards:
        raise ExportError(f"no rendered shards in {list(map(str, index_paths))}")
    for sh in shards:
        for m in ("rgb", "depth"):
            if m not in sh.modalities:
                raise ExportError(f"{sh.index_path}: modality {m!r} missing; the LeRobot export needs rgb and depth")
    H, W = shards[0].read("depth", [0]).shape[1:] if len(shards[0]) else (0, 0)
    features = {
        "observation.images.rgb": {"dtype": "image", "shape": [int(H), int(W), 3], "names": ["height", "width", "channel"]},
        "observation.depth": {"dtype": "uint16", "shape": [int(H), int(W)], "names": ["height", "width"],
                              "info": {"unit": "mm", "no_hit": 0}},
        "observation.state": {"dtype": "float32", "shape": [3], "names": ["x", "y", "yaw"]},
        "observation.point_goal": {"dtype": "float32", "shape": [2], "names": ["rho", "phi"]},
        "observation.step": {"dtype": "int64", "shape": [1], "names": None},
        "action": {"dtype": "int64", "shape": [1], "names": ["STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT"][:N_ACTIONS]},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }
    hf_features = {
        "observation.images.rgb": {"_type": "Image"},
        "observation.depth": {"shape": [int(H), int(W)], "dtype": "uint16", "_type": "Array2D"},
        "observation.state": {"feature": {"dtype": "float32", "_type": "Value"}, "length": 3, "_type": "Sequence"},
        "observation.point_goal": {"feature": {"dtype": "float32", "_type": "Value"}, "length": 2, "_type": "Sequence"},
        **{k: {"dtype": features[k]["dtype"], "_type": "Value"}
           for k in ("observation.step", "action", "timestamp", "frame_index", "episode_index", "index", "task_index")},
    }
    img_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    schema = pa.schema([
        ("observation.images.rgb", img_type),
        ("observation.depth", pa.list_(pa.list_(pa.uint16(), int(W)), int(H))),
        ("observation.state", pa.list_(pa.float32(), 3)),
        ("observation.point_goal", pa.list_(pa.float32(), 2)),
        ("observation.step", pa.int64()), ("action", pa.int64()), ("timestamp", pa.float32()),
        ("frame_index", pa.int64()), ("episode_index", pa.int64()), ("index", pa.int64()), ("task_index", pa.int64()),
    ], metadata={b"huggingface": json.dumps({"info": {"features": hf_features}}).encode()})

    episodes, stats_parts = [], {"rgb": [], "depth": [], "state": [], "goal": [], "action": [], "step": []}
    index = 0
    file_index, file_bytes, pending = 0, 0, []
    out_dir = Path(out_dir)
    with atomic_dir(out_dir) as tmp:
        def flush():
            nonlocal file_index, file_bytes, pending
            if not pending:
                return
            f = tmp / "data" / "chunk-000" / f"file-{file_index:03d}.parquet"
            f.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(pa.concat_tables(pending), f, compression="zstd", write_statistics=False)
            file_index += 1
            file_bytes, pending = 0, []

        for sh in shards:
            df = sh.frames.sort_values(["path_id", "step"], kind="stable").reset_index(drop=True)
            if len(df) == 0:
                continue
            rgb_all, depth_all = sh.read_all("rgb"), sh.read_all("depth")
            for pid, g in df.groupby("path_id", sort=True):
                f = g["frame"].to_numpy()
                rgb, depth = rgb_all[f], depth_all[f]
                T = len(g)
                rho, phi = point_goal(g["x"], g["y"], g["yaw"], g["goal_x"], g["goal_y"])
                state = g[["x", "y", "yaw"]].to_numpy(np.float32)
                goal = np.stack([rho, phi], 1).astype(np.float32)
                ep = len(episodes)
                pngs = [_png(im) for im in rgb]
                table = pa.table({
                    "observation.images.rgb": pa.array([{"bytes": b, "path": None} for b in pngs], img_type),
                    "observation.depth": pa.array([d.tolist() for d in depth], schema.field("observation.depth").type),
                    "observation.state": pa.array(list(state), pa.list_(pa.float32(), 3)),
                    "observation.point_goal": pa.array(list(goal), pa.list_(pa.float32(), 2)),
                    "observation.step": pa.array(g["step"].to_numpy(np.int64)),
                    "action": pa.array(g["action"].to_numpy(np.int64)),
                    "timestamp": pa.array((np.arange(T) / fps).astype(np.float32)),
                    "frame_index": pa.array(np.arange(T, dtype=np.int64)),
                    "episode_index": pa.array(np.full(T, ep, np.int64)),
                    "index": pa.array(np.arange(index, index + T, dtype=np.int64)),
                    "task_index": pa.array(np.zeros(T, np.int64)),
                }, schema=schema)
                nbytes = sum(map(len, pngs)) + depth.nbytes
                if pending and (file_bytes + nbytes) / 2**20 > max_file_mb:
                    flush()
                episodes.append({
                    "episode_index": ep, "tasks": [LEROBOT_TASK], "length": T,
                    "data/chunk_index": 0, "data/file_index": file_index,
                    "dataset_from_index": index, "dataset_to_index": index + T,
                    "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                    "indoornav/area": str(g["area"].iat[0]), "indoornav/shard": str(g["shard"].iat[0]),
                    "indoornav/path_id": int(pid),
                })
                pending.append(table)
                file_bytes += nbytes
                index += T
                for k, v in (("rgb", rgb[:, ::4, ::4]), ("depth", depth), ("state", state), ("goal", goal),
                             ("action", g["action"].to_numpy(np.int64)), ("step", g["step"].to_numpy(np.int64))):
                    stats_parts[k].append(v)
        flush()
        if not episodes:
            raise ExportError(f"no frames in {[str(s.index_path) for s in shards]}")
        cat = {k: np.concatenate(v) for k, v in stats_parts.items()}
        ts = np.concatenate([np.arange(e["length"]) / fps for e in episodes])
        stats = {
            "observation.images.rgb": _image_stats(cat["rgb"]),
            "observation.depth": _vec_stats(cat["depth"].reshape(len(cat["depth"]), -1).mean(1, keepdims=True)),
            "observation.state": _vec_stats(cat["state"]),
            "observation.point_goal": _vec_stats(cat["goal"]),
            "observation.step": _vec_stats(cat["step"]),
            "action": _vec_stats(cat["action"]),
            "timestamp": _vec_stats(ts),
            "frame_index": _vec_stats(np.concatenate([np.arange(e["length"]) for e in episodes])),
            "episode_index": _vec_stats(np.concatenate([np.full(e["length"], e["episode_index"]) for e in episodes])),
            "index": _vec_stats(np.arange(index)),
            "task_index": _vec_stats(np.zeros(index)),
        }
        stats["observation.depth"]["note"] = "statistics of the per-frame mean depth in mm"
        info = {
            "codebase_version": "v3.0",
            "robot_type": robot_type,
            "total_episodes": len(episodes),
            "total_frames": int(index),
            "total_tasks": 1,
            "chunks_size": 1000,
            "data_files_size_in_mb": int(max_file_mb),
            "video_files_size_in_mb": 200,
            "fps": int(fps),
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": None,
            "features": features,
        }
        (tmp / "meta").mkdir(parents=True, exist_ok=True)
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=4) + "\n")
        import pandas as pd

        pd.DataFrame({"task_index": [0]}, index=pd.Index([LEROBOT_TASK])).to_parquet(tmp / "meta" / "tasks.parquet")
        ep_file = tmp / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
        ep_file.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(episodes), ep_file, write_statistics=False)
    return {"episodes": len(episodes), "frames": int(index), "files": file_index + 4}


# ----------------------------------------------------------------------------------------
# Habitat PointNav episodes + scene .glb
# ----------------------------------------------------------------------------------------


def to_habitat(xyz) -> np.ndarray:
    """World (x, y, z up) -> Habitat (x, y up, z = -y_world)."""
    return np.asarray(xyz, np.float64) @ HABITAT_FROM_WORLD.T


def habitat_rotation(yaw: float) -> list[float]:
    """Quaternion [x, y, z, w] of an agent facing world yaw (Habitat agents look along -z;
    a rotation by theta about +y turns -z into (-sin theta, 0, -cos theta))."""
    theta = float(yaw) - math.pi / 2
    return [0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2)]


def write_glb(mesh, path: str | os.PathLike) -> None:
    """The mesh as binary glTF 2.0 in Habitat's y-up frame: positions, uint32 indices, vertex
    colours (COLOR_0, normalised uint8 RGBA); written atomically."""
    from .artifacts import write_bytes_atomic

    pos = to_habitat(mesh.vertices).astype(np.float32)
    idx = np.ascontiguousarray(mesh.triangles, np.uint32)
    col = np.concatenate([mesh.vertex_colors.astype(np.uint8), np.full((len(pos), 1), 255, np.uint8)], 1)
    blobs = [pos.tobytes(), col.tobytes(), idx.tobytes()]
    offsets, binary = [], b""
    for b in blobs:
        offsets.append(len(binary))
        binary += b + b"\0" * (-len(b) % 4)
    gltf = {
        "asset": {"version": "2.0", "generator": "indoornav"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "scene"}],
        # no material: glTF's default one, which shows the vertex colours (as Habitat-sim and trimesh do)
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 1}, "indices": 2, "mode": 4}]}],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": offsets[0], "byteLength": len(blobs[0]), "target": 34962},
            {"buffer": 0, "byteOffset": offsets[1], "byteLength": len(blobs[1]), "target": 34962},
            {"buffer": 0, "byteOffset": offsets[2], "byteLength": len(blobs[2]), "target": 34963},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
             "min": pos.min(0).tolist() if len(pos) else [0, 0, 0], "max": pos.max(0).tolist() if len(pos) else [0, 0, 0]},
            {"bufferView": 1, "componentType": 5121, "normalized": True, "count": len(col), "type": "VEC4"},
            {"bufferView": 2, "componentType": 5125, "count": int(idx.size), "type": "SCALAR"},
        ],
    }
    js = json.dumps(gltf, separators=(",", ":"), sort_keys=True).encode()
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    out = io.BytesIO()
    out.write(struct.pack("<4sII", b"glTF", 2, total))
    out.write(struct.pack("<I4s", len(js), b"JSON") + js)
    out.write(struct.pack("<I4s", len(binary), b"BIN\0") + binary)
    write_bytes_atomic(path, out.getvalue())


def habitat_episodes(paths_files: Sequence[str | os.PathLike], area: str, floor_z: float,
                     scene_id: str) -> list[dict]:
    """PointNav episodes of an area's planned paths (status ok), in shard and path order."""
    import pandas as pd

    eps = []
    for f in sorted(str(p) for p in paths_files):
        df = pd.read_parquet(f)
        need = ["path_id", "start_x", "start_y", "start_yaw", "goal_x", "goal_y", "geodesic_m", "euclidean_m", "status"]
        missing = [c for c in need if c not in df.columns]
        if missing:
            raise ExportError(f"{f}: columns {missing} missing (a trajectories shard_XXX.paths.parquet is expected)")
        shard = Path(f).name.split(".")[0]
        for r in df[df["status"].astype(str) == "ok"].sort_values("path_id").itertuples():
            start = to_habitat([r.start_x, r.start_y, floor_z])
            goal = to_habitat([r.goal_x, r.goal_y, floor_z])
            eps.append({
                "episode_id": str(len(eps)),
                "scene_id": scene_id,
                "start_position": [float(v) for v in start],
                "start_rotation": habitat_rotation(r.start_yaw),
                "info": {"geodesic_distance": float(r.geodesic_m), "euclidean_distance": float(r.euclidean_m),
                         "indoornav": {"area": area, "shard": shard, "path_id": int(r.path_id)}},
                "goals": [{"position": [float(v) for v in goal], "radius": None}],
                "shortest_paths": None,
                "start_room": None,
            })
    return eps


def export_habitat(paths_files: Sequence[str | os.PathLike], mesh_ply, mesh_labels, floorplan_dir, episodes_out,
                   glb_out, area: str, scene_id: str | None = None) -> dict:
    """``{area}.json.gz`` (PointNav v1 episodes) and ``{area}.glb`` (the scene)."""
    from .floorplan import FloorPlan
    from .artifacts import write_bytes_atomic
    from .mesh import load_mesh

    plan = FloorPlan.load(floorplan_dir)
    if "floor_z" not in plan.meta:
        raise ExportError(f"{floorplan_dir}/floorplan.yaml: key indoornav.floor_z missing (rebuild the floor plan)")
    scene_id = scene_id or f"scenes/{Path(glb_out).name}"
    eps = habitat_episodes(paths_files, area, float(plan.meta["floor_z"]), scene_id)
    write_glb(load_mesh(mesh_ply, mesh_labels), glb_out)
    raw = (json.dumps({"episodes": eps}, sort_keys=True) + "\n").encode()
    buf = io.BytesIO()
    with gzip.GzipFile(fileobj=buf, mode="wb", mtime=0, filename="") as gz:
        gz.write(raw)
    write_bytes_atomic(episodes_out, buf.getvalue())
    return {"episodes": len(eps)}


# ----------------------------------------------------------------------------------------
# Command line: indoornav export ...
# ----------------------------------------------------------------------------------------


def add_export(sub) -> None:
    p = sub.add_parser("export", help="export renders / episodes: per-frame PNGs, a LeRobot dataset, Habitat PointNav",
                       description="Export the rendered dataset or the expert episodes (see indoornav.exports).")
    s = p.add_subparsers(dest="format", required=True, metavar="FORMAT")
    a = s.add_parser("png", help="per-frame PNG files of rendered shards")
    a.add_argument("renders", nargs="+", help="frames.parquet files, shard folders or a folder above them")
    a.add_argument("--out", required=True, help="output folder (replaced atomically)")
    a.add_argument("--modalities", nargs="+", default=None)
    a.add_argument("--compression", type=int, default=1, choices=range(10), metavar="0-9")
    a.set_defaults(func=lambda ns: _print(export_pngs(ns.renders, ns.out, ns.modalities, ns.compression)))
    b = s.add_parser("lerobot", help="a LeRobotDataset (v3.0) of rendered shards")
    b.add_argument("renders", nargs="+", help="frames.parquet files, shard folders or a folder above them")
    b.add_argument("--out", required=True, help="dataset root (replaced atomically)")
    b.add_argument("--fps", type=int, default=10)
    b.set_defaults(func=lambda ns: _print(export_lerobot(ns.renders, ns.out, fps=ns.fps)))
    c = s.add_parser("habitat", help="Habitat PointNav episodes (json.gz) and the scene (.glb) of one area")
    c.add_argument("--area", required=True)
    c.add_argument("--results", default="results", help="the workflow's results folder")
    c.add_argument("--out", default=None, help="output folder (default RESULTS/exports/habitat)")
    c.set_defaults(func=_cmd_habitat)


def _cmd_habitat(ns) -> int:
    r = Path(ns.results)
    out = Path(ns.out) if ns.out else r / "exports" / "habitat"
    files = sorted((r / "trajectories" / ns.area).glob("shard_*.paths.parquet"))
    if not files:
        raise ExportError(f"{r / 'trajectories' / ns.area}: no shard_*.paths.parquet (run the trajectories stage)")
    return _print(export_habitat(files, r / "scenes" / ns.area / "mesh.ply", r / "scenes" / ns.area / "mesh_labels.parquet",
                                 r / "floorplans" / ns.area, out / "pointnav" / f"{ns.area}.json.gz",
                                 out / "scenes" / f"{ns.area}.glb", ns.area))


def _print(obj) -> int:
    print(json.dumps(obj, sort_keys=True))
    return 0
