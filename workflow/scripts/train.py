"""Adapter for the train and dagger rules (the rule name decides which)."""

from indoornav.logs import setup_logging

log = setup_logging(snakemake.log[0])
ds, model = snakemake.wildcards.dataset, snakemake.wildcards.model

if snakemake.rule == "dagger":
    from indoornav.evaluation import dagger_stage

    areas = {
        a: {
            "floorplan": f"results/floorplans/{a}",
            "mesh": f"results/scenes/{a}/mesh.ply",
            "labels": f"results/scenes/{a}/mesh_labels.parquet",
        }
        for a in snakemake.params.areas
    }
    cfg = dict(snakemake.params.config)
    cfg["learning"] = dict(cfg.get("learning") or {}, num_threads=(cfg.get("learning") or {}).get("num_threads") or 1)
    ck = dagger_stage(list(snakemake.input.frames), snakemake.input.checkpoint, snakemake.output.checkpoint, areas, cfg, ds, model)
else:
    from indoornav.learning import train_stage

    learning = dict(snakemake.params.learning or {})
    # one torch thread: measured 3x faster than two on the 2-core machine (bench/train.py)
    learning["num_threads"] = learning.get("num_threads") or 1
    ck = train_stage(list(snakemake.input.frames), snakemake.output.checkpoint, snakemake.params.model, learning,
                     snakemake.params.seed, dataset=ds, model_name=model)
log.info("final metrics: %s", ck["metrics"][-1] if ck["metrics"] else None)
