import sys
from pathlib import Path

sys.path.insert(0, str(Path(workflow.basedir) / "src"))

from indoornav.config import validate_config  # noqa: E402

validate_config(config, where="config", user_files=workflow.overwrite_configfiles or ())

AREAS = list(config["areas"])
DATASETS = list(config["datasets"])
MODELS = list(config["models"])
N_SHARDS = int(config["trajectories"].get("n_shards", 2))
SHARDS = [f"shard_{i:03d}" for i in range(N_SHARDS)]


wildcard_constraints:
    area="|".join(AREAS),
    shard=r"shard_\d{3}",
    dataset="|".join(DATASETS) if DATASETS else "NONE",
    model="|".join(MODELS) if MODELS else "NONE",


def picked(section, keep=None, drop=()):
    """The keys of a config section that a job reads. Params carry exactly these, so an edit
    of another key of the section reruns nothing (Snakemake reruns a job whose params changed).
    """
    return {
        k: v
        for k, v in (section or {}).items()
        if (keep is None or k in keep) and k not in drop
    }


def area_source(area):
    """(source, root, mesh_root) of an area: per_area overrides, else the scenes defaults."""
    sc = config["scenes"]
    over = sc.get("per_area", {}).get(area, {})
    return (
        over.get("source", sc["source"]),
        over.get("root", sc["root"]),
        over.get("mesh_root", sc.get("mesh_root")),
    )


def areas_of(*sources):
    return [a for a in AREAS if area_source(a)[0] in sources]


def area_regex(areas):
    """A wildcard constraint matching exactly these areas (nothing when empty)."""
    return "|".join(areas) if areas else "(?!x)x"


POINT_AREAS = area_regex(areas_of("synthetic", "s3dis"))
IMPORTED_AREAS = area_regex(areas_of("stanford2d3ds", "rosmap", "unlabelled", "rgbd"))
MAP_AREAS = area_regex(areas_of("rosmap"))
NOT_MAP_AREAS = area_regex([a for a in AREAS if area_source(a)[0] != "rosmap"])


def import_options(area):
    over = config["scenes"].get("per_area", {}).get(area, {})
    return {
        k: over[k]
        for k in (
            "density",
            "wall_height",
            "reconstruct",
            "up",
            "layout",
            "voxel",
            "depth_trunc",
        )
        if k in over
    }


def synthetic_areas():
    return [a for a in AREAS if area_source(a)[0] == "synthetic"]


def s3dis_dir(area):
    source, root, _ = area_source(area)
    if source == "synthetic":
        return f"{root}/Stanford3dDataset_v1.2/{area}"
    return f"{root}/{area}"


def ingest_points_input(wildcards):
    """Every file an area's scenes job reads: S3DIS annotation files, a ROS map's yaml and
    image, the OBJ or the scan (editing or adding one reruns that area's ingest)."""
    from indoornav.scenes.s3dis import annotation_files
    from indoornav.scenes.sources import source_files

    source, root, _ = area_source(wildcards.area)
    if source == "synthetic":
        return [f"{s3dis_dir(wildcards.area)}/ground_truth.json"]
    if source == "s3dis":
        return annotation_files(s3dis_dir(wildcards.area))
    return source_files(source, root)


def area_mesh_obj(wildcards):
    """The 2D-3D-S OBJ file(s) of an area: S3DIS's Area_5 is area_5a + area_5b in 2D-3D-S."""
    source, root, mesh_root = area_source(wildcards.area)
    if source == "synthetic":
        return [f"{root}/2D-3D-S/{wildcards.area}/3d/semantic.obj"]
    if not mesh_root:
        raise ValueError(
            f"config: area {wildcards.area} has no mesh (scenes.mesh_root or "
            f"scenes.per_area.{wildcards.area}.mesh_root); renders need the 2D-3D-S semantic.obj"
        )
    num = wildcards.area.rsplit("_", 1)[-1]
    if num == "5":
        return [
            f"{mesh_root}/area_5a/3d/semantic.obj",
            f"{mesh_root}/area_5b/3d/semantic.obj",
        ]
    return [f"{mesh_root}/area_{num}/3d/semantic.obj"]


def floorplan_files(area):
    d = f"results/floorplans/{area}"
    return [
        f"{d}/floorplan.yaml",
        f"{d}/floorplan.png",
        f"{d}/rooms.png",
        f"{d}/doors.png",
    ]


def all_targets():
    targets = []
    for a in AREAS:
        targets += floorplan_files(a) + [f"results/floorplans/{a}/preview.png"]
    for a in synthetic_areas():
        targets.append(f"results/floorplans/{a}/ground_truth_check.json")
    targets += extra_targets()
    return targets


def extra_targets():
    """Targets of the later stages, added by their rule files when included."""
    out = []
    for fn in EXTRA_TARGETS:
        out += fn()
    return out


EXTRA_TARGETS = []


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


def train_dense(wildcards):
    """The plans of the demonstrations (the expert relabels every frame along its own plan)."""
    return [
        f"results/trajectories/{a}/{s}.dense.parquet"
        for a in train_areas()
        for s in SHARDS
    ]


def eval_train_floors():
    """Training floors evaluated beside the test areas (fitting vs generalising)."""
    floors = (config.get("evaluation") or {}).get("train_floors")
    if floors is None:
        floors = train_areas()[:1]
    return list(floors)


def learn_params(wildcards):
    """The config keys a train job reads, and only those: the learning keys (DAgger's left out),
    the robot, actions and the trajectory keys of the expert (margin, lookahead)."""
    traj = config["trajectories"]
    return {
        "learning": {k: v for k, v in learning_cfg().items() if k != "dagger"},
        "robot": config["robot"],
        "actions": config["actions"],
        "trajectories": {k: traj[k] for k in ("margin", "lookahead_m") if k in traj},
    }


def sim_config(wildcards, *sections):
    """What the simulator-driven rules (dagger, evaluate) read of the config: the seed, the
    robot, actions, the planner's trajectory keys, the camera of their dataset, the named sections.
    """
    drop = ("paths_per_area", "n_shards", "preview_paths", "dense_spacing_m")
    out = {
        "seed": config["seed"],
        "robot": config["robot"],
        "actions": config["actions"],
        "trajectories": {
            k: v for k, v in config["trajectories"].items() if k not in drop
        },
        "datasets": {wildcards.dataset: config["datasets"][wildcards.dataset]},
    }
    for s in sections:
        out[s] = config.get(s) or {}
    return out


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


def room_graph_files(areas):
    return [f"results/floorplans/{a}/room_graph.json" for a in areas]


def train_room_graphs(wildcards):
    """A behaviour-conditioned model reads the room graphs of its training floors."""
    m = config["models"].get(wildcards.model) or {}
    return room_graph_files(train_areas()) if m.get("condition") == "behavior" else []


def rooms_cfg():
    return (config.get("evaluation") or {}).get("rooms") or {}


def rooms_enabled():
    """Room goals need room labels: every evaluated area must come from a scan, not a 2D map."""
    floors = {*test_areas(), *eval_train_floors()}
    return bool(rooms_cfg().get("enabled", True)) and not (
        floors & set(areas_of("rosmap"))
    )


def room_models():
    builtin = ("expert", "mapping_agent")
    pols = rooms_cfg().get("policies") or []  # filled by validate_config
    # "<policy>+rooms": driven by the room-graph planner
    return sorted({p.partition("+")[0] for p in pols} - set(builtin))


def room_checkpoints(wildcards):
    return {
        m: f"results/models/{wildcards.dataset}/{m}/checkpoint.pt"
        for m in room_models()
    }


def uses_gpu():
    return 1 if str(learning_cfg().get("device", "auto")).startswith("cuda") else 0


def test_areas():
    return list(learning_cfg().get("test_areas", ["Area_3"]))


def eval_checkpoints(wildcards):
    d = f"results/models/{wildcards.dataset}"
    out = {"bc": f"{d}/{wildcards.model}/checkpoint.pt"}
    if dagger_enabled():
        out["dagger"] = f"{d}/{wildcards.model}_dagger/checkpoint.pt"
    return out


def eval_outputs(dataset, model):
    d = f"results/eval/{dataset}/{model}"
    return (
        [f"{d}/summary.json"]
        + [f"{d}/{a}.parquet" for a in test_areas() + eval_train_floors()]
        + [f"{d}/{a}.png" for a in test_areas() + eval_train_floors()]
    )
