"""Adapter for the train and dagger rules (the rule name decides which)."""

from indoornav.evaluation import area_inputs, single_thread_default
from indoornav.logs import setup_logging
from indoornav.nav.training import plan_inputs

log = setup_logging(snakemake.log[0])
ds, model = snakemake.wildcards.dataset, snakemake.wildcards.model
frames, dense = list(snakemake.input.frames), list(snakemake.input.dense)

if snakemake.rule == "dagger":
    from indoornav.nav.training import dagger_stage

    cfg = single_thread_default(snakemake.params.config)
    areas = snakemake.params.areas
    ck = dagger_stage(frames, plan_inputs(areas, dense), snakemake.input.checkpoint, snakemake.output.checkpoint,
                      area_inputs(areas), cfg, ds, model)
else:
    from indoornav.nav.mapping import camera_from_dataset
    from indoornav.nav.training import train_stage

    p = snakemake.params
    cfg = single_thread_default(p.reads)
    ck = train_stage(frames, plan_inputs(p.areas, dense), snakemake.output.checkpoint, p.model, cfg["learning"], cfg,
                     camera_from_dataset(p.camera, cfg["robot"]), p.seed, dataset=ds, model_name=model)
log.info("final metrics: %s", ck["metrics"][-1] if ck["metrics"] else None)
