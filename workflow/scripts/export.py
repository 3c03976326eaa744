"""Snakemake adapter for the rules `export_png`, `export_lerobot` and `export_habitat`."""

import logging
from pathlib import Path

from indoornav.exports import export_habitat, export_lerobot, export_pngs
from indoornav.logs import setup_logging

setup_logging(snakemake.log[0])
log = logging.getLogger("indoornav.exports")
frames = [f for f in snakemake.input if str(f).endswith("frames.parquet")]
if snakemake.rule == "export_png":
    out = export_pngs(frames, snakemake.output[0], compression=int(snakemake.params.compression))
elif snakemake.rule == "export_lerobot":
    out = export_lerobot(frames, snakemake.output[0])
else:
    out = export_habitat(snakemake.input.paths, snakemake.input.mesh, snakemake.input.labels,
                         Path(snakemake.input.floorplan).parent, snakemake.output.episodes, snakemake.output.glb,
                         snakemake.wildcards.area)
log.info("%s: %s", snakemake.rule, out)
