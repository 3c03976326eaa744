"""OBJ parse rate: indoornav's vectorised 2D-3D-S reader beside open3d's reader, same file, same run.

    .venv/bin/python bench/obj.py [--faces 2000000] [--repeat 3] [--keep DIR]

Generates a labelled grid mesh of at least ``--faces`` triangles (y-up, ``v x y z r g b`` and
``f a b c`` lines, one material per 2000 faces, as 2D-3D-S writes them), then times
``parse_obj`` (raw geometry + materials), ``read_semantic_obj`` (plus labels and frame change)
and ``open3d.io.read_triangle_mesh`` on it; prints million faces per second and the ratios.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def make_mesh(n_faces: int, seed: int = 0):
    from indoornav.classes import CLASSES, ROOM_TYPES
    from indoornav.mesh import LabelledMesh

    k = int(np.ceil(np.sqrt(n_faces / 2))) + 1  # k x k vertices -> 2 (k-1)^2 triangles
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(k) * 0.05, np.arange(k) * 0.05)
    v = np.stack([gx.ravel(), gy.ravel(), rng.random(k * k) * 0.01], axis=1)
    i = np.arange(k - 1)
    a = (i[:, None] * k + i[None, :]).ravel()
    tri = np.concatenate([np.stack([a, a + 1, a + k + 1], 1), np.stack([a, a + k + 1, a + k], 1)])
    m = len(tri)
    group = np.arange(m) // 2000
    names = [
        f"{CLASSES[g % len(CLASSES)]}_{g % 7 + 1}_{ROOM_TYPES[(g // 13) % len(ROOM_TYPES)]}_{g // 100 + 1}_1"
        for g in range(group.max() + 1)
    ]
    cls = group % len(CLASSES)
    mesh = LabelledMesh(v, tri, rng.integers(0, 256, size=(k * k, 3)), cls, group + 1, np.zeros(m))
    return mesh, [names[g] for g in group]


def best(fn, repeat):
    t = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        t.append(time.perf_counter() - t0)
    return min(t), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, default=2_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", default=None, help="directory to keep the generated OBJ in")
    args = ap.parse_args()

    import open3d as o3d

    from indoornav.scenes.stanford2d3ds import parse_obj, read_semantic_obj, write_semantic_obj

    tmp = Path(args.keep or tempfile.mkdtemp(prefix="objbench_"))
    obj = tmp / "area_1" / "3d" / "semantic.obj"
    if not obj.is_file():
        t0 = time.perf_counter()
        mesh, names = make_mesh(args.faces)
        write_semantic_obj(mesh, names, obj)
        print(f"generated {mesh.n_faces:,} faces, {len(mesh.vertices):,} vertices in {time.perf_counter() - t0:.1f} s")
    size = os.path.getsize(obj) / 2**20
    t_o3d, ref = best(lambda: o3d.io.read_triangle_mesh(str(obj)), args.repeat)
    n = len(ref.triangles)
    t_raw, raw = best(lambda: parse_obj(obj), args.repeat)
    t_sem, (m, _) = best(lambda: read_semantic_obj(obj, warn=lambda s: None), args.repeat)
    assert len(raw.triangles) == n == m.n_faces, (len(raw.triangles), n, m.n_faces)
    print(f"file: {obj} ({size:.0f} MiB, {n:,} faces), best of {args.repeat}")
    print(f"open3d read_triangle_mesh : {t_o3d:6.2f} s  {n / t_o3d / 1e6:6.2f} M faces/s")
    print(f"indoornav parse_obj       : {t_raw:6.2f} s  {n / t_raw / 1e6:6.2f} M faces/s  ratio {t_o3d / t_raw:5.2f}x")
    print(f"indoornav read_semantic_obj: {t_sem:6.2f} s  {n / t_sem / 1e6:6.2f} M faces/s  ratio {t_o3d / t_sem:5.2f}x")
    if args.keep is None:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
