"""Benchmark: the expert planner, guided RRT-Connect (default) beside plain RRT-Connect, per
map family, on the same pairs, in one process.

    .venv/bin/python bench/planning.py [--families synthetic room_maze loop_block building_outside]
        [--pairs 20] [--maps 2] [--resolution 0.05] [--results results]

Families: ``synthetic`` (Area_1, Area_2, ... from RESULTS/floorplans/AREA when present, else
the synthetic areas' exact ground truth, seed 42) and the generated test maps of
``tests/maps.py`` (room mazes of seeds 0, 1, ..., a loop round a central block, a building
whose outside is free). ``--maps`` maps per family, ``--pairs`` pairs per map, drawn as the
trajectory stage draws them (``sample_pairs``, min / max geodesic 2 / 30 m).

Each pair goes through the stage's whole per-pair path (``plan_and_roll``: up to 3 attempts,
post-processing, the expert rollout) with the default trajectory parameters; the pairs'
sampling (its geodesic fields and the map's graph) is counted too. Printed per family and
variant: planned % and ok % (of the pairs, all reachable), median and worst planned length / geodesic of
the ok paths, the minimum exact continuous clearance along every ok path (sampled every
half check step: res / 4 up to 5 cm cells; required: radius + margin), paths per second per
core (pairs / CPU seconds of sampling + planning + rollout; one thread) and the other
statuses. "planned %": pairs with a
path within replan_ratio x the geodesic (ok, or rollout_failed: the expert's controller could
not follow it); "ok %": demonstrations (the path and its rollout).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))

from maps import building_outside, loop_block, room_maze  # noqa: E402

from indoornav.actions import ActionSpace  # noqa: E402
from indoornav.floorplan import FloorPlan  # noqa: E402
from indoornav.planning import ClearanceMap, PathPlanner, densify, path_length, sample_pairs, seed_ompl  # noqa: E402
from indoornav.trajectories import TrajectoryParams, plan_and_roll, synthetic_floorplan  # noqa: E402

VARIANTS = {"guided RRTConnect": {}, "plain RRTConnect": {"guide": "none"}}


def family_maps(family: str, n: int, res: float, results: Path):
    for i in range(n):
        if family == "synthetic":
            area = f"Area_{i + 1}"
            d = results / "floorplans" / area
            if res == 0.05 and (d / "floorplan.yaml").is_file():
                yield area, FloorPlan.load(d)
            else:
                yield area, synthetic_floorplan(area, 42, resolution=res)
        elif family == "room_maze":
            yield f"maze_seed{i}", room_maze(res=res, seed=i)
        elif family == "loop_block":
            if i == 0:
                yield "loop_block", loop_block(res)
        elif family == "building_outside":
            if i == 0:
                yield "building_outside", building_outside(res)
        else:
            raise SystemExit(f"bench/planning.py: unknown family {family!r}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", nargs="+", default=["synthetic", "room_maze", "loop_block", "building_outside"])
    ap.add_argument("--maps", type=int, default=2, help="maps per family (synthetic: Area_1..; mazes: seeds 0..)")
    ap.add_argument("--pairs", type=int, default=20, help="pairs per map")
    ap.add_argument("--resolution", type=float, default=0.05, help="metres per cell of the generated maps")
    ap.add_argument("--results", default="results")
    ap.add_argument("--radius", type=float, default=0.18)
    ap.add_argument("--margin", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--worst", action="store_true",
                    help="print every pair that is not ok and the worst pair of each family and variant")
    args = ap.parse_args(argv)
    seed_ompl(args.seed)
    space = ActionSpace(0.25, 10.0)
    rows = []
    for fam in args.families:
        acc = {v: {"cpu": 0.0, "n": 0, "ok": 0, "planned": 0, "ratio": [], "clr": [], "status": {}, "worst": None}
               for v in VARIANTS}
        for name, plan in family_maps(fam, args.maps, args.resolution, Path(args.results)):
            c0 = time.process_time()
            cm = ClearanceMap.from_floorplan(plan, args.radius, args.margin)
            eps = sample_pairs(cm, np.random.default_rng(args.seed), args.pairs, 2.0, 30.0)
            t_sample = time.process_time() - c0
            print(f"{fam}/{name}: {plan.shape[0]} x {plan.shape[1]} cells at {plan.resolution} m, {len(eps)} pairs, "
                  f"sampling {t_sample / max(1, len(eps)):.3f} CPU s per pair (clearance, graph, one field per start)",
                  flush=True)
            for v, extra in VARIANTS.items():
                params = TrajectoryParams.from_config(extra)
                a = acc[v]
                a["cpu"] += t_sample
                c0 = time.process_time()
                planner = PathPlanner(cm, params.planner)
                for k, e in enumerate(eps):
                    rec = plan_and_roll(planner, e, k, params, space, 0.2)
                    a["n"] += 1
                    a["status"][rec.status] = a["status"].get(rec.status, 0) + 1
                    if args.worst and rec.status != "ok":
                        print(f"  {v}: {name} ({e.start[0]:.2f}, {e.start[1]:.2f}) -> ({e.goal[0]:.2f}, "
                              f"{e.goal[1]:.2f}): {rec.status}: {rec.message}")
                    a["planned"] += rec.status in ("ok", "rollout_failed")  # a path within replan_ratio
                    if len(rec.path):
                        ratio = path_length(rec.path) / e.geodesic_m
                        if rec.status == "ok":
                            a["ok"] += 1
                            a["ratio"].append(ratio)
                            d = densify(rec.path, 0.5 * cm.check_step)
                            a["clr"].append(float(cm.clearance_exact(d[:, 0], d[:, 1]).min()))
                        if a["worst"] is None or ratio > a["worst"][0]:
                            a["worst"] = (ratio, name, e.start, e.goal, e.geodesic_m, rec.status)
                a["cpu"] += time.process_time() - c0
        for v, a in acc.items():
            r = np.array(a["ratio"]) if a["ratio"] else np.array([np.nan])
            other = ", ".join(f"{s} {c}" for s, c in sorted(a["status"].items()) if s != "ok")
            rows.append((fam, v, 100.0 * a["planned"] / max(1, a["n"]), 100.0 * a["ok"] / max(1, a["n"]), a["n"],
                         float(np.median(r)), float(r.max()),
                         min(a["clr"]) if a["clr"] else float("nan"), a["n"] / max(a["cpu"], 1e-9), other or "-"))
            if args.worst and a["worst"]:
                w = a["worst"]
                print(f"  worst {v}: {w[1]} ({w[2][0]:.2f}, {w[2][1]:.2f}) -> ({w[3][0]:.2f}, {w[3][1]:.2f}), "
                      f"geodesic {w[4]:.2f} m, ratio {w[0]:.3f}, {w[5]}")
    print()
    print(f"required clearance {args.radius + args.margin:.3f} m; resolution {args.resolution} m (generated maps); "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    hdr = (f"| {'family':16s} | {'planner':17s} | {'planned %':>9s} | {'ok %':>6s} | {'pairs':>5s} | {'med len/geo':>11s} | "
           f"{'worst len/geo':>13s} | {'min clr m':>9s} | {'paths/s/core':>12s} | other statuses |")
    print(hdr)
    print("|" + "|".join("-" * (len(c)) for c in hdr.split("|")[1:-1]) + "|")
    for fam, v, planned, ok, n, med, worst, clr, pps, other in rows:
        print(f"| {fam:16s} | {v:17s} | {planned:9.1f} | {ok:6.1f} | {n:5d} | {med:11.3f} | {worst:13.3f} | {clr:9.3f} "
              f"| {pps:12.2f} | {other} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
