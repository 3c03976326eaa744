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
    threads: 1
    resources:
        mem_mb=4000,
        runtime=120,
        gpu=uses_gpu(),
    params:
        areas=test_areas(),
        train_floors=eval_train_floors(),
        config=lambda wc: {
            **sim_config(wc, "evaluation", "learning"),
            "evaluation": picked(config["evaluation"], drop=("rooms",)),
        },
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


rule evaluate_rooms:
    """Room-goal episodes ("go to conferenceRoom_2"): the point-goal policy given the room's
    point, the behaviour-conditioned policy under the room-graph planner, the expert; per door
    count, per route segment, and the planner's commands against the executed behaviours.
    """
    input:
        unpack(room_checkpoints),
        maps=area_map_files(test_areas() + eval_train_floors()),
        graphs=room_graph_files(test_areas() + eval_train_floors()),
    output:
        summary="results/eval/{dataset}/rooms/summary.json",
        tables=expand(
            "results/eval/{{dataset}}/rooms/{area}.parquet",
            area=test_areas() + eval_train_floors(),
        ),
        segments=expand(
            "results/eval/{{dataset}}/rooms/{area}.segments.parquet",
            area=test_areas() + eval_train_floors(),
        ),
        figures=report(
            expand(
                "results/eval/{{dataset}}/rooms/{area}.png",
                area=test_areas() + eval_train_floors(),
            ),
            caption="../report/rooms.rst",
            category="Evaluation",
            labels={"dataset": "{dataset}", "model": "rooms"},
        ),
    log:
        "logs/evaluate/{dataset}/rooms.log",
    benchmark:
        "benchmarks/evaluate/{dataset}/rooms.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=120,
        gpu=uses_gpu(),
    params:
        areas=test_areas(),
        train_floors=eval_train_floors(),
        config=lambda wc: {
            **sim_config(wc),
            "evaluation": picked(
                config["evaluation"],
                keep=(
                    "max_steps",
                    "collision_aware",
                    "no_turn_back",
                    "nthreads",
                    "figure_scale",
                    "rooms",
                ),
            ),
            "learning": picked(learning_cfg(), keep=("device", "num_threads")),
            "models": {m: config["models"][m] for m in room_models()},
        },
        models=room_models(),
    script:
        "../scripts/evaluate_rooms.py"


rule rooms_table:
    """The room-goal summary as tables (per policy and door count; per segment kind)."""
    input:
        "results/eval/{dataset}/rooms/summary.json",
    output:
        report(
            "results/eval/{dataset}/rooms/summary.csv",
            caption="../report/table.rst",
            category="Evaluation",
            labels={"dataset": "{dataset}", "model": "rooms", "table": "metrics"},
        ),
    log:
        "logs/evaluate/{dataset}/rooms.table.log",
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    script:
        "../scripts/rooms_table.py"


EXTRA_TARGETS.append(
    lambda: (
        [
            f"results/eval/{ds}/rooms/summary.csv"
            for ds in config.get("default_datasets", DATASETS)
        ]
        if rooms_enabled() and config.get("default_models")
        else []
    )
)
