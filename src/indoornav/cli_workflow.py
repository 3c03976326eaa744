"""The ``indoornav run`` / ``show`` / ``hash`` sub-commands: the workflow for users who don't know Snakemake.

``run`` calls the ``snakemake`` executable of this environment (a subprocess: the package
itself never imports snakemake) on the repository's Snakefile with the default profile, so
the progress printed is Snakemake's own.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def snakefile() -> Path:
    sf = REPO / "Snakefile"
    if not sf.is_file():
        raise SystemExit(f"indoornav: {sf} not found; `indoornav run` needs the repository checkout (pip install -e .)")
    return sf


def snakemake_exe() -> str:
    exe = Path(sys.executable).with_name("snakemake")
    if exe.exists():
        return str(exe)
    found = shutil.which("snakemake")
    if not found:
        raise SystemExit("indoornav: the snakemake executable is not installed in this environment (make setup)")
    return found


def snakemake_cmd(targets, cores: int = 2, configfile: str | None = None, dry_run: bool = False,
                  profile: str | None = None, extra=()) -> list[str]:
    cmd = [snakemake_exe(), "-s", str(snakefile()), "--directory", str(Path.cwd())]
    cmd += ["--profile", str(profile or REPO / "workflow" / "profiles" / "default"), "--cores", str(cores)]
    if configfile:
        cmd += ["--configfile", str(Path(configfile).resolve())]
    if dry_run:
        cmd.append("-n")
    return cmd + list(extra) + list(targets)


def cmd_run(args: argparse.Namespace) -> int:
    cmd = snakemake_cmd(args.targets, args.cores, args.configfile, args.dry_run, args.profile, args.snakemake_args)
    print("+", " ".join(cmd), file=sys.stderr)
    return subprocess.call(cmd)


def cmd_show(args: argparse.Namespace) -> int:
    preview = Path(args.results) / "floorplans" / args.area / "preview.png"
    if not preview.is_file():
        rc = subprocess.call(snakemake_cmd([str(preview)], args.cores, args.configfile))
        if rc != 0:
            return rc
    print(preview)
    if args.open:
        opener = shutil.which("xdg-open") or shutil.which("open")
        if opener is None:
            print("indoornav: no image viewer (xdg-open) found; open the file above yourself", file=sys.stderr)
            return 0
        subprocess.Popen([opener, str(preview)])
    return 0


def cmd_hash(args: argparse.Namespace) -> int:
    from .hashing import format_hashes, hash_tree

    sys.stdout.write(format_hashes(hash_tree(args.results, include_all=args.all)))
    return 0


def add_subcommands(sub) -> None:
    p = sub.add_parser("run", help="run the workflow (snakemake with the default profile)")
    p.add_argument("targets", nargs="*", help="files or rules to build (default: everything)")
    p.add_argument("--cores", type=int, default=2)
    p.add_argument("--configfile", help="a config merged on top of config/config.yaml")
    p.add_argument("-n", "--dry-run", action="store_true", help="only show what would run")
    p.add_argument("--profile", help="a Snakemake profile folder (default workflow/profiles/default)")
    p.add_argument("--snakemake-args", nargs=argparse.REMAINDER, default=[], help="passed to snakemake as is")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("show", help="write (if needed) and print the floor-plan preview of an area")
    p.add_argument("area")
    p.add_argument("--results", default="results")
    p.add_argument("--cores", type=int, default=2)
    p.add_argument("--configfile")
    p.add_argument("--open", action="store_true", help="open the picture with the desktop's viewer")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("hash", help="sha256 of every artifact under a results folder")
    p.add_argument("results", nargs="?", default="results")
    p.add_argument("--all", action="store_true", help="include the files that hold wall-clock times")
    p.set_defaults(func=cmd_hash)
