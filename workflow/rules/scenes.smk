rule synthesize:
    """Generate a synthetic office floor in the S3DIS layout, with its 2D-3D-S mesh and ground truth."""
    output:
        truth=f"{config['scenes']['root']}/Stanford3dDataset_v1.2/{{area}}/ground_truth.json",
        obj=f"{config['scenes']['root']}/2D-3D-S/{{area}}/3d/semantic.obj",
    log:
        "logs/scenes/{area}.synthesize.log",
    benchmark:
        "benchmarks/scenes/{area}.synthesize.tsv"
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=20,
    params:
        seed=config["seed"],
        synthetic=config["scenes"]["synthetic"],
        s3dis_root=lambda wc, output: str(Path(output.truth).parent.parent),
        mesh_root=lambda wc, output: str(Path(output.obj).parents[2]),
    script:
        "../scripts/synthesize.py"


rule ingest_points:
    """Read an S3DIS area (text points) into points.parquet and rooms.csv, streaming room by room."""
    input:
        ingest_points_input,
    output:
        points="results/scenes/{area}/points.parquet",
        rooms="results/scenes/{area}/rooms.csv",
    log:
        "logs/scenes/{area}.ingest_points.log",
    benchmark:
        "benchmarks/scenes/{area}.ingest_points.tsv"
    wildcard_constraints:
        area=POINT_AREAS,
    conda:
        "../envs/indoornav.yaml"
    threads: 2
    resources:
        mem_mb=6000,
        runtime=30,
    params:
        area_dir=lambda wc: s3dis_dir(wc.area),
        unknown_classes=config["scenes"]["unknown_classes"],
        strict=config["scenes"].get("strict", False),
    script:
        "../scripts/ingest_points.py"


rule ingest_mesh:
    """Parse the area's 2D-3D-S semantic.obj once (y-up to z-up) into mesh.ply + mesh_labels.parquet."""
    input:
        obj=area_mesh_obj,
        rooms="results/scenes/{area}/rooms.csv",
        points="results/scenes/{area}/points.parquet",
    output:
        ply="results/scenes/{area}/mesh.ply",
        labels="results/scenes/{area}/mesh_labels.parquet",
    log:
        "logs/scenes/{area}.ingest_mesh.log",
    benchmark:
        "benchmarks/scenes/{area}.ingest_mesh.tsv"
    wildcard_constraints:
        area=POINT_AREAS,
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=8000,
        runtime=30,
    script:
        "../scripts/ingest_mesh.py"


rule import_scene:
    """Areas from a 2D-3D-S mesh alone, a ROS map or an unlabelled scan: points, rooms and a mesh."""
    input:
        ingest_points_input,
    output:
        points="results/scenes/{area}/points.parquet",
        rooms="results/scenes/{area}/rooms.csv",
    log:
        "logs/scenes/{area}.import.log",
    benchmark:
        "benchmarks/scenes/{area}.import.tsv"
    wildcard_constraints:
        area=IMPORTED_AREAS,
    conda:
        "../envs/indoornav.yaml"
    threads: 2
    resources:
        mem_mb=8000,
        runtime=30,
    params:
        source=lambda wc: area_source(wc.area)[0],
        root=lambda wc: area_source(wc.area)[1],
        options=lambda wc: import_options(wc.area),
        seed=config["seed"],
    script:
        "../scripts/import_scene.py"


rule import_mesh:
    """The mesh of an imported area for renders (the source's mesh, an extruded map, or a reconstruction)."""
    input:
        points="results/scenes/{area}/points.parquet",
    output:
        ply="results/scenes/{area}/mesh.ply",
        labels="results/scenes/{area}/mesh_labels.parquet",
    log:
        "logs/scenes/{area}.import_mesh.log",
    wildcard_constraints:
        area=IMPORTED_AREAS,
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        source=lambda wc: area_source(wc.area)[0],
    script:
        "../scripts/import_scene.py"
