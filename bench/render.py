"""Rendering throughput: the whole path (rays, cast, shade, PNG encode, atomic write) against
the bare Embree ``cast_rays`` of the same rays, in the same process; Blender beside it when a
``bpy`` venv exists (see bench/blender_render.py).

    .venv/bin/python bench/render.py                      # synthetic Area_1 (seed 42), 128 frames
    .venv/bin/python bench/render.py --frames 256 --sizes 128 256 --threads 1 2
    .venv/bin/python bench/render.py --mesh results/scenes/Area_1 --floorplan results/floorplans/Area_1

Prints one line per (size, nthreads): frames/s of the bare cast and of the whole path, the
whole path per core, and their ratio (goal >= 0.5); writes the numbers to --json.
``nthreads`` is Embree's thread count and the number of PNG writer threads.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from indoornav.floorplan import FloorPlan  # noqa: E402
from indoornav.io import write_json_atomic  # noqa: E402
from indoornav.mesh import load_mesh, save_mesh  # noqa: E402
from indoornav.rendering import SHARD_BATCH_RAYS, CameraSpec, DatasetSpec, Renderer, render_shard  # noqa: E402

CAMERA_HEIGHT = 0.8


def synthetic_scene(seed: int, area: str):
    from indoornav.scenes.synthetic import area_mesh, generate_area

    a = generate_area(area, seed=seed)
    mesh, _ = area_mesh(a)
    rects = [r.rect for r in a.rooms]
    return mesh, a.floor_z, rects


def sample_poses(n: int, seed: int, rects=None, plan: FloorPlan | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if rects:
        out = []
        for i in rng.integers(len(rects), size=n):
            x0, y0, x1, y1 = rects[i]
            m = min(0.3, (x1 - x0) / 3, (y1 - y0) / 3)
            out.append((rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m), rng.uniform(-math.pi, math.pi)))
        return np.array(out)
    rr, cc = np.nonzero(plan.free)
    k = rng.integers(len(rr), size=n)
    x, y = plan.pixel_to_world(rr[k], cc[k])
    return np.stack([x, y, rng.uniform(-math.pi, math.pi, n)], axis=1)


def bare_cast_seconds(renderer: Renderer, poses: np.ndarray) -> float:
    """Seconds spent in cast_rays alone, with the same batching as render_shard."""
    cam = renderer.camera
    per = max(1, SHARD_BATCH_RAYS // (cam.width * cam.height))
    total = 0.0
    for a in range(0, len(poses), per):
        rays = renderer.rays(poses[a : a + per])
        t = time.perf_counter()
        renderer.cast(rays)
        total += time.perf_counter() - t
    return total


def blender(ply: Path, poses: np.ndarray, floor_z: float, size: int, fov: float, threads: int, engine: str,
            work: Path, py: str, timeout: float) -> dict:
    job = {
        "ply": str(ply),
        "poses": [[float(x), float(y), floor_z + CAMERA_HEIGHT, float(t)] for x, y, t in poses],
        "width": size, "height": size, "fov_deg": fov, "threads": threads, "engine": engine,
        "out_dir": str(work / "blender"),
    }
    (work / "blender").mkdir(parents=True, exist_ok=True)
    jp = work / f"blender_{engine}_{size}.json"
    jp.write_text(json.dumps(job))
    try:
        p = subprocess.run([py, str(ROOT / "bench" / "blender_render.py"), str(jp)], capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"engine": engine, "error": f"timed out after {timeout:.0f} s"}
    for line in p.stdout.splitlines():
        if line.startswith("BLENDER_RESULT "):
            return json.loads(line[len("BLENDER_RESULT "):])
    return {"engine": engine, "error": f"no result (rc {p.returncode}): {p.stderr[-300:]}"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=128)
    ap.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=2, help="best of this many runs")
    ap.add_argument("--fov", type=float, default=90.0)
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--area", default="Area_1")
    ap.add_argument("--mesh", type=Path, help="a scenes/{area} dir with mesh.ply + mesh_labels.parquet")
    ap.add_argument("--floorplan", type=Path, help="its floorplans/{area} dir (floor_z, free cells for poses)")
    ap.add_argument("--png-compression", type=int, default=1)
    ap.add_argument("--work", type=Path, default=ROOT / "benchmarks" / "render" / "work")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "render" / "bench.json")
    ap.add_argument("--blender-python", default=os.environ.get("BPY_PYTHON", "/tmp/bpyvenv/bin/python"))
    ap.add_argument("--blender-frames", type=int, default=6)
    ap.add_argument("--blender-timeout", type=float, default=900)
    ap.add_argument("--no-blender", action="store_true")
    ap.add_argument("--blender-default", action="store_true",
                    help="also Blender's default engine (EEVEE Next; without a GPU it runs in software GL, "
                    "about 6 minutes a frame at 128x128 here): 2 frames at the smallest size")
    args = ap.parse_args(argv)

    work = args.work
    shutil.rmtree(work, ignore_errors=True)
    (work / "scene").mkdir(parents=True)
    if args.mesh:
        mesh = load_mesh(args.mesh / "mesh.ply", args.mesh / "mesh_labels.parquet")
        if not args.floorplan:
            ap.error("--mesh needs --floorplan (floor height and free cells for the poses)")
        plan = FloorPlan.load(args.floorplan)
        floor_z = float(plan.meta["floor_z"])
        poses = sample_poses(args.frames, args.seed, plan=plan)
        src = f"{args.mesh}"
    else:
        mesh, floor_z, rects = synthetic_scene(args.seed, args.area)
        poses = sample_poses(args.frames, args.seed, rects=rects)
        src = f"synthetic {args.area} seed {args.seed}"
    save_mesh(mesh, work / "scene" / "mesh.ply", work / "scene" / "mesh_labels.parquet")
    FloorPlan(free=np.ones((4, 4), bool), resolution=1.0, origin=(0.0, 0.0), meta={"floor_z": floor_z}).save(work / "fp")
    import pandas as pd

    n = len(poses)
    pd.DataFrame({
        "path_id": np.zeros(n, np.int32), "step": np.arange(n, dtype=np.int32),
        "x": poses[:, 0], "y": poses[:, 1], "yaw": poses[:, 2], "action": np.ones(n, np.int8),
    }).to_parquet(work / "steps.parquet")
    print(f"mesh: {src}, {mesh.n_faces:,} triangles; {n} frames (rgb + depth + semantic PNG, level "
          f"{args.png_compression}); cpu cores: {os.cpu_count()}; load average {os.getloadavg()[0]:.2f}")
    rows = []
    for size in args.sizes:
        for nt in args.threads:
            cam = CameraSpec(size, size, args.fov, CAMERA_HEIGHT)
            renderer = Renderer(mesh, cam, nthreads=nt, floor_z=floor_z)
            spec = DatasetSpec.from_config("bench", {"width": size, "height": size, "fov_deg": args.fov,
                                                     "modalities": ["rgb", "depth", "semantic"],
                                                     "keyframes": {"mode": "every_k", "every_k": 1},
                                                     "png_compression": args.png_compression})
            cast_s, whole_s, render_s = [], [], []
            for _ in range(args.repeat):
                cast_s.append(bare_cast_seconds(renderer, poses))
                t = time.perf_counter()
                renderer.render(poses)
                render_s.append(time.perf_counter() - t)
                summ = render_shard(work / "steps.parquet", work / "scene" / "mesh.ply",
                                    work / "scene" / "mesh_labels.parquet", work / "fp", work / "out",
                                    spec, camera_height=CAMERA_HEIGHT, nthreads=nt, area="bench", shard="0",
                                    mesh=mesh)
                whole_s.append(summ["seconds"])
            row = {
                "size": size, "nthreads": nt, "frames": n,
                "cast_fps": n / min(cast_s), "render_fps": n / min(render_s), "whole_fps": n / min(whole_s),
            }
            row["whole_fps_per_core"] = row["whole_fps"] / nt
            row["whole_over_cast"] = row["whole_fps"] / row["cast_fps"]
            rows.append(row)
            print(f"{size}x{size} nthreads={nt}: bare cast {row['cast_fps']:7.1f} f/s | rays+cast+shade "
                  f"{row['render_fps']:7.1f} f/s | whole path {row['whole_fps']:7.1f} f/s "
                  f"({row['whole_fps_per_core']:6.1f} per core) | whole/cast {row['whole_over_cast']:.2f}", flush=True)
    out = {"mesh": src, "triangles": mesh.n_faces, "frames": n, "rows": rows, "blender": []}

    if args.no_blender:
        print("blender: skipped (--no-blender)")
    elif not Path(args.blender_python).exists():
        print(f"blender: skipped, no bpy venv at {args.blender_python} (see bench/blender_render.py to make one)")
    else:
        bp = poses[: args.blender_frames]
        for size in args.sizes:
            nt = max(args.threads)
            ours = next(r for r in rows if r["size"] == size and r["nthreads"] == nt)
            engines = ["CYCLES"] + (["DEFAULT"] if args.blender_default and size == min(args.sizes) else [])
            for engine in engines:
                res = blender(work / "scene" / "mesh.ply", bp if engine == "CYCLES" else bp[:2], floor_z, size,
                              args.fov, nt, engine, work, args.blender_python, args.blender_timeout)
                res.update(size=size, nthreads=nt)
                out["blender"].append(res)
                if res.get("error"):
                    print(f"blender {engine} {size}x{size}: failed: {res['error']}")
                    continue
                bfps = 1.0 / res["per_frame_s"]
                res["speedup_whole"] = ours["whole_fps"] / bfps
                print(f"blender {res['engine']} {size}x{size} threads={nt}: {bfps:.2f} f/s "
                      f"(median after the first; load {res['load_s']:.1f} s, first frame {res['first_s']:.2f} s, "
                      f"{res['frames']} frames, RGB only, emission shader, 1 sample, persistent data) "
                      f"-> our whole path (rgb+depth+semantic) is {res['speedup_whole']:.0f}x faster", flush=True)
    write_json_atomic(args.json, out)
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
