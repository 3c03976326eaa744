"""Tables for the Snakemake report."""

from __future__ import annotations

import json
from pathlib import Path

from .artifacts import write_text_atomic

METRICS = ("episodes", "success", "spl", "soft_spl", "final_geodesic", "final_euclidean", "collisions", "steps")


def summary_table(summary_json, out_csv) -> str:
    """``summary.json`` of an evaluation as CSV: one row per (area, policy), metrics as columns."""
    s = json.loads(Path(summary_json).read_text())
    rows = ["area,policy," + ",".join(METRICS)]
    blocks = [("all", s.get("all", {}))] + sorted((s.get("areas") or {}).items())
    for area, pols in blocks:
        for pol, m in sorted(pols.items()):
            vals = [m.get(k) for k in METRICS]
            rows.append(f"{area},{pol}," + ",".join("" if v is None else f"{v:.4g}" for v in vals))
    text = "\n".join(rows) + "\n"
    write_text_atomic(out_csv, text)
    return text
