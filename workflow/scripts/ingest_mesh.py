from indoornav.logs import setup_logging
from indoornav.scenes.meshes import convert_area_meshes

log = setup_logging(snakemake.log[0])
info = convert_area_meshes(
    list(snakemake.input.obj),
    snakemake.output.ply,
    snakemake.output.labels,
    rooms_csv=snakemake.input.rooms,
    points=snakemake.input.points,
)
log.info("%s", info)
