# Expert trajectories (paper sections 5.2 and 6): per area and shard, random start/goal pairs
# planned with OMPL on the inflated floor plan and rolled out with the discrete actions.


rule trajectories:
    """One shard: pairs drawn with derive_seed(seed, area, shard), planned, rolled out."""
    input:
        yaml="results/floorplans/{area}/floorplan.yaml",
        png="results/floorplans/{area}/floorplan.png",
        rooms="results/floorplans/{area}/rooms.png",
        doors="results/floorplans/{area}/doors.png",
    output:
        steps="results/trajectories/{area}/{shard}.parquet",
        paths="results/trajectories/{area}/{shard}.paths.parquet",
        dense="results/trajectories/{area}/{shard}.dense.parquet",
        # wall-clock planning times: the one non-deterministic file of this stage
        timings="results/trajectories/{area}/{shard}.timings.parquet",
    log:
        "logs/trajectories/{area}/{shard}.log",
    benchmark:
        "benchmarks/trajectories/{area}/{shard}.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=3000,
        runtime=30,
    params:
        # what the expert reads: not the preview's keys, not the robot's height or camera
        seed=config["seed"],
        trajectories=picked(config["trajectories"], drop=("preview_paths",)),
        robot=picked(config["robot"], keep=("radius",)),
        actions=config["actions"],
    script:
        "../scripts/trajectories.py"


rule trajectories_preview:
    """A few planned paths of an area drawn on its floor plan (start blue, goal green)."""
    input:
        yaml="results/floorplans/{area}/floorplan.yaml",
        dense=lambda wc: [
            f"results/trajectories/{wc.area}/{s}.dense.parquet" for s in SHARDS
        ],
    output:
        report(
            "results/trajectories/{area}/preview.png",
            caption="../report/trajectories.rst",
            category="Trajectories",
            labels={"area": "{area}"},
        ),
    log:
        "logs/trajectories/{area}/preview.log",
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        n_paths=config["trajectories"]["preview_paths"],
    script:
        "../scripts/trajectories.py"


# Every shard's steps, paths and dense tables, and one preview per area.
EXTRA_TARGETS.append(
    lambda: [
        f"results/trajectories/{a}/{s}{ext}"
        for a in AREAS
        for s in SHARDS
        for ext in (".parquet", ".paths.parquet", ".dense.parquet")
    ]
    + [f"results/trajectories/{a}/preview.png" for a in AREAS]
)
