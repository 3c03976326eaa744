from pathlib import Path

from indoornav.logs import setup_logging
from indoornav.scenes import sources

log = setup_logging(snakemake.log[0])
area = snakemake.wildcards.area
scene_dir = Path(snakemake.input[0]).parent if snakemake.rule != "import_scene" else Path(snakemake.output.points).parent
if snakemake.rule == "import_scene":
    info = sources.import_scene(
        snakemake.params.source, snakemake.params.root, scene_dir, area, snakemake.params.seed, snakemake.params.options
    )
    log.info("%s: %s", area, info)
elif snakemake.rule == "import_mesh":
    sources.export_mesh(scene_dir, snakemake.output.ply, snakemake.output.labels, area, snakemake.params.source)
else:
    sources.export_floorplan(scene_dir, Path(snakemake.output.yaml).parent, snakemake.output.preview,
                             snakemake.params.preview_scale)
