from indoornav.logs import setup_logging
from indoornav.report import summary_table

log = setup_logging(snakemake.log[0])
log.info("\n%s", summary_table(snakemake.input[0], snakemake.output[0]))
