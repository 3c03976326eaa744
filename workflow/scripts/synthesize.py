from indoornav.logs import setup_logging
from indoornav.scenes.synthetic import synthesize

setup_logging(snakemake.log[0])
p = snakemake.params
synthesize(snakemake.wildcards.area, p.seed, p.synthetic, p.s3dis_root, p.mesh_root)
