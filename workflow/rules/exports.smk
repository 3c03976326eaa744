# Exports on request (not in the default target): per-frame PNG files of a dataset variant, a
# LeRobotDataset of it, and Habitat PointNav episodes + the scene .glb of an area, e.g.
#   .venv/bin/snakemake --cores 2 results/exports/lerobot/rgbd64 results/exports/habitat/pointnav/Area_1.json.gz


rule export_png:
    """Per-frame PNG files (rgb, depth in uint16 mm, semantic) and a frames.parquet naming them, per shard."""
    input:
        lambda wc: [
            f"results/renders/{wc.dataset}/{a}/{s}/{f}"
            for a in AREAS
            for s in SHARDS
            for f in ("frames.parquet", "frames.zarr.zip")
        ],
    output:
        directory("results/exports/png/{dataset}"),
    log:
        "logs/exports/png/{dataset}.log",
    benchmark:
        "benchmarks/exports/png/{dataset}.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        compression=lambda wc: config["datasets"][wc.dataset].get("png_compression", 1),
    script:
        "../scripts/export.py"


rule export_lerobot:
    """A LeRobotDataset (v3.0): an episode per expert path, rgb as images, depth, point goal, pose, action."""
    input:
        lambda wc: [
            f"results/renders/{wc.dataset}/{a}/{s}/{f}"
            for a in AREAS
            for s in SHARDS
            for f in ("frames.parquet", "frames.zarr.zip")
        ],
    output:
        directory("results/exports/lerobot/{dataset}"),
    log:
        "logs/exports/lerobot/{dataset}.log",
    benchmark:
        "benchmarks/exports/lerobot/{dataset}.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=30,
    script:
        "../scripts/export.py"


rule export_habitat:
    """Habitat PointNav episodes (json.gz, y-up) of an area's planned paths and its mesh as .glb."""
    input:
        paths=lambda wc: [
            f"results/trajectories/{wc.area}/{s}.paths.parquet" for s in SHARDS
        ],
        mesh="results/scenes/{area}/mesh.ply",
        labels="results/scenes/{area}/mesh_labels.parquet",
        floorplan="results/floorplans/{area}/floorplan.yaml",
        floorplan_png="results/floorplans/{area}/floorplan.png",
    output:
        episodes="results/exports/habitat/pointnav/{area}.json.gz",
        glb="results/exports/habitat/scenes/{area}.glb",
    log:
        "logs/exports/habitat/{area}.log",
    benchmark:
        "benchmarks/exports/habitat/{area}.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    script:
        "../scripts/export.py"
