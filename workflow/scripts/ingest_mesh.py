from indoornav.logs import setup_logging
from indoornav.scenes.stanford2d3ds import convert_area_mesh

setup_logging(snakemake.log[0])
convert_area_mesh(snakemake.input.obj, snakemake.output.ply, snakemake.output.labels, rooms_csv=snakemake.input.rooms)
