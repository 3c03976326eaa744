# Imitation learning: behaviour cloning on the renders of the training areas, then optionally
# DAgger (learning.dagger.enabled) rolled out in the training areas. The test areas
# (learning.test_areas) never reach these rules.


rule train:
    """Behaviour cloning (class-balanced, seeded, resumable from last.pt in the model dir)."""
    input:
        frames=train_frames,
        dense=train_dense,
        maps=area_map_files(train_areas()),
        graphs=train_room_graphs,
    output:
        checkpoint="results/models/{dataset}/{model}/checkpoint.pt",
        metrics="results/models/{dataset}/{model}/metrics.csv",
        curve=report(
            "results/models/{dataset}/{model}/curve.png",
            caption="../report/curve.rst",
            category="Training",
            labels={"dataset": "{dataset}", "model": "{model}", "variant": "bc"},
        ),
    log:
        "logs/train/{dataset}/{model}.log",
    benchmark:
        "benchmarks/train/{dataset}/{model}.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=6000,
        runtime=120,
        gpu=uses_gpu(),
    params:
        model=lambda wc: config["models"][wc.model],
        seed=config["seed"],
        areas=train_areas(),
        camera=lambda wc: config["datasets"][wc.dataset],
        reads=learn_params,
    script:
        "../scripts/train.py"


rule dagger:
    """DAgger rounds from the BC checkpoint: roll out, label with the expert, render, fine-tune."""
    input:
        frames=train_frames,
        dense=train_dense,
        checkpoint="results/models/{dataset}/{model}/checkpoint.pt",
        maps=area_map_files(train_areas()),
    output:
        checkpoint="results/models/{dataset}/{model}_dagger/checkpoint.pt",
        metrics="results/models/{dataset}/{model}_dagger/metrics.csv",
        curve=report(
            "results/models/{dataset}/{model}_dagger/curve.png",
            caption="../report/curve.rst",
            category="Training",
            labels={"dataset": "{dataset}", "model": "{model}", "variant": "dagger"},
        ),
    log:
        "logs/train/{dataset}/{model}_dagger.log",
    benchmark:
        "benchmarks/train/{dataset}/{model}_dagger.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=6000,
        runtime=180,
        gpu=uses_gpu(),
    params:
        areas=train_areas(),
        config=lambda wc: sim_config(wc, "learning"),
    script:
        "../scripts/train.py"
