# indoornav: floor plans, expert trajectories, renders, policies and their evaluation
# from indoor 3D scans. See README.md; every config key is documented in config/README.md.


configfile: "config/config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/scenes.smk"
include: "workflow/rules/floorplans.smk"


rule all:
    input:
        all_targets(),
    default_target: True
