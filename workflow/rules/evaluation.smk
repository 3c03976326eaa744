# Closed-loop evaluation on the held-out areas (learning.test_areas): the BC policy, the DAgger
# policy when enabled, and the baselines (expert, random, forward-only, goal follower) on the
# same seeded episodes per area.


rule evaluate:
    """Every policy on the same episodes of each test area; PointNav metrics, summary, figure."""
    input:
        unpack(eval_checkpoints),
        maps=area_map_files(test_areas() + eval_train_floors()),
    output:
        summary="results/eval/{dataset}/{model}/summary.json",
        tables=expand(
            "results/eval/{{dataset}}/{{model}}/{area}.parquet",
            area=test_areas() + eval_train_floors(),
        ),
        figures=report(
            expand(
                "results/eval/{{dataset}}/{{model}}/{area}.png",
                area=test_areas() + eval_train_floors(),
            ),
            caption="../report/episodes.rst",
            category="Evaluation",
            labels={"dataset": "{dataset}", "model": "{model}"},
        ),
    log:
        "logs/evaluate/{dataset}/{model}.log",
    benchmark:
        "benchmarks/evaluate/{dataset}/{model}.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=120,
        gpu=uses_gpu(),
    params:
        areas=test_areas(),
        train_floors=eval_train_floors(),
        config=lambda wc: sim_config(wc, "evaluation", "learning"),
        policies=lambda wc: list(eval_checkpoints(wc)),
    script:
        "../scripts/evaluate.py"


EXTRA_TARGETS.append(
    lambda: [
        f
        for ds in config.get("default_datasets", DATASETS)
        for m in config.get("default_models", MODELS)
        for f in eval_outputs(ds, m)
    ]
)


rule eval_table:
    """The evaluation summary as a table (one row per policy and test area) for the report."""
    input:
        "results/eval/{dataset}/{model}/summary.json",
    output:
        report(
            "results/eval/{dataset}/{model}/summary.csv",
            caption="../report/table.rst",
            category="Evaluation",
            labels={"dataset": "{dataset}", "model": "{model}", "table": "metrics"},
        ),
    log:
        "logs/evaluate/{dataset}/{model}.table.log",
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    script:
        "../scripts/eval_table.py"


EXTRA_TARGETS.append(
    lambda: [
        f"results/eval/{ds}/{m}/summary.csv"
        for ds in config.get("default_datasets", DATASETS)
        for m in config.get("default_models", MODELS)
    ]
)
