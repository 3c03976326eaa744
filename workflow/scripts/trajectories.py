"""Snakemake adapter for the rules `trajectories` (one shard) and `trajectories_preview`."""

from pathlib import Path

from indoornav.logs import setup_logging
from indoornav.trajectories import generate_shard, write_preview

setup_logging(snakemake.log[0])
if snakemake.rule == "trajectories_preview":
    write_preview(
        Path(snakemake.input.yaml).parent,
        snakemake.input.dense,
        snakemake.output[0],
        int(snakemake.params.n_paths),
    )
else:
    generate_shard(
        Path(snakemake.input.yaml).parent,
        snakemake.output.steps,
        snakemake.wildcards.area,
        snakemake.wildcards.shard,
        int(snakemake.params.seed),
        trajectories=dict(snakemake.params.trajectories),
        robot=dict(snakemake.params.robot),
        actions=dict(snakemake.params.actions),
    )
