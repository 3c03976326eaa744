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
