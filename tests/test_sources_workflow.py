"""Areas of different sources mix in one run: synthetic S3DIS text, a 2D-3D-S mesh alone, a
ROS map and an unlabelled scan, each taken to its floor plan and render mesh by the workflow."""

import numpy as np
import pyarrow.parquet as pq
import pytest

from indoornav.floorplan import FloorPlan, free_space_iou
from indoornav.scenes.synthetic import SyntheticParams, area_mesh, generate_area, ground_truth_free
from workflow_utils import run_workflow, write_config


@pytest.mark.slow
def test_mixed_sources_in_one_run(tmp_path, small_area_files):
    from indoornav.scenes.rosmap import write_ros_map
    from indoornav.scenes.stanford2d3ds import write_semantic_obj

    area = small_area_files["area"]
    plan = small_area_files["plan"]
    # A 2D-3D-S mesh of the synthetic area, a ROS map of its floor plan, its points as a bare xyz scan.
    mesh, names = area_mesh(area)
    obj = tmp_path / "data" / "area_7" / "3d" / "semantic.obj"
    write_semantic_obj(mesh, names, obj)
    yml = write_ros_map(plan, tmp_path / "data" / "map" / "office.yaml", negate=0)
    pts = pq.read_table(small_area_files["dir"] / "points.parquet").to_pandas()
    xyz = tmp_path / "data" / "scan.xyz"
    np.savetxt(xyz, pts[["x", "y", "z"]].to_numpy()[::4], fmt="%.3f")

    cfg = {
        "areas": ["Area_1", "Area_7", "Area_8", "Area_9"],
        "learning": {"train_areas": ["Area_1", "Area_7"], "test_areas": ["Area_8"]},
        "scenes": {
            "synthetic": {"width_range": [13.0, 14.0], "depth_range": [10.0, 11.0], "density": 900},
            "per_area": {
                "Area_7": {"source": "stanford2d3ds", "root": str(obj), "density": 1500},
                "Area_8": {"source": "rosmap", "root": str(yml)},
                "Area_9": {"source": "unlabelled", "root": str(xyz), "up": "z"},
            },
        },
    }
    c = write_config(tmp_path / "mixed.yaml", cfg)
    targets = [f"results/floorplans/{a}/floorplan.yaml" for a in cfg["areas"]]
    targets += [f"results/scenes/{a}/mesh.ply" for a in ("Area_1", "Area_7", "Area_8")]
    res = run_workflow(tmp_path, c, *targets, timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]

    # The map-only area's floor plan is the map itself.
    p8 = FloorPlan.load(tmp_path / "results/floorplans/Area_8")
    assert p8.shape == plan.shape and np.array_equal(p8.free, plan.free)
    # The mesh-only area's floor plan (points sampled on the mesh) matches the true free space.
    p7 = FloorPlan.load(tmp_path / "results/floorplans/Area_7")
    gt = ground_truth_free(area, p7.origin, p7.shape, p7.resolution, 1.0)
    assert free_space_iou(p7.free, gt) >= 0.9
    # The unlabelled scan: floor found, free space close to the labelled plan.
    p9 = FloorPlan.load(tmp_path / "results/floorplans/Area_9")
    assert p9.free.sum() > 0.5 * plan.free.sum()

    # An unlabelled point cloud has no mesh: asking for renders says what to set.
    res = run_workflow(tmp_path, c, "results/scenes/Area_9/mesh.ply", timeout=300)
    assert res.returncode != 0
    assert "scenes.per_area.Area_9.reconstruct: poisson" in res.stdout + res.stderr


def test_missing_root_names_the_path(tmp_path):
    from indoornav.scenes.sources import SourceError, check_root

    with pytest.raises(SourceError, match=r"nowhere/semantic.obj missing; expected a 2D-3D-S"):
        check_root("stanford2d3ds", tmp_path / "nowhere" / "semantic.obj", "Area_7")
    with pytest.raises(SourceError, match=r"expected Stanford3dDataset_v1.2/Area_2"):
        check_root("s3dis", tmp_path / "Area_2", "Area_2")


@pytest.mark.slow
def test_editing_any_input_file_reruns_exactly_what_reads_it(tmp_path, small_area_files):
    """Every file a scenes job reads is its input: editing or adding an S3DIS annotation file
    reruns that area's ingest and floor plan, and nothing else; editing a ROS map's image
    reruns that map's import (snakemake dry runs after one real run)."""
    import os
    import shutil
    import time

    from indoornav.scenes.rosmap import write_ros_map
    from workflow_utils import planned_jobs

    s3dis = tmp_path / "data" / "s3dis"
    shutil.copytree(small_area_files["dir"] / "s3dis" / "Area_7", s3dis / "Area_7")
    yml = write_ros_map(small_area_files["plan"], tmp_path / "data" / "map" / "office.yaml")
    cfg = {
        "areas": ["Area_7", "Area_8"],
        "learning": {"train_areas": ["Area_7"], "test_areas": ["Area_8"]},
        "scenes": {"source": "s3dis", "root": str(s3dis), "per_area": {"Area_8": {"source": "rosmap", "root": str(yml)}}},
    }
    c = write_config(tmp_path / "edit.yaml", cfg)
    targets = [f"results/floorplans/{a}/floorplan.yaml" for a in cfg["areas"]]
    res = run_workflow(tmp_path, c, *targets, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    assert planned_jobs(tmp_path, c, targets) == []

    def touch(p):
        time.sleep(0.05)
        os.utime(p)  # now: newer than the outputs of the run that just finished

    ann = sorted((s3dis / "Area_7").glob("*/Annotations/chair_*.txt"))[0]
    touch(ann)
    ann.write_bytes(ann.read_bytes() + b"1.000 1.000 0.500 10 20 30\n")
    jobs = planned_jobs(tmp_path, c, targets)
    assert jobs == [("floorplan", {"area": "Area_7"}), ("ingest_points", {"area": "Area_7"})], jobs
    res = run_workflow(tmp_path, c, *targets, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    # A new annotation file is a new input.
    (ann.parent / "clutter_99.txt").write_bytes(b"1.000 1.000 0.500 10 20 30\n")
    jobs = planned_jobs(tmp_path, c, targets)
    assert jobs == [("floorplan", {"area": "Area_7"}), ("ingest_points", {"area": "Area_7"})], jobs
    (ann.parent / "clutter_99.txt").unlink()
    # The map image (named by the yaml) is an input of the map's import. (A touch with the same
    # bytes reruns nothing: snakemake compares checksums of small inputs.)
    pgm = yml.with_suffix(".pgm")
    data = bytearray(pgm.read_bytes())
    data[-1] = 0 if data[-1] else 254
    touch(pgm)
    pgm.write_bytes(bytes(data))
    jobs = planned_jobs(tmp_path, c, targets)
    assert ("import_scene", {"area": "Area_8"}) in jobs and all(j[1]["area"] == "Area_8" for j in jobs), jobs
