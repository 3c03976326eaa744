from indoornav.logs import setup_logging
from indoornav.report import rooms_table

log = setup_logging(snakemake.log[0])
log.info("\n%s", rooms_table(snakemake.input[0], snakemake.output[0]))
