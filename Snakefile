# indoornav: floor plans, expert trajectories, renders, policies and their evaluation
# from indoor 3D scans. See README.md; every config key is documented in config/README.md.


import os


# The defaults; a --configfile given on the command line is merged on top of it.
configfile: os.path.join(workflow.basedir, "config", "config.yaml")


include: "workflow/rules/common.smk"
include: "workflow/rules/scenes.smk"
include: "workflow/rules/floorplans.smk"
include: "workflow/rules/trajectories.smk"
include: "workflow/rules/renders.smk"
include: "workflow/rules/learning.smk"
include: "workflow/rules/evaluation.smk"
include: "workflow/rules/exports.smk"


# Jobs of seconds run on the submitting host, not as cluster jobs.
localrules:
    all,
    floorplan_check,
    floorplan_preview,
    trajectories_preview,
    render_strip,
    render_summary,


rule all:
    default_target: True
    input:
        all_targets(),
