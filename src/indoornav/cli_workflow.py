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
    """The snakemake command line. Targets come first: ``--configfile`` takes several values,
    so targets after it would be read as more config files."""
    cmd = [snakemake_exe(), *[str(t) for t in targets], "-s", str(snakefile()), "--directory", str(Path.cwd())]
    cmd += ["--profile", str(profile or REPO / "workflow" / "profiles" / "default"), "--cores", str(cores)]
    if configfile:
        cmd += [f"--configfile={Path(configfile).resolve()}"]
    if dry_run:
        cmd.append("-n")
    return cmd + list(extra)


def check_config(configfile: str | None) -> dict:
    """The workflow's config (the repository's config/config.yaml, ``configfile`` merged on top),
    validated before snakemake starts: a bad key is one line naming it (exit 2), not a traceback."""
    from .cli import load_cli_config

    return load_cli_config(configfile, "--configfile", defaults=REPO / "config" / "config.yaml")


def cmd_run(args: argparse.Namespace) -> int:
    from .cli import UsageError

    if args.profile and not Path(args.profile).is_dir():
        raise UsageError(f"--profile {args.profile}: no such folder (a Snakemake profile folder holding config.yaml)")
    check_config(args.configfile)
    cmd = snakemake_cmd(args.targets, args.cores, args.configfile, args.dry_run, args.profile, args.snakemake_args)
    print("+", " ".join(cmd), file=sys.stderr)
    return subprocess.call(cmd)


def cmd_show(args: argparse.Namespace) -> int:
    from .cli import UsageError

    preview = Path(args.results) / "floorplans" / args.area / "preview.png"
    if not preview.is_file():
        if Path(args.results).resolve() != (Path.cwd() / "results").resolve():
            raise UsageError(f"--results {args.results}: {preview} missing; previews are built only under ./results "
                             "(run indoornav show in the workflow's folder, without --results)")
        cfg = check_config(args.configfile)
        if args.area not in cfg["areas"]:
            raise UsageError(f"area {args.area!r} is not in the config's areas {cfg['areas']}; pass --configfile "
                             "with a config whose 'areas' lists it")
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
    from .cli import UsageError
    from .hashing import format_hashes, hash_tree
    from .artifacts import sha256_file

    target = Path(args.results)
    if target.is_file():
        sys.stdout.write(f"{sha256_file(target)}  {target.name}\n")
        return 0
    if not target.is_dir():
        raise UsageError(f"{target}: no such file or folder; pass a results folder (default results/) or a file")
    entries = hash_tree(target, include_all=args.all)
    if not entries:
        raise UsageError(f"{target}: no files to hash under this folder; run the workflow first or pass another folder")
    sys.stdout.write(format_hashes(entries))
    return 0


def add_subcommands(sub) -> None:
    from .cli import area_name, positive_int

    p = sub.add_parser("run", help="run the workflow (snakemake with the default profile)")
    p.add_argument("targets", nargs="*", help="files or rules to build (default: everything)")
    p.add_argument("--cores", type=positive_int, default=2)
    p.add_argument("--configfile", help="a config merged on top of config/config.yaml (before or after the targets)")
    p.add_argument("-n", "--dry-run", action="store_true", help="only show what would run")
    p.add_argument("--profile", help="a Snakemake profile folder (default workflow/profiles/default)")
    p.add_argument("--snakemake-args", nargs=argparse.REMAINDER, default=[], help="passed to snakemake as is")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("show", help="write (if needed) and print the floor-plan preview of an area")
    p.add_argument("area", type=area_name)
    p.add_argument("--results", default="results")
    p.add_argument("--cores", type=positive_int, default=2)
    p.add_argument("--configfile", help="a config merged on top of config/config.yaml (before or after the area)")
    p.add_argument("--open", action="store_true", help="open the picture with the desktop's viewer")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("hash", help="sha256 of every artifact under a results folder (or of one file)")
    p.add_argument("results", nargs="?", default="results", help="a results folder, or one file")
    p.add_argument("--all", action="store_true", help="include the files that hold wall-clock times")
    p.set_defaults(func=cmd_hash)
