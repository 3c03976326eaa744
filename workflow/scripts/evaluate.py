"""Adapter for the evaluate rule."""

from pathlib import Path

from indoornav.evaluation import area_inputs, evaluate_stage, single_thread_default
from indoornav.logs import setup_logging

log = setup_logging(snakemake.log[0])
checkpoints = {name: getattr(snakemake.input, name) for name in snakemake.params.policies}
cfg = single_thread_default(snakemake.params.config, snakemake.threads)
out_dir = Path(snakemake.output.summary).parent
summary = evaluate_stage(checkpoints, area_inputs(snakemake.params.areas), out_dir, cfg, snakemake.wildcards.dataset,
                         train_areas=area_inputs(snakemake.params.train_floors))
for split in ("test", "train"):
    for pol, s in summary.get(split, {}).items():
        log.info("%s %s: success %.3f SPL %.3f SoftSPL %.3f", split, pol, s["success"], s["spl"], s["soft_spl"])
