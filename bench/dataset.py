"""Load speed of the rendered dataset: frames per second that a torch DataLoader delivers from
``indoornav.data.RenderedFrames`` (batch 64), shuffled and in order, with 0 and 2 workers,
from a cold chunk cache, beside ``load_frames`` (everything into memory, as training does) and
the PNG files that the earlier layout read.

    .venv/bin/python bench/dataset.py results/renders/rgbd64 [--modalities depth rgb]

Needs a rendered dataset (``snakemake results/renders/rgbd64/summary.json``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import torch  # noqa: E402

from indoornav.data import RenderedFrames, find_shards  # noqa: E402
from indoornav.learning import load_frames  # noqa: E402


def loader_fps(ds, workers: int, shuffle: bool, batch: int, max_frames: int) -> float:
    """One pass from a cold chunk cache (workers fork from this process, so it is emptied here)."""
    from indoornav.data.container import CHUNK_CACHE

    CHUNK_CACHE.clear()
    g = torch.Generator().manual_seed(0)
    dl = torch.utils.data.DataLoader(ds, batch_size=batch, shuffle=shuffle, num_workers=workers, generator=g)
    t, n = time.perf_counter(), 0
    for b in dl:
        n += len(b["action"])
        if n >= max_frames:
            break
    return n / (time.perf_counter() - t)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("renders", type=Path)
    ap.add_argument("--modalities", nargs="+", default=["depth", "rgb"])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--max-frames", type=int, default=20000)
    ap.add_argument("--png", action="store_true", help="also export one shard to PNG files and time load_frames on them")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    shards = find_shards(args.renders)
    ds = RenderedFrames(args.renders, modalities=args.modalities)
    print(f"{len(ds)} frames in {len(shards)} shards, modalities {args.modalities}; cpu cores {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.2f}")
    for shuffle in (False, True):
        for w in (0, 2):
            fps = loader_fps(ds, w, shuffle, args.batch, args.max_frames)
            print(f"DataLoader({'shuffled' if shuffle else 'in order'}, batch {args.batch}, workers {w}): {fps:8.0f} frames/s",
                  flush=True)
    t = time.perf_counter()
    data = load_frames(shards, args.modalities)
    print(f"load_frames (all into memory): {len(data) / (time.perf_counter() - t):8.0f} frames/s")
    if args.png:
        from indoornav.exports import export_pngs

        with tempfile.TemporaryDirectory() as d:
            export_pngs(shards[:1], Path(d) / "png")
            idx = sorted(Path(d, "png").rglob("frames.parquet"))
            t = time.perf_counter()
            data = load_frames(idx, args.modalities)
            print(f"load_frames from PNG files (one shard): {len(data) / (time.perf_counter() - t):8.0f} frames/s")
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
