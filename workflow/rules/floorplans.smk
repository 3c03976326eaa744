rule floorplan:
    """Floor plan of an area: busy where obstacle points lie in the robot's height band, free on the floor."""
    input:
        points="results/scenes/{area}/points.parquet",
        rooms="results/scenes/{area}/rooms.csv",
    output:
        yaml="results/floorplans/{area}/floorplan.yaml",
        png="results/floorplans/{area}/floorplan.png",
        rooms="results/floorplans/{area}/rooms.png",
        doors="results/floorplans/{area}/doors.png",
        graph="results/floorplans/{area}/room_graph.json",
    log:
        "logs/floorplans/{area}.log",
    benchmark:
        "benchmarks/floorplans/{area}.tsv"
    wildcard_constraints:
        area=NOT_MAP_AREAS,
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=6000,
        runtime=15,
    params:
        # the keys the floor plan reads (the picture's scale is the preview rule's)
        floorplan=picked(config["floorplan"], drop=("preview_scale",)),
        robot_height=config["robot"]["height"],
        robot_radius=config["robot"]["radius"],
    script:
        "../scripts/floorplan.py"


rule floorplan_preview:
    """The floor plan as a picture: rooms tinted and named, busy black, doors brown (paper Fig. 3)."""
    input:
        yaml="results/floorplans/{area}/floorplan.yaml",
        png="results/floorplans/{area}/floorplan.png",
        rooms="results/floorplans/{area}/rooms.png",
        doors="results/floorplans/{area}/doors.png",
        graph="results/floorplans/{area}/room_graph.json",
    output:
        report(
            "results/floorplans/{area}/preview.png",
            caption="../report/floorplan.rst",
            category="Floor plans",
            labels={"area": "{area}"},
        ),
    log:
        "logs/floorplans/{area}.preview.log",
    wildcard_constraints:
        area=NOT_MAP_AREAS,
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=5,
    params:
        scale=config["floorplan"]["preview_scale"],
    script:
        "../scripts/floorplan.py"


rule floorplan_check:
    """Synthetic areas only: the floor plan's free space against the generator's exact ground truth."""
    input:
        yaml="results/floorplans/{area}/floorplan.yaml",
        truth=lambda wc: f"{s3dis_dir(wc.area)}/ground_truth.json",
    output:
        "results/floorplans/{area}/ground_truth_check.json",
    log:
        "logs/floorplans/{area}.check.log",
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=5,
    script:
        "../scripts/floorplan_check.py"


rule floorplan_from_map:
    """A map-only area (ROS map_server): the map is the floor plan, exactly."""
    input:
        points="results/scenes/{area}/points.parquet",
    output:
        yaml="results/floorplans/{area}/floorplan.yaml",
        png="results/floorplans/{area}/floorplan.png",
        rooms="results/floorplans/{area}/rooms.png",
        doors="results/floorplans/{area}/doors.png",
        preview="results/floorplans/{area}/preview.png",
    log:
        "logs/floorplans/{area}.log",
    wildcard_constraints:
        area=MAP_AREAS,
    conda:
        "../envs/indoornav.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=5,
    params:
        preview_scale=config["floorplan"]["preview_scale"],
    script:
        "../scripts/import_scene.py"
