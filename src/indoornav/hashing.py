"""Content hashes of a results tree, to compare runs across machines (``indoornav hash``).

Files that hold wall-clock measurements by design are left out (``*.timings.parquet``,
benchmark TSVs, logs); everything else the workflow writes is byte-identical for the same
config and seed.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from .artifacts import sha256_file

NON_DETERMINISTIC = (".timings.parquet", ".log", ".tsv")
SKIP_DIRS = {".snakemake", "__pycache__"}


def hash_tree(root: str | os.PathLike, include_all: bool = False) -> list[tuple[str, str]]:
    """(relative path, sha256) of every file under ``root``, sorted by path."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"{root}: no such results folder (run the workflow first)")
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS)
        for name in sorted(filenames):
            if name.startswith(".") or (not include_all and name.endswith(NON_DETERMINISTIC)):
                continue
            p = Path(dirpath) / name
            out.append((p.relative_to(root).as_posix(), sha256_file(p)))
    return sorted(out)


def tree_digest(entries: list[tuple[str, str]]) -> str:
    h = hashlib.sha256()
    for rel, digest in entries:
        h.update(f"{digest}  {rel}\n".encode())
    return h.hexdigest()


def format_hashes(entries: list[tuple[str, str]]) -> str:
    lines = [f"{d}  {rel}" for rel, d in entries]
    lines.append(f"{tree_digest(entries)}  (all {len(entries)} files)")
    return "\n".join(lines) + "\n"
