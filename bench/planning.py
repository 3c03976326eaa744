"""Benchmark: our planner (RRT-Connect + shortcut + clearance elastic band) beside plain
RRT-Connect with no post-processing (the paper's set-up), on the same pairs, same process.

    .venv/bin/python bench/planning.py [--areas Area_1 Area_2 Area_3] [--pairs 10] [--results results]

Floor plans come from RESULTS/floorplans/AREA when present, else from the synthetic areas'
exact ground truth (seed 42). Prints, per variant: paths per second per core (planning
only, one thread), median length / geodesic, median and minimum clearance along the paths,
and the ratios ours / baseline. Also the geodesic field time (one per pair, for sampling).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from indoornav.floorplan import FloorPlan  # noqa: E402
from indoornav.planning import (  # noqa: E402
    ClearanceMap,
    PathPlanner,
    PlannerParams,
    densify,
    path_length,
    sample_pairs,
    seed_ompl,
)
from indoornav.trajectories import synthetic_floorplan  # noqa: E402


def load_plan(results: Path, area: str) -> tuple[FloorPlan, str]:
    d = results / "floorplans" / area
    if (d / "floorplan.yaml").is_file():
        return FloorPlan.load(d), str(d)
    return synthetic_floorplan(area, 42), "synthetic ground truth (seed 42)"


def run_variant(cm: ClearanceMap, episodes, params: PlannerParams) -> dict[str, list[float]]:
    pl = PathPlanner(cm, params)
    out: dict[str, list[float]] = {"time": [], "ratio": [], "clr": [], "ok": []}
    for e in episodes:
        t0 = time.perf_counter()
        res = pl.plan(e.start, e.goal)
        out["time"].append(time.perf_counter() - t0)
        out["ok"].append(res.status == "ok")
        if res.status != "ok":
            continue
        out["ratio"].append(path_length(res.path) / e.geodesic_m)
        d = densify(res.path, cm.resolution)
        out["clr"].append(cm.clearance_at(d[:, 0], d[:, 1]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--areas", nargs="+", default=["Area_1", "Area_2", "Area_3"])
    ap.add_argument("--pairs", type=int, default=10, help="pairs per area")
    ap.add_argument("--results", default="results")
    ap.add_argument("--radius", type=float, default=0.18)
    ap.add_argument("--margin", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=42)
    args = ap.parse_args(argv)
    seed_ompl(args.seed)
    variants = {
        "ours (RRTConnect + post-processing)": PlannerParams(),
        "plain RRTConnect (no post-processing)": PlannerParams(postprocess=False),
    }
    acc = {k: {"time": [], "ratio": [], "clr": [], "ok": []} for k in variants}
    field_times = []
    for area in args.areas:
        plan, src = load_plan(Path(args.results), area)
        cm = ClearanceMap.from_floorplan(plan, args.radius, args.margin)
        t0 = time.perf_counter()
        eps = sample_pairs(cm, np.random.default_rng(args.seed), args.pairs, 2.0, 30.0)
        field_times.append((time.perf_counter() - t0) / max(1, len(eps)))
        print(f"{area}: {plan.shape[0]} x {plan.shape[1]} cells from {src}; {len(eps)} pairs, "
              f"sampling {field_times[-1]:.2f} s per pair (geodesic field per start)")
        for name, prm in variants.items():
            r = run_variant(cm, eps, prm)
            for k in acc[name]:
                acc[name][k] += r[k]
    print()
    print(f"{'variant':42s} {'paths/s/core':>12s} {'ok':>6s} {'med len/geo':>12s} {'med clr m':>10s} {'min clr m':>10s}")
    rows = {}
    for name, a in acc.items():
        clr = np.concatenate(a["clr"]) if a["clr"] else np.array([np.nan])
        med_path_clr = float(np.median([np.median(c) for c in a["clr"]])) if a["clr"] else float("nan")
        rows[name] = (len(a["time"]) / sum(a["time"]), float(np.mean(a["ok"])), float(np.median(a["ratio"])),
                      med_path_clr, float(clr.min()))
        pps, ok, ratio, mclr, minclr = rows[name]
        print(f"{name:42s} {pps:12.2f} {ok:6.0%} {ratio:12.3f} {mclr:10.3f} {minclr:10.3f}")
    (o, b) = list(rows.values())
    print(f"{'ratio ours / plain':42s} {o[0] / b[0]:12.2f} {'':6s} {o[2] / b[2]:12.3f} {o[3] / b[3]:10.3f} {o[4] / b[4]:10.3f}")
    print(f"median clearance = median over paths of the median clearance along the path; "
          f"required clearance {args.radius + args.margin:.2f} m; geodesic: 16-connected grid on the inflated map")
    return 0


if __name__ == "__main__":
    sys.exit(main())
