from indoornav.logs import setup_logging
from indoornav.scenes.synthetic import check_floorplan

log = setup_logging(snakemake.log[0])
log.info("%s", check_floorplan(snakemake.input.yaml, snakemake.input.truth, snakemake.output[0]))
