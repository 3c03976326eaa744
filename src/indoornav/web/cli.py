"""The ``indoornav serve`` sub-command (registered by :mod:`indoornav.cli`)."""

from __future__ import annotations

import argparse
import json
from typing import Any


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number; give 0..65535 (0: any free port)") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{v} is not a port number; give 0..65535 (0: any free port)")
    return v


def plan_config(path: str | None) -> dict[str, Any]:
    """The config exactly as ``indoornav plan`` reads it (so both plan the same path)."""
    from .. import cli

    if hasattr(cli, "load_cli_config"):
        return cli.load_cli_config(path, defaults=cli.default_config_path())
    return cli._load_config(path)


def cli_json(info: dict[str, Any]) -> str:
    """The JSON that ``indoornav plan`` prints for ``info``."""
    from .. import cli

    if hasattr(cli, "strict_json"):
        return json.dumps(cli.strict_json(info), indent=2, allow_nan=False) + "\n"
    return json.dumps(info, indent=2, default=float) + "\n"


def cmd_serve(args: argparse.Namespace) -> int:
    """A ServeError (bad --results, --area, --dataset, a busy port) is a user error: the CLI
    prints its one line and exits 2."""
    from .app import serve

    cfg = plan_config(args.config)
    return serve(args.results, cfg, area=args.area, host=args.host, port=args.port, dataset=args.dataset,
                 config_path=args.config)


def add_serve(sub) -> None:
    p = sub.add_parser(
        "serve",
        help="a local web page over a run: click start and goal, see the expert's path and views",
        description="Serve the results of a run on a local web page: the areas with floor plans; on an area's "
        "plan click a start and a goal (or pick rooms) to plan with the same planner and settings as "
        "`indoornav plan`, see the path and statistics, the RGB / depth / semantic views along it (rendered "
        "with the dataset's camera) and download it. Writes only under RESULTS/single/. Binds 127.0.0.1.",
    )
    p.add_argument("--area", default=None, help="serve only this area (the page opens on it)")
    p.add_argument("--port", type=_port, default=8765, help="TCP port (default 8765; 0: any free port, printed)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--results", default="results", help="results root of the run (default results)")
    p.add_argument("--config", default=None, help="config file for the robot/actions/trajectories keys, read as "
                   "`indoornav plan` reads it (default config/config.yaml when present)")
    p.add_argument("--dataset", default=None, help="dataset variant whose camera renders the views "
                   "(default: the config's first default_datasets entry)")
    p.set_defaults(func=cmd_serve)
