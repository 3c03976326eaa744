"""Adapter for the evaluate rule."""

from pathlib import Path

from indoornav.evaluation import evaluate_stage
from indoornav.logs import setup_logging

log = setup_logging(snakemake.log[0])
checkpoints = {name: getattr(snakemake.input, name) for name in snakemake.params.policies}
areas = {
    a: {
        "floorplan": f"results/floorplans/{a}",
        "mesh": f"results/scenes/{a}/mesh.ply",
        "labels": f"results/scenes/{a}/mesh_labels.parquet",
    }
    for a in snakemake.params.areas
}
cfg = dict(snakemake.params.config)
cfg["learning"] = dict(cfg.get("learning") or {}, num_threads=(cfg.get("learning") or {}).get("num_threads") or 1)
summary = evaluate_stage(checkpoints, areas, Path(snakemake.output.summary).parent, cfg, snakemake.wildcards.dataset)
for pol, s in summary["all"].items():
    log.info("%s: success %.3f SPL %.3f SoftSPL %.3f", pol, s["success"], s["spl"], s["soft_spl"])
