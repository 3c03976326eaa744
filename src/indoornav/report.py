"""Tables for the Snakemake report."""

from __future__ import annotations

import json
from pathlib import Path

from .artifacts import write_text_atomic

METRICS = ("episodes", "success", "spl", "soft_spl", "final_geodesic", "final_euclidean", "collisions", "steps")


def summary_table(summary_json, out_csv) -> str:
    """``summary.json`` of an evaluation as CSV: one row per (block, policy), where a block is
    the unseen test areas together (``test``), the evaluated training floors (``train``) or one
    area; metrics as columns, then success and SPL per geodesic bin (CMP's 1-3, 3-6, 6-12, 12-30 m)."""
    s = json.loads(Path(summary_json).read_text())
    blocks = [(k, s[k]) for k in ("test", "train") if k in s] or [("all", s.get("all", {}))]
    blocks += sorted((s.get("areas") or {}).items())
    bins = []
    for _, pols in blocks:
        for m in pols.values():
            for b in (m.get("by_geodesic") or {}):
                if b not in bins:
                    bins.append(b)
    bins.sort(key=lambda b: float(b.split("-")[0]))  # 1-3, 3-6, 6-12, 12-30 (json sorts them as text)
    head = ["block", "split", "policy", *METRICS] + [f"{k}_{b}m" for b in bins for k in ("success", "spl")]
    rows = [",".join(head)]
    splits = s.get("splits") or {}
    for block, pols in blocks:
        split = block if block in ("test", "train", "all") else splits.get(block, "")
        for pol, m in sorted(pols.items()):
            vals = [m.get(k) for k in METRICS]
            bg = m.get("by_geodesic") or {}
            vals += [(bg.get(b) or {}).get(k) for b in bins for k in ("success", "spl")]
            rows.append(f"{block},{split},{pol}," + ",".join("" if v is None else f"{v:.4g}" for v in vals))
    text = "\n".join(rows) + "\n"
    write_text_atomic(out_csv, text)
    return text


def rooms_table(summary_json, out_csv) -> str:
    """``summary.json`` of the room-goal evaluation as CSV: one row per (block, policy) with
    success, SPL and SoftSPL, success and SPL per door count (1, 2, 3+), the share of route
    segments passed per kind, and the agreement of the planner's commands with the executed
    behaviours (empty for policies without the room-graph planner)."""
    s = json.loads(Path(summary_json).read_text())
    blocks = [(k, s[k]) for k in ("test", "train") if k in s]
    blocks += sorted((k, v) for k, v in (s.get("areas") or {}).items())
    kinds = ("exit", "enter", "hallway", "room")
    head = ["block", "split", "policy", "episodes", "success", "spl", "soft_spl", "collisions"]
    head += [f"{k}_{b}doors" for b in ("1", "2", "3+") for k in ("success", "spl")]
    head += ["segments_passed"] + [f"passed_{k}" for k in kinds] + ["command_agreement"]
    rows = [",".join(head)]
    for block, b in blocks:
        split = block if block in ("test", "train") else b.get("split", "")
        seg, conf = b.get("segments") or {}, b.get("confusion") or {}
        for pol, m in sorted((b.get("policies") or {}).items()):
            vals = [m.get("episodes"), m.get("success"), m.get("spl"), m.get("soft_spl"), m.get("collisions")]
            bd = m.get("by_doors") or {}
            vals += [(bd.get(d) or {}).get(k) for d in ("1", "2", "3+") for k in ("success", "spl")]
            sg = seg.get(pol) or {}
            vals += [sg.get("passed")] + [((sg.get("by_kind") or {}).get(k) or {}).get("passed") for k in kinds]
            vals += [(conf.get(pol) or {}).get("agreement")]
            rows.append(f"{block},{split},{pol}," + ",".join("" if v is None else f"{v:.4g}" for v in vals))
    text = "\n".join(rows) + "\n"
    write_text_atomic(out_csv, text)
    return text
