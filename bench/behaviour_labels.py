"""Behaviour labels of the expert trajectories against the synthetic generator's geometry.

    .venv/bin/python bench/behaviour_labels.py [RESULTS_DIR] [SEED]

For every synthetic area with trajectories under RESULTS_DIR (default ``results``), relabels
each step with :func:`indoornav.trajectories.ground_truth_behaviors` (true room rectangles,
true door lines) and prints the share of steps whose stored label agrees, and the most common
confusions (truth -> stored). SEED is the config's seed (default 42).
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from indoornav.scenes.synthetic import generate_area
from indoornav.trajectories import ground_truth_behaviors


def main(results: Path, seed: int) -> None:
    for d in sorted((results / "trajectories").iterdir()):
        shards = sorted(p for p in d.glob("shard_*.parquet") if p.name.count(".") == 1)
        if not shards:
            continue
        area = generate_area(d.name, seed)
        n = ok = 0
        conf: Counter = Counter()
        for f in shards:
            df = pd.read_parquet(f)
            for _, g in df.groupby("path_id", sort=True):
                p = g[["x", "y", "yaw"]].to_numpy()
                truth = ground_truth_behaviors(area, p, g["action"].to_numpy().astype(np.int64))
                for t, s in zip(truth, g["behavior"]):
                    n += 1
                    ok += t == s
                    if t != s:
                        conf[(t, s)] += 1
        print(f"{d.name}: {ok / max(n, 1):.4f} of {n} steps agree; confusions {conf.most_common(4)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results"), int(sys.argv[2]) if len(sys.argv) > 2 else 42)
