from indoornav.logs import setup_logging
from indoornav.scenes.s3dis import ingest_area

log = setup_logging(snakemake.log[0])
out = snakemake.output
info = ingest_area(
    snakemake.params.area_dir,
    out.points,
    out.rooms,
    unknown_classes=snakemake.params.unknown_classes,
    strict=snakemake.params.strict,
    progress=lambda room, n: log.info("%s: %d points", room, n),
)
log.info("done: %s", info)
