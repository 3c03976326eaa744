"""Adapter for the train and dagger rules (the rule name decides which)."""

from indoornav.evaluation import single_thread_default
from indoornav.logs import setup_logging

log = setup_logging(snakemake.log[0])
ds, model = snakemake.wildcards.dataset, snakemake.wildcards.model

if snakemake.rule == "dagger":
    from indoornav.evaluation import area_inputs, dagger_stage

    cfg = single_thread_default(snakemake.params.config)
    ck = dagger_stage(
        list(snakemake.input.frames), snakemake.input.checkpoint, snakemake.output.checkpoint,
        area_inputs(snakemake.params.areas), cfg, ds, model,
    )
else:
    from indoornav.learning import train_stage

    learning = single_thread_default({"learning": snakemake.params.learning})["learning"]
    ck = train_stage(list(snakemake.input.frames), snakemake.output.checkpoint, snakemake.params.model, learning,
                     snakemake.params.seed, dataset=ds, model_name=model)
log.info("final metrics: %s", ck["metrics"][-1] if ck["metrics"] else None)
