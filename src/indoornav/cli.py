"""The ``indoornav`` command line: ``indoornav plan ...`` (single-path mode) and friends."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _load_config(path: str | None) -> dict[str, Any]:
    import yaml

    if path is None:
        default = Path("config/config.yaml")
        if not default.is_file():
            return {}
        path = str(default)
    p = Path(path)
    if not p.is_file():
        raise SystemExit(f"indoornav: --config {path}: no such file")
    doc = yaml.safe_load(p.read_text()) or {}
    if not isinstance(doc, dict):
        raise SystemExit(f"indoornav: --config {path}: expected a mapping of config keys")
    return doc


def cmd_plan(args: argparse.Namespace) -> int:
    from .planning import PlanningError
    from .trajectories import plan_single

    cfg = _load_config(args.config)
    plan_dir = Path(args.results) / "floorplans" / args.area
    if not (plan_dir / "floorplan.yaml").is_file():
        print(f"indoornav plan: {plan_dir}/floorplan.yaml missing; run the floorplans stage for {args.area} "
              "first (e.g. make run) or pass --results", file=sys.stderr)
        return 2
    out = args.out or str(Path(args.results) / "single" / args.area / "path")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    try:
        info = plan_single(plan_dir, args.start, args.goal, out, pixels=args.pixels,
                           seed=int(args.seed if args.seed is not None else cfg.get("seed", 42)), area=args.area,
                           trajectories=cfg.get("trajectories"), robot=cfg.get("robot"), actions=cfg.get("actions"),
                           start_yaw=args.yaw)
    except PlanningError as e:
        print(f"indoornav plan: {e}", file=sys.stderr)
        return 2
    print(json.dumps(info, indent=2, default=float))
    return 0 if info["status"] == "ok" else 1


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="indoornav", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser(
        "plan",
        help="plan one expert path on an area's floor plan (single-path mode)",
        description="Plan one path with OMPL, roll the expert out and write the steps (parquet) and a PNG "
        "of the floor plan with the path (start blue, goal green). Points are 'x,y' in metres, 'row,col' "
        "with --pixels, or a room name (office_3). Negative values: write --start=-4.1,10.2.",
    )
    p.add_argument("--area", required=True, help="area name, e.g. Area_1")
    p.add_argument("--start", required=True, help="x,y (m), row,col with --pixels, or a room name")
    p.add_argument("--goal", required=True, help="x,y (m), row,col with --pixels, or a room name")
    p.add_argument("--pixels", action="store_true", help="--start/--goal are row,col pixels")
    p.add_argument("--results", default="results", help="results root (floor plan from results/floorplans/AREA)")
    p.add_argument("--out", default=None, help="output prefix (default RESULTS/single/AREA/path)")
    p.add_argument("--config", default=None, help="config file for robot/actions/trajectories keys "
                   "(default config/config.yaml when present)")
    p.add_argument("--seed", type=int, default=None, help="seed (default: the config's seed)")
    p.add_argument("--yaw", type=float, default=None, help="initial yaw in radians (default: seeded random)")
    p.set_defaults(func=cmd_plan)
    from .cli_workflow import add_subcommands

    add_subcommands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
