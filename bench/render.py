"""Rendering throughput: the whole path of ``render_shard`` (frame selection, rays, cast, shade,
compress, write the shard container and frames.parquet atomically) against the bare Embree
``cast_rays`` of the same rays, in the same process, on the default mesh (synthetic Area_1) and
on the same mesh subdivided to 1-2 million triangles; Blender beside it when a ``bpy`` venv
exists (see bench/blender_render.py).

    .venv/bin/python bench/render.py                      # both meshes, 64^2 and 128^2, 1 and 2 threads
    .venv/bin/python bench/render.py --meshes default --frames 256 --sizes 128 256
    .venv/bin/python bench/render.py --mesh results/scenes/Area_1 --floorplan results/floorplans/Area_1

Prints one line per (mesh, size, nthreads): frames/s of the bare cast, of rays+cast+shade and of
the whole path (from the first ray to the container renamed into place), whole/cast (goal >= 0.8)
and the job's setup beside it (mesh hash, frame selection, Embree scene, frames.parquet), the
CPU milliseconds per frame of the cast and of the whole job (all threads; a measure of work that
load does not change much), then the container's bytes per frame beside PNG's
(level 1, encoded in memory only); writes the numbers to --json. ``nthreads`` is Embree's thread
count; the writer compresses on one thread beside it. The load average is printed: the machine
is shared, so compare only numbers of one run.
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
from indoornav.artifacts import write_json_atomic  # noqa: E402
from indoornav.mesh import load_mesh, save_mesh  # noqa: E402
from indoornav.rendering import SHARD_BATCH_RAYS, CameraSpec, DatasetSpec, Renderer, render_shard  # noqa: E402

CAMERA_HEIGHT = 0.8


def synthetic_scene(seed: int, area: str):
    from indoornav.scenes.synthetic import area_mesh, generate_area

    a = generate_area(area, seed=seed)
    mesh, _ = area_mesh(a)
    rects = [r.rect for r in a.rooms]
    return mesh, a.floor_z, rects


def subdivide(mesh, times: int):
    """Each triangle split into 4 at its edge midpoints, ``times`` times (labels kept, colours
    averaged): the same geometry with 4^times as many triangles."""
    from indoornav.mesh import LabelledMesh

    for _ in range(times):
        v = mesh.vertices.astype(np.float64)[mesh.triangles]  # (M, 3, 3)
        c = mesh.vertex_colors.astype(np.float64)[mesh.triangles]
        mv = (v + np.roll(v, -1, axis=1)) / 2  # midpoints ab, bc, ca
        mc = (c + np.roll(c, -1, axis=1)) / 2
        verts = np.concatenate([v, mv], axis=1).reshape(-1, 3)  # 6 per face: a b c ab bc ca
        cols = np.concatenate([c, mc], axis=1).reshape(-1, 3)
        base = (np.arange(len(v)) * 6)[:, None, None]
        local = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])
        tris = (base + local[None]).reshape(-1, 3)
        rep = lambda a: np.repeat(a, 4)  # noqa: E731
        mesh = LabelledMesh(verts.astype(np.float32), tris.astype(np.int32), np.rint(cols).astype(np.uint8),
                            rep(mesh.face_cls), rep(mesh.face_instance), rep(mesh.face_room))
    return mesh


def png_bytes_per_frame(views: dict, level: int = 1) -> float:
    import cv2

    from indoornav.rendering import encode_for_png

    tot = 0
    n = len(next(iter(views.values())))
    for m, a in views.items():
        enc = encode_for_png(m, a)
        for im in enc:
            im = im[:, :, ::-1] if im.ndim == 3 else im
            tot += len(cv2.imencode(".png", np.ascontiguousarray(im), [cv2.IMWRITE_PNG_COMPRESSION, level])[1])
    return tot / n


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


def cpu_seconds() -> float:
    """CPU time of this process, all its threads (Embree's, the writer's)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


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
    ap.add_argument("--frames", type=int, default=1024, help="frames per pass")
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=5, help="best of this many interleaved runs")
    ap.add_argument("--fov", type=float, default=90.0)
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--area", default="Area_1")
    ap.add_argument("--meshes", nargs="+", default=["default", "subdivided"], choices=["default", "subdivided"],
                    help="the synthetic area's mesh and/or the same subdivided (--subdivide times)")
    ap.add_argument("--subdivide", type=int, default=2, help="4^k triangles per triangle (2: 88,878 -> 1.42 M)")
    ap.add_argument("--mesh", type=Path, help="a scenes/{area} dir with mesh.ply + mesh_labels.parquet (instead)")
    ap.add_argument("--floorplan", type=Path, help="its floorplans/{area} dir (floor_z, free cells for poses)")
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
        base = load_mesh(args.mesh / "mesh.ply", args.mesh / "mesh_labels.parquet")
        if not args.floorplan:
            ap.error("--mesh needs --floorplan (floor height and free cells for the poses)")
        plan = FloorPlan.load(args.floorplan)
        floor_z = float(plan.meta["floor_z"])
        poses = sample_poses(args.frames, args.seed, plan=plan)
        meshes = [(str(args.mesh), base)]
    else:
        base, floor_z, rects = synthetic_scene(args.seed, args.area)
        poses = sample_poses(args.frames, args.seed, rects=rects)
        meshes = []
        for kind in args.meshes:
            if kind == "default":
                meshes.append((f"synthetic {args.area} seed {args.seed}", base))
            else:
                meshes.append((f"synthetic {args.area} seed {args.seed}, subdivided x{4 ** args.subdivide}",
                               subdivide(base, args.subdivide)))
    FloorPlan(free=np.ones((4, 4), bool), resolution=1.0, origin=(0.0, 0.0), meta={"floor_z": floor_z}).save(work / "fp")
    import pandas as pd

    n = len(poses)
    pd.DataFrame({
        "path_id": np.zeros(n, np.int32), "step": np.arange(n, dtype=np.int32),
        "x": poses[:, 0], "y": poses[:, 1], "yaw": poses[:, 2], "action": np.ones(n, np.int8),
    }).to_parquet(work / "steps.parquet")
    print(f"{n} frames (rgb + depth + semantic into frames.zarr.zip); cpu cores: {os.cpu_count()}; "
          f"load average {os.getloadavg()[0]:.2f}")
    rows = []
    for src, mesh in meshes:
        print(f"mesh: {src}, {mesh.n_faces:,} triangles", flush=True)
        save_mesh(mesh, work / "scene" / "mesh.ply", work / "scene" / "mesh_labels.parquet")
        for size in args.sizes:
            for nt in args.threads:
                cam = CameraSpec(size, size, args.fov, CAMERA_HEIGHT)
                renderer = Renderer(mesh, cam, nthreads=nt, floor_z=floor_z)
                spec = DatasetSpec.from_config("bench", {"width": size, "height": size, "fov_deg": args.fov,
                                                         "modalities": ["rgb", "depth", "semantic"],
                                                         "keyframes": {"mode": "every_k", "every_k": 1}})
                renderer.max_rays = SHARD_BATCH_RAYS  # the batches render_shard uses
                cast_s, whole_s, render_s, job_s, cast_cpu, whole_cpu = [], [], [], [], [], []
                for _ in range(args.repeat):  # the three interleaved, best of each (the machine may be shared)
                    c0 = cpu_seconds()
                    cast_s.append(bare_cast_seconds(renderer, poses))
                    cast_cpu.append(cpu_seconds() - c0)
                    t = time.perf_counter()
                    renderer.render(poses, stored=True)
                    render_s.append(time.perf_counter() - t)
                    t, c0 = time.perf_counter(), cpu_seconds()
                    summ = render_shard(work / "steps.parquet", work / "scene" / "mesh.ply",
                                        work / "scene" / "mesh_labels.parquet", work / "fp", work / "out",
                                        spec, camera_height=CAMERA_HEIGHT, nthreads=nt, area="bench", shard="0",
                                        mesh=mesh)
                    job_s.append(time.perf_counter() - t)
                    whole_cpu.append(cpu_seconds() - c0)
                    whole_s.append(summ["seconds"])
                row = {
                    "mesh": src, "triangles": mesh.n_faces, "size": size, "nthreads": nt, "frames": n,
                    "cast_fps": n / min(cast_s), "render_fps": n / min(render_s), "whole_fps": n / min(whole_s),
                    "setup_s": min(j - w for j, w in zip(job_s, whole_s)),
                    "cast_cpu_ms_per_frame": 1e3 * min(cast_cpu) / n, "job_cpu_ms_per_frame": 1e3 * min(whole_cpu) / n,
                    "container_bytes_per_frame": summ["bytes"] / n, "load_average": os.getloadavg()[0],
                }
                row["whole_over_cast"] = row["whole_fps"] / row["cast_fps"]
                rows.append(row)
                print(f"  {size}x{size} nthreads={nt}: bare cast {row['cast_fps']:7.1f} f/s | rays+cast+shade "
                      f"{row['render_fps']:7.1f} f/s | whole path {row['whole_fps']:7.1f} f/s | whole/cast "
                      f"{row['whole_over_cast']:.2f} | + setup {row['setup_s']:.2f} s | cpu ms/frame cast "
                      f"{row['cast_cpu_ms_per_frame']:.2f} job {row['job_cpu_ms_per_frame']:.2f} | load "
                      f"{row['load_average']:.2f}", flush=True)
            views = Renderer(mesh, CameraSpec(size, size, args.fov, CAMERA_HEIGHT), floor_z=floor_z).render(poses[:64])
            pngb = png_bytes_per_frame(views)
            print(f"  {size}x{size}: container {rows[-1]['container_bytes_per_frame']:.0f} bytes/frame "
                  f"(PNG level 1 would be {pngb:.0f} bytes/frame in 3 files)", flush=True)
            for r in rows:
                if r["mesh"] == src and r["size"] == size:
                    r["png_bytes_per_frame"] = pngb
    out = {"frames": n, "rows": rows, "blender": []}
    src, mesh = meshes[0]
    save_mesh(mesh, work / "scene" / "mesh.ply", work / "scene" / "mesh_labels.parquet")

    if args.no_blender:
        print("blender: skipped (--no-blender)")
    elif not Path(args.blender_python).exists():
        print(f"blender: skipped, no bpy venv at {args.blender_python} (see bench/blender_render.py to make one)")
    else:
        bp = poses[: args.blender_frames]
        for size in args.sizes:
            nt = max(args.threads)
            ours = next(r for r in rows if r["size"] == size and r["nthreads"] == nt and r["mesh"] == src)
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
