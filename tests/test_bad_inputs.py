"""The catalogue of bad inputs (issue 8) not covered beside their stage: each gives an error
that names the file, line or key and what was expected, and leaves earlier outputs alone.

Covered elsewhere: malformed / truncated / non-numeric / NaN / infinite point lines, empty
annotation files, rooms without Annotations, unknown classes (tests/test_s3dis.py); an area
with no floor points and a raster too large for memory (tests/test_floorplan.py); a config
key typo through the workflow (tests/test_workflow.py).
"""

import subprocess
import sys

import numpy as np
import pytest

from indoornav.config import ConfigError, validate_config
from indoornav.mesh import load_mesh


def test_missing_mesh_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"mesh.ply: mesh file missing"):
        load_mesh(tmp_path / "mesh.ply", tmp_path / "mesh_labels.parquet")


def test_file_that_is_not_a_mesh(tmp_path):
    p = tmp_path / "mesh.ply"
    p.write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match=r"mesh.ply: not a PLY mesh"):
        load_mesh(p, tmp_path / "mesh_labels.parquet")


def test_obj_that_is_not_a_mesh(tmp_path):
    from indoornav.scenes.meshes import convert_area_meshes

    p = tmp_path / "semantic.obj"
    p.write_bytes(b"\x89PNG\r\n\x1a\n binary junk \x00\x01\x02")
    out = tmp_path / "mesh.ply"
    out.write_bytes(b"earlier output")
    with pytest.raises(ValueError, match=r"semantic.obj: no triangle"):
        convert_area_meshes([p], out, tmp_path / "mesh_labels.parquet")
    assert out.read_bytes() == b"earlier output"


@pytest.mark.parametrize(
    "cfg,key",
    [
        ({"robot": {"radius": -0.1}}, "robot.radius"),
        ({"robot": {"height": 0}}, "robot.height"),
        ({"floorplan": {"resolution": 0}}, "floorplan.resolution"),
        ({"actions": {"forward_step": -0.25}}, "actions.forward_step"),
        ({"scenes": {"synthetic": {"density": 0}}}, "scenes.synthetic.density"),
        ({"robot": {"radius": "wide"}}, "robot.radius"),
    ],
)
def test_negative_zero_or_mistyped_sizes_name_the_key(cfg, key):
    with pytest.raises(ConfigError, match=rf"config key '{key}'"):
        validate_config(cfg)


def test_unknown_nested_key_suggests_the_spelling():
    with pytest.raises(ConfigError, match=r"'robot.raduis'; did you mean 'robot.radius'\?"):
        validate_config({"robot": {"raduis": 0.2}})


def test_camera_above_robot_is_refused():
    with pytest.raises(ConfigError, match=r"robot.camera_height"):
        validate_config({"robot": {"height": 0.5, "camera_height": 0.8}})


def test_unknown_planner_name():
    from indoornav.planning import PlannerParams, PlanningError

    with pytest.raises(PlanningError, match=r"trajectories.planner = 'RRTConect': unknown OMPL planner; valid: .*RRTConnect"):
        PlannerParams.from_config({"planner": "RRTConect"})


@pytest.fixture()
def plan_dir(tmp_path):
    from indoornav.trajectories import corridor_door_room_plan

    plan = corridor_door_room_plan()
    d = tmp_path / "results" / "floorplans" / "Area_9"
    plan.save(d)
    return tmp_path, plan


def _plan_cli(root, *args):
    return subprocess.run(
        [sys.executable, "-m", "indoornav.cli", "plan", "--area", "Area_9", "--results", str(root / "results"), *args],
        capture_output=True, text=True, timeout=120, cwd=root,
    )


def test_start_inside_an_obstacle_names_the_nearest_valid_point(plan_dir):
    root, plan = plan_dir
    busy_r, busy_c = np.argwhere(~plan.free)[len(np.argwhere(~plan.free)) // 2]
    x, y = plan.pixel_to_world(busy_r, busy_c)
    free_r, free_c = np.argwhere(plan.free)[0]
    gx, gy = plan.pixel_to_world(free_r, free_c)
    res = _plan_cli(root, f"--start={x:.3f},{y:.3f}", f"--goal={gx:.3f},{gy:.3f}")
    assert res.returncode != 0
    err = res.stderr + res.stdout
    assert "--start" in err and "nearest valid" in err.lower()
    single = root / "results" / "single"
    assert not single.exists() or not [p for p in single.rglob("*") if p.is_file()]


def test_goal_outside_the_map(plan_dir):
    root, plan = plan_dir
    free_r, free_c = np.argwhere(plan.free)[len(np.argwhere(plan.free)) // 2]
    sx, sy = plan.pixel_to_world(free_r, free_c)
    res = _plan_cli(root, f"--start={sx:.3f},{sy:.3f}", "--goal=1000,1000")
    assert res.returncode != 0
    err = (res.stderr + res.stdout).lower()
    assert "--goal" in err and "outside" in err and "nearest valid" in err


# -- clear errors before damage (issue 14) -------------------------------------------------


def test_comma_decimals_are_refused_not_read_as_columns(tmp_path):
    from indoornav.scenes.unlabelled import UnlabelledError, read_scan

    p = tmp_path / "scan.xyz"
    p.write_text("2,5478 0,8094 0,0000\n2,6012 0,8100 0,0010\n" * 100)
    with pytest.raises(UnlabelledError, match=r"scan.xyz: line 1 '2,5478 0,8094 0,0000' uses decimal commas.*sed"):
        read_scan(p)
    # A comma-separated file is still CSV.
    q = tmp_path / "scan.csv"
    q.write_text("2.5,0.8,0.0\n2.6,0.8,0.1\n" * 100)
    assert read_scan(q).xyz.shape == (200, 3)


def _nan_mesh(path, faces=True):
    import open3d as o3d

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, np.nan]], float)
    if faces:
        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(np.array([[0, 1, 2], [1, 3, 2]])))
        o3d.io.write_triangle_mesh(str(path), m)
    else:
        o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.tile(v, (40, 1)))))


@pytest.mark.parametrize("name,faces,what", [("mesh.ply", True, "vertex 3"), ("cloud.ply", False, "point 3"),
                                             ("cloud.pcd", False, "point 3")])
def test_nan_vertices_and_points_are_an_error_naming_them(tmp_path, name, faces, what):
    from indoornav.scenes.unlabelled import UnlabelledError, read_scan

    _nan_mesh(tmp_path / name, faces)
    with pytest.raises(UnlabelledError, match=rf"{name}: {what} .*NaN or infinite.*Remove them"):
        read_scan(tmp_path / name)


def test_nan_vertex_in_an_obj_names_the_line(tmp_path):
    from indoornav.scenes.stanford2d3ds import ObjError, parse_obj

    p = tmp_path / "semantic.obj"
    p.write_text("mtllib semantic.mtl\nv 0 0 0\nv 1 0 0\nv 0 nan 0\nusemtl wall_1_office_1_1\nf 1 2 3\n")
    with pytest.raises(ObjError, match=r"semantic.obj:4: vertex 3 is \[0.0, nan, 0.0\]; expected finite"):
        parse_obj(p)


def test_mesh_sampling_that_would_not_fit_in_memory_is_refused_first(tmp_path):
    """A 2 km x 2 km mesh at 2500 points per m^2 (1e10 points, ~600 GiB) stops before allocating,
    naming the per-area key and a density that fits."""
    import open3d as o3d

    from indoornav.scenes.sources import import_scene

    v = np.array([[0, 0, 0], [2000, 0, 0], [0, 2000, 0], [2000, 2000, 0], [0, 0, 3], [2000, 0, 3]], float)
    t = np.array([[0, 1, 2], [1, 3, 2], [0, 1, 5], [0, 5, 4]])
    o3d.io.write_triangle_mesh(str(tmp_path / "big.ply"), o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(t)))
    with pytest.raises(MemoryError, match=r"big.ply: scenes.per_area.Big.density = 2500 points per m\^2 over "
                                          r"4,006,000 m\^2.*GiB to sample, above the .* GiB available; set "
                                          r"scenes.per_area.Big.density to \d+ or less"):
        import_scene("unlabelled", tmp_path / "big.ply", tmp_path / "scene", "Big", options={"density": 2500})
    assert not (tmp_path / "scene" / "points.parquet").exists()
