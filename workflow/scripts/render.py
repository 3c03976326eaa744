"""Snakemake adapter for the rules `render` (one shard), `render_summary` and `render_strip`."""

import logging
from pathlib import Path

from indoornav.logs import setup_logging
from indoornav.rendering import DatasetSpec, render_shard, save_frame_strip, summarize_renders

setup_logging(snakemake.log[0])
log = logging.getLogger("indoornav.renders")
if snakemake.rule == "render_summary":
    summarize_renders(snakemake.input.frames, snakemake.output[0], dataset=snakemake.wildcards.dataset)
elif snakemake.rule == "render_strip":
    shard_dir = Path(snakemake.input.frames).parent
    save_frame_strip(shard_dir, snakemake.output.path, n=int(snakemake.params.n), which="path")
    save_frame_strip(shard_dir, snakemake.output.turn, n=int(snakemake.params.n), which="turn")
else:
    render_shard(
        snakemake.input.steps,
        snakemake.input.mesh,
        snakemake.input.labels,
        Path(snakemake.input.floorplan).parent,
        Path(snakemake.output.frames).parent,
        DatasetSpec.from_config(snakemake.wildcards.dataset, dict(snakemake.params.dataset or {})),
        camera_height=float(snakemake.params.camera_height),
        nthreads=int(snakemake.threads),
        area=snakemake.wildcards.area,
        shard=snakemake.wildcards.shard,
        log=log,
    )
