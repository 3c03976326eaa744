from pathlib import Path

from indoornav.floorplan import make_floorplan
from indoornav.logs import setup_logging

setup_logging(snakemake.log[0])
make_floorplan(
    snakemake.input.points,
    snakemake.input.rooms,
    Path(snakemake.output.yaml).parent,
    snakemake.params.floorplan,
    snakemake.params.robot_height,
    preview=snakemake.output.preview,
)
