# Imitation learning: behaviour cloning on the renders of the training areas, then optionally
# DAgger (learning.dagger.enabled) rolled out in the training areas. The test areas
# (learning.test_areas) never reach these rules.


def learning_cfg():
    return config.get("learning", {}) or {}


def train_areas():
    return list(learning_cfg().get("train_areas", ["Area_1", "Area_2"]))


def dagger_enabled():
    return bool((learning_cfg().get("dagger") or {}).get("enabled", False))


def train_frames(wildcards):
    return [
        f"results/renders/{wildcards.dataset}/{a}/{s}/frames.parquet"
        for a in train_areas()
        for s in SHARDS
    ]


def area_map_files(areas):
    out = []
    for a in areas:
        out += [
            f"results/floorplans/{a}/floorplan.yaml",
            f"results/floorplans/{a}/floorplan.png",
            f"results/floorplans/{a}/rooms.png",
            f"results/floorplans/{a}/doors.png",
            f"results/scenes/{a}/mesh.ply",
            f"results/scenes/{a}/mesh_labels.parquet",
        ]
    return out


def uses_gpu():
    return 1 if str(learning_cfg().get("device", "auto")).startswith("cuda") else 0


rule train:
    """Behaviour cloning (class-balanced, seeded, resumable from last.pt in the model dir)."""
    input:
        frames=train_frames,
    output:
        checkpoint="results/models/{dataset}/{model}/checkpoint.pt",
        metrics="results/models/{dataset}/{model}/metrics.csv",
        curve=report(
            "results/models/{dataset}/{model}/curve.png",
            category="Training",
            labels={"dataset": "{dataset}", "model": "{model}", "variant": "bc"},
        ),
    log:
        "logs/train/{dataset}/{model}.log",
    benchmark:
        "benchmarks/train/{dataset}/{model}.tsv"
    threads: 1
    resources:
        mem_mb=6000,
        runtime=120,
        gpu=uses_gpu(),
    params:
        model=lambda wc: config["models"][wc.model],
        learning=learning_cfg(),
        seed=config["seed"],
    script:
        "../scripts/train.py"


rule dagger:
    """DAgger rounds from the BC checkpoint: roll out, label with the expert, render, fine-tune."""
    input:
        frames=train_frames,
        checkpoint="results/models/{dataset}/{model}/checkpoint.pt",
        maps=area_map_files(train_areas()),
    output:
        checkpoint="results/models/{dataset}/{model}_dagger/checkpoint.pt",
        metrics="results/models/{dataset}/{model}_dagger/metrics.csv",
        curve=report(
            "results/models/{dataset}/{model}_dagger/curve.png",
            category="Training",
            labels={"dataset": "{dataset}", "model": "{model}", "variant": "dagger"},
        ),
    log:
        "logs/train/{dataset}/{model}_dagger.log",
    benchmark:
        "benchmarks/train/{dataset}/{model}_dagger.tsv"
    threads: 2
    resources:
        mem_mb=6000,
        runtime=180,
        gpu=uses_gpu(),
    params:
        areas=train_areas(),
        config=config,
    script:
        "../scripts/train.py"
