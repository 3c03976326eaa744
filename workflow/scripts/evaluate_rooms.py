"""Adapter for the evaluate_rooms rule."""

from pathlib import Path

from indoornav.evaluation import area_inputs, single_thread_default
from indoornav.logs import setup_logging
from indoornav.nav.roomeval import evaluate_rooms_stage

log = setup_logging(snakemake.log[0])
checkpoints = {name: getattr(snakemake.input, name) for name in snakemake.params.models}
cfg = single_thread_default(snakemake.params.config, snakemake.threads)
out_dir = Path(snakemake.output.summary).parent
summary = evaluate_rooms_stage(checkpoints, area_inputs(snakemake.params.areas), out_dir, cfg,
                               snakemake.wildcards.dataset, train_areas=area_inputs(snakemake.params.train_floors))
for split in ("test", "train"):
    for pol, s in (summary.get(split) or {}).get("policies", {}).items():
        log.info("%s %s: room-goal success %.3f SPL %.3f", split, pol, s["success"], s["spl"])
