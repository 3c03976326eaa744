# Camera views along the expert trajectories (paper section 6, "very slow" in Blender): one job
# per trajectory shard and dataset variant, ray cast on the CPU (Embree) over the area's mesh.


rule render:
    """Keyframes of one shard: the images in one container (frames.zarr.zip), then frames.parquet (written last)."""
    input:
        steps="results/trajectories/{area}/{shard}.parquet",
        mesh="results/scenes/{area}/mesh.ply",
        labels="results/scenes/{area}/mesh_labels.parquet",
        floorplan="results/floorplans/{area}/floorplan.yaml",
        floorplan_png="results/floorplans/{area}/floorplan.png",
    output:
        container="results/renders/{dataset}/{area}/{shard}/frames.zarr.zip",
        frames="results/renders/{dataset}/{area}/{shard}/frames.parquet",
    log:
        "logs/renders/{dataset}/{area}/{shard}.log",
    benchmark:
        "benchmarks/renders/{dataset}/{area}/{shard}.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 2
    resources:
        mem_mb=3000,
        runtime=60,
    params:
        dataset=lambda wc: config["datasets"][wc.dataset],
        camera_height=config["robot"]["camera_height"],
    script:
        "../scripts/render.py"


rule render_summary:
    """A dataset variant as one target: frames per area and shard, and its camera."""
    input:
        frames=lambda wc: [
            f"results/renders/{wc.dataset}/{a}/{s}/frames.parquet"
            for a in AREAS
            for s in SHARDS
        ],
    output:
        "results/renders/{dataset}/summary.json",
    log:
        "logs/renders/{dataset}/summary.log",
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/render.py"


rule render_strip:
    """Frames of the longest path of an area's first shard, a row per modality (paper Figs 6 and 7)."""
    input:
        frames=lambda wc: f"results/renders/{wc.dataset}/{wc.area}/{SHARDS[0]}/frames.parquet",
        container=lambda wc: f"results/renders/{wc.dataset}/{wc.area}/{SHARDS[0]}/frames.zarr.zip",
    output:
        path=report(
            "results/renders/{dataset}/{area}/strip.png",
            caption="../report/strip.rst",
            category="Renders",
            labels={
                "dataset": "{dataset}",
                "area": "{area}",
                "frames": "along the path",
            },
        ),
        turn=report(
            "results/renders/{dataset}/{area}/strip_turn.png",
            caption="../report/strip.rst",
            category="Renders",
            labels={
                "dataset": "{dataset}",
                "area": "{area}",
                "frames": "initial turn",
            },
        ),
    log:
        "logs/renders/{dataset}/{area}/strip.log",
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        n=8,
    script:
        "../scripts/render.py"


# The default target renders config default_datasets (an empty list: none).
EXTRA_TARGETS.append(
    lambda: [
        f
        for d in config["default_datasets"]
        for f in [f"results/renders/{d}/summary.json"]
        + [f"results/renders/{d}/{a}/strip.png" for a in AREAS]
    ]
)
