"""The ``indoornav`` command line: ``indoornav plan ...`` (single-path mode) and friends.

Every command checks its arguments and its config before it works; a user error (a bad
argument, a bad config key, a missing or unwritable file, a start inside a wall) prints one
line naming the argument or key and the fix, and exits 2 with no traceback. Output that is
JSON is strict JSON (no NaN or Infinity: ``null``). ``INDOORNAV_DEBUG=1`` shows tracebacks.

Sub-commands are registered by the functions in :data:`REGISTRARS` (each gets the
sub-parsers object and adds its own, with ``set_defaults(func=...)``); a new command adds
its function there.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable

AREA_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


class UsageError(ValueError):
    """A bad argument: the message names the argument and the fix (exit status 2)."""


# ----------------------------------------------------------------------------------------
# Argument types (argparse turns their errors into "argument --x: ..." and exit 2)
# ----------------------------------------------------------------------------------------


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number; give one such as 1.57") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number; give one such as 1.57")
    return v


def nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text} is negative; use 0 or more")
    return v


def positive_int(text: str) -> int:
    v = nonneg_int(text)
    if v == 0:
        raise argparse.ArgumentTypeError("0 is not allowed; use 1 or more")
    return v


def area_name(text: str) -> str:
    if not AREA_NAME.match(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not an area name (letters, digits, _ . -), e.g. Area_1")
    return text


# ----------------------------------------------------------------------------------------
# Shared helpers
# ----------------------------------------------------------------------------------------


def strict_json(obj: Any) -> Any:
    """``obj`` with NaN / infinities as None and numpy scalars / tuples as plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, (str, bool)) or obj is None:
        return obj
    if isinstance(obj, int):
        return int(obj)
    try:
        f = float(obj)
    except (TypeError, ValueError):
        return str(obj)
    if hasattr(obj, "dtype") and getattr(obj.dtype, "kind", "") in "iub":
        return int(obj)
    return f if math.isfinite(f) else None


def print_json(obj: Any) -> None:
    print(json.dumps(strict_json(obj), indent=2, allow_nan=False))


def writable_prefix(out: str, arg: str = "--out") -> Path:
    """Check that files ``OUT.<ext>`` can be written; create the folder. UsageError otherwise."""
    p = Path(out)
    if out.endswith(("/", os.sep)) or p.is_dir():
        raise UsageError(f"{arg} {out}: is a folder; give a file prefix such as {p / 'path'} (writes path.parquet, path.png)")
    parent = p.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".indoornav-write-test-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"{arg} {out}: cannot write in {parent} ({e.strerror or e}); pass {arg} in a writable folder") from None
    return p


def check_point(spec: str, arg: str) -> None:
    """'x,y' with finite numbers (room names pass; the planner checks them against the map)."""
    parts = [s.strip() for s in spec.split(",")]
    if len(parts) != 2:
        return
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        return
    if not all(math.isfinite(v) for v in vals):
        raise UsageError(f"{arg} {spec!r}: coordinates must be finite numbers, e.g. {arg}=3.2,4.0")


def default_config_path() -> Path | None:
    """``config/config.yaml`` of the current folder when present (the workflow's defaults)."""
    p = Path("config/config.yaml")
    return p if p.is_file() else None


def load_cli_config(path: str | None, arg: str = "--config", defaults: Path | None = None) -> dict:
    """The validated config: ``defaults`` with ``path`` merged on top, as the workflow merges them."""
    from .config import ConfigError, load_config_files

    if path is not None and not Path(path).is_file():
        raise UsageError(f"{arg} {path}: no such file; pass the path of a YAML config (see config/README.md)")
    try:
        return load_config_files([path] if path else [], defaults=defaults)
    except ConfigError as e:
        raise UsageError(f"{arg}: {e}") from None


# ----------------------------------------------------------------------------------------
# indoornav plan
# ----------------------------------------------------------------------------------------


def cmd_plan(args: argparse.Namespace) -> int:
    from .trajectories import plan_single

    cfg = load_cli_config(args.config, defaults=default_config_path())
    plan_dir = Path(args.results) / "floorplans" / args.area
    if not (plan_dir / "floorplan.yaml").is_file():
        raise UsageError(f"--area {args.area}: {plan_dir}/floorplan.yaml missing; run the floorplans stage for "
                         f"{args.area} first (e.g. indoornav run {plan_dir}/floorplan.yaml) or pass --results")
    check_point(args.start, "--start")
    check_point(args.goal, "--goal")
    out = writable_prefix(args.out or str(Path(args.results) / "single" / args.area / "path"))
    info = plan_single(plan_dir, args.start, args.goal, out, pixels=args.pixels,
                       seed=int(args.seed if args.seed is not None else cfg["seed"]), area=args.area,
                       trajectories=cfg["trajectories"], robot=cfg["robot"], actions=cfg["actions"],
                       start_yaw=args.yaw)
    print_json(info)
    return 0 if info["status"] == "ok" else 1


def add_plan(sub) -> None:
    p = sub.add_parser(
        "plan",
        help="plan one expert path on an area's floor plan (single-path mode)",
        description="Plan one path with OMPL, roll the expert out and write the steps (parquet) and a PNG "
        "of the floor plan with the path (start blue, goal green); print a JSON summary (exit 0: planned, "
        "1: no path found, 2: bad arguments or config). Points are 'x,y' in metres, 'row,col' "
        "with --pixels, or a room name (office_3). Negative values: write --start=-4.1,10.2.",
    )
    p.add_argument("--area", required=True, type=area_name, help="area name, e.g. Area_1")
    p.add_argument("--start", required=True, help="x,y (m), row,col with --pixels, or a room name")
    p.add_argument("--goal", required=True, help="x,y (m), row,col with --pixels, or a room name")
    p.add_argument("--pixels", action="store_true", help="--start/--goal are row,col pixels")
    p.add_argument("--results", default="results", help="results root (floor plan from results/floorplans/AREA)")
    p.add_argument("--out", default=None, help="output prefix (default RESULTS/single/AREA/path)")
    p.add_argument("--config", default=None, help="config file for the robot/actions/trajectories keys, merged on "
                   "top of config/config.yaml when present (as the workflow does); validated like the workflow's")
    p.add_argument("--seed", type=nonneg_int, default=None, help="seed (default: the config's seed)")
    p.add_argument("--yaw", type=finite_float, default=None, help="initial yaw in radians (default: seeded random)")
    p.set_defaults(func=cmd_plan)


# ----------------------------------------------------------------------------------------
# Registration and entry point
# ----------------------------------------------------------------------------------------


def _workflow_commands(sub) -> None:
    from .cli_workflow import add_subcommands

    add_subcommands(sub)


# Each adds its sub-commands to the sub-parsers object (order = order in --help).
def _serve_command(sub) -> None:
    from .web.cli import add_serve

    add_serve(sub)


def _export_command(sub) -> None:
    from .exports import add_export

    add_export(sub)


REGISTRARS: list[Callable[[Any], None]] = [add_plan, _workflow_commands, _serve_command, _export_command]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="indoornav", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in REGISTRARS:
        register(sub)
    return ap


def is_user_error(e: BaseException) -> bool:
    """indoornav's own errors (bad input, named in the message) and file-system errors."""
    return isinstance(e, (UsageError, OSError)) or (
        isinstance(e, ValueError) and type(e).__module__.startswith("indoornav")
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = f"indoornav {args.command}"
    debug = os.environ.get("INDOORNAV_DEBUG", "") not in ("", "0")
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if debug:
            raise
        if is_user_error(e):
            msg = str(e) if not isinstance(e, OSError) or not e.filename else f"{e.filename}: {e.strerror or e}"
            print(f"{prog}: {msg}", file=sys.stderr)
            return 2
        print(f"{prog}: internal error ({type(e).__name__}: {e}); rerun with INDOORNAV_DEBUG=1 for the traceback "
              "and report it", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
