"""Ingest throughput: S3DIS text files -> points.parquet, beside bare library reads.

    .venv/bin/python bench/ingest.py [--points 12e6] [--dir /tmp/indoornav-bench-ingest]

Writes an S3DIS-like file set (rooms of annotation files, lines 'x y z r g b'), then in the
same process times: indoornav's ingest all the way to parquet; numpy.loadtxt on a 1-million-
line sample; a bare pyarrow.csv.read_csv and a bare pandas.read_csv(engine="c", float32) over
the same files. Prints lines per second and the ratios (the aims: >= 3x loadtxt, >= 0.8x the
faster bare read).
"""

from __future__ import annotations

import argparse
import io
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from indoornav.scenes.s3dis import ingest_area  # noqa: E402
from indoornav.scenes.synthetic import format_points  # noqa: E402

CLASSES = ["wall", "floor", "ceiling", "chair", "table", "clutter", "door", "bookcase"]


def make_files(root: Path, n_points: int, seed: int = 0) -> list[Path]:
    rng = np.random.default_rng(seed)
    files = []
    per_room = 400_000
    n_rooms = max(1, int(np.ceil(n_points / per_room)))
    for r in range(n_rooms):
        ann = root / "Area_1" / f"office_{r + 1}" / "Annotations"
        ann.mkdir(parents=True, exist_ok=True)
        left = min(per_room, n_points - r * per_room)
        sizes = rng.multinomial(left, np.ones(len(CLASSES)) / len(CLASSES))
        for k, (c, n) in enumerate(zip(CLASSES, sizes)):
            xyz = rng.uniform([-30, -20, -0.5], [30, 20, 3.0], size=(n, 3))
            rgb = rng.integers(0, 256, size=(n, 3))
            p = ann / f"{c}_{k + 1}.txt"
            p.write_bytes(format_points(xyz, rgb))
            files.append(p)
    return files


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=float, default=12e6)
    ap.add_argument("--dir", default="/tmp/indoornav-bench-ingest")
    ap.add_argument("--keep", action="store_true")
    a = ap.parse_args()
    root = Path(a.dir)
    if root.exists():
        shutil.rmtree(root)
    n = int(a.points)
    t = time.perf_counter()
    files = make_files(root, n)
    print(f"wrote {n / 1e6:.1f} M lines in {len(files)} files ({time.perf_counter() - t:.1f} s)")

    import pandas as pd
    import pyarrow.csv as pcsv

    # Warm the page cache so every reader starts equal.
    for p in files:
        p.read_bytes()

    t = time.perf_counter()
    info = ingest_area(root / "Area_1", root / "points.parquet", root / "rooms.csv")
    ours = info["n_points"] / (time.perf_counter() - t)

    sample = b"".join(p.read_bytes() for p in files[:8])
    sample = b"\n".join(sample.split(b"\n")[:1_000_000]) + b"\n"
    k = sample.count(b"\n")
    t = time.perf_counter()
    np.loadtxt(io.BytesIO(sample), dtype=np.float64)
    loadtxt = k / (time.perf_counter() - t)

    t = time.perf_counter()
    m = 0
    opts = pcsv.ParseOptions(delimiter=" ")
    ro = pcsv.ReadOptions(autogenerate_column_names=True)
    for p in files:
        m += pcsv.read_csv(p, read_options=ro, parse_options=opts).num_rows
    pa_rate = m / (time.perf_counter() - t)

    t = time.perf_counter()
    m = 0
    dt = {0: np.float32, 1: np.float32, 2: np.float32, 3: np.uint8, 4: np.uint8, 5: np.uint8}
    for p in files:
        m += len(pd.read_csv(p, sep=" ", header=None, engine="c", dtype=dt))
    pd_rate = m / (time.perf_counter() - t)

    best = max(pa_rate, pd_rate)
    print(f"indoornav ingest (text -> points.parquet): {ours / 1e6:6.2f} M lines/s")
    print(f"numpy.loadtxt (1 M-line sample):           {loadtxt / 1e6:6.2f} M lines/s   ratio ours/loadtxt = {ours / loadtxt:.2f} (aim >= 3)")
    print(f"bare pyarrow.csv.read_csv:                 {pa_rate / 1e6:6.2f} M lines/s   ratio ours/pyarrow = {ours / pa_rate:.2f}")
    print(f"bare pandas.read_csv(c, float32):          {pd_rate / 1e6:6.2f} M lines/s   ratio ours/pandas  = {ours / pd_rate:.2f}")
    print(f"ratio ours / faster bare read = {ours / best:.2f} (aim >= 0.8)")
    if not a.keep:
        shutil.rmtree(root)


if __name__ == "__main__":
    main()
