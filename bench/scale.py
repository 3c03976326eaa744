"""Scale: a synthetic area of about 80 million points (the size of S3DIS Area_5) through
ingest and floor plan, printing time and peak memory of each step.

    .venv/bin/python bench/scale.py [--points 80e6] [--dir /tmp/indoornav-scale]

Each step runs in its own process so that its peak resident memory (ru_maxrss) is its own.
The machine has 24 GiB; the steps must stay well under it.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")

STEP = r"""
import json, resource, sys, time
sys.path.insert(0, {src!r})
t = time.perf_counter()
step, d, density = sys.argv[1], sys.argv[2], float(sys.argv[3])
from pathlib import Path
d = Path(d)
if step == "generate":
    from indoornav.scenes.synthetic import SyntheticParams, generate_area, write_area
    p = SyntheticParams(width_range=(95.0, 100.0), depth_range=(38.0, 39.5), density=density)
    a = generate_area("Area_5", seed=5, params=p)
    info = write_area(a, d / "s3dis", None, seed=5)
elif step == "ingest":
    from indoornav.scenes.s3dis import ingest_area
    info = ingest_area(d / "s3dis" / "Area_5", d / "points.parquet", d / "rooms.csv")
else:
    from indoornav.floorplan import FloorPlanParams, build_floorplan
    plan = build_floorplan(d / "points.parquet", d / "rooms.csv", FloorPlanParams())
    plan.save(d / "floorplan")
    info = {{"shape": list(plan.shape), "free_m2": float(plan.free.sum() * plan.resolution ** 2)}}
info["seconds"] = time.perf_counter() - t
info["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
print(json.dumps(info))
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=float, default=80e6)
    ap.add_argument("--dir", default="/tmp/indoornav-scale")
    ap.add_argument("--keep", action="store_true")
    a = ap.parse_args()
    d = Path(a.dir)
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    # Sampled surface is about 5x the floor area (floor, ceiling, both faces of the walls,
    # furniture): a 95-100 m x 38-39.5 m floor carries about 18.7k m^2 of surface.
    density = a.points / 18700.0
    code = STEP.format(src=SRC)
    results = {}
    for step in ("generate", "ingest", "floorplan"):
        out = subprocess.run([sys.executable, "-c", code, step, str(d), str(density)], capture_output=True, text=True)
        if out.returncode != 0:
            print(out.stderr[-3000:])
            raise SystemExit(f"step {step} failed")
        results[step] = json.loads(out.stdout.strip().splitlines()[-1])
        r = results[step]
        extra = f", {r['n_points'] / 1e6:.1f} M points" if "n_points" in r else ""
        print(f"{step:10s} {r['seconds']:7.1f} s   peak RSS {r['peak_rss_gib']:5.2f} GiB{extra}")
    n = results["ingest"]["n_points"]
    print(f"ingest rate {n / results['ingest']['seconds'] / 1e6:.2f} M points/s; "
          f"floor plan {results['floorplan']['shape']} in {results['floorplan']['seconds']:.1f} s")
    print(f"largest peak RSS {max(r['peak_rss_gib'] for r in results.values()):.2f} GiB (limit 24 GiB)")
    if not a.keep:
        shutil.rmtree(d)


if __name__ == "__main__":
    main()
