"""S3DIS ingest: round trip against the generator, the known defects, and clear errors."""

import logging

import numpy as np
import pyarrow.parquet as pq
import pandas as pd
import pytest

from indoornav.classes import CLASS_ID, room_ids
from indoornav.scenes.s3dis import IngestError, ingest_area
from indoornav.scenes.synthetic import sample_room_points


def test_round_trip_against_generator(small_area_files):
    """Generate, parse, and get the same points back (3-decimal rounding), with classes, instances and rooms."""
    d, area = small_area_files["dir"], small_area_files["area"]
    t = pq.read_table(d / "points.parquet").to_pandas()
    rooms = pd.read_csv(d / "rooms.csv")
    ids = room_ids(area.room_names())
    assert dict(zip(rooms.name, rooms.id)) == ids
    total = 0
    for room in area.rooms:
        objs = sample_room_points(area, room.name, seed=3)
        got = t[t.room == ids[room.name]]
        # One instance id per annotation file, unique in the area.
        assert got.instance.nunique() == len(objs)
        for key, chunks in objs.items():
            cls_name, j = key.rsplit("_", 1)
            xyz = np.concatenate([c[0] for c in chunks])
            rgb = np.concatenate([c[1] for c in chunks])
            sel = got[got.cls == CLASS_ID[cls_name]]
            # Find this instance's rows: same count and coordinates to the millimetre.
            cand = [g for _, g in sel.groupby("instance") if len(g) == len(xyz)]
            ok = False
            for g in cand:
                if np.allclose(g[["x", "y", "z"]].to_numpy(np.float64), np.round(xyz, 3), atol=6e-4) and \
                        np.array_equal(g[["r", "g", "b"]].to_numpy(), rgb):
                    ok = True
                    break
            assert ok, (room.name, key)
            total += len(xyz)
    assert total == len(t)
    assert t.x.dtype == np.float32 and t.r.dtype == np.uint8


def _room(root, area="Area_5", room="hallway_6", files=None):
    ann = root / area / room / "Annotations"
    ann.mkdir(parents=True, exist_ok=True)
    for name, data in (files or {}).items():
        (ann / name).write_bytes(data)
    return root / area


GOOD = b"1.000 2.000 0.010 10 20 30\n1.500 2.500 0.020 11 21 31\n"


def test_known_defects_survive_with_warnings(tmp_path):
    lines = [b"%d.000 1.000 2.900 185 187 190" % i for i in range(300)]
    lines[179] = b"179.000 1.000 2.900 185\x00187 190"  # the NUL byte of Area_5/hallway_6 ceiling_1.txt
    area = _room(tmp_path, files={
        "ceiling_1.txt": b"\n".join(lines) + b"\n",
        "floor_1.txt": GOOD,
        "wall_3.txt": GOOD,
        "wall_3 (1).txt": GOOD,  # byte-identical duplicate
        "stairs_1.txt": GOOD,
        ".DS_Store": b"\x00\x01junk",
        "Icon\r": b"",
    })
    (area / ".DS_Store").write_bytes(b"junk")
    warnings = []
    info = ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv", warn=warnings.append)
    text = "\n".join(warnings)
    assert "ceiling_1.txt:180" in text and "NUL" in text
    assert "wall_3 (1).txt" in text and "duplicate" in text
    assert ".DS_Store" in text and "stairs" in text
    t = pq.read_table(tmp_path / "p.parquet").to_pandas()
    assert info["n_points"] == 300 + 2 + 2 + 2
    assert (t.cls == CLASS_ID["clutter"]).sum() == 2
    row = t[(t.cls == CLASS_ID["ceiling"]) & (t.x == 179.0)]
    assert len(row) == 1 and int(row.g.iloc[0]) == 187


def test_different_duplicate_is_kept(tmp_path):
    area = _room(tmp_path, files={"floor_1.txt": GOOD, "wall_3.txt": GOOD, "wall_3 (1).txt": b"5.0 5.0 0.5 1 2 3\n"})
    warnings = []
    ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv", warn=warnings.append)
    t = pq.read_table(tmp_path / "p.parquet").to_pandas()
    assert t.instance.nunique() == 3
    assert any("different content" in w for w in warnings)


BAD_LINES = [
    (GOOD + b"1.0 2.0 0.3 1 2\n", r"floor_1.txt:3: 5 field\(s\).*expected 6"),  # truncated line
    (GOOD + b"1.0 2.0\n", r"floor_1.txt:3: 2 field\(s\)"),
    (GOOD + b"1.0 abc 0.3 1 2 3\n", r"floor_1.txt:3: field 2 \(y\) is 'abc', not a number"),
    (GOOD + b"nan 2.0 0.3 1 2 3\n", r"floor_1.txt:3: coordinate x is 'nan'; expected a finite"),
    (GOOD + b"1.0 2.0 inf 1 2 3\n", r"floor_1.txt:3: coordinate z is 'inf'"),
    (GOOD + b"1.0 2.0 0.3 1 2 300\n", r"floor_1.txt:3: colour b = '300'"),
]


@pytest.mark.parametrize("content,pattern", BAD_LINES)
def test_strict_unreadable_line_is_an_error_naming_file_and_line(tmp_path, content, pattern):
    area = _room(tmp_path, files={"floor_1.txt": content})
    out = tmp_path / "p.parquet"
    out.write_bytes(b"previous run")  # a file produced earlier must survive a failed ingest
    with pytest.raises(IngestError, match=pattern + ".*scenes.strict: false"):
        ingest_area(area, out, tmp_path / "r.csv", strict=True)
    assert out.read_bytes() == b"previous run"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".p.parquet")]


@pytest.mark.parametrize("content,pattern", BAD_LINES)
def test_unreadable_line_is_dropped_counted_and_named(tmp_path, content, pattern):
    area = _room(tmp_path, files={"floor_1.txt": content, "wall_1.txt": GOOD})
    warnings = []
    info = ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv", warn=warnings.append)
    assert any(__import__("re").search(pattern + ".*line dropped", w) for w in warnings), warnings
    assert info["n_points"] == 4
    assert info["dropped_lines"] == {"hallway_6/Annotations/floor_1.txt": 1}
    t = pq.read_table(tmp_path / "p.parquet").to_pandas()
    assert sorted(t.x.tolist()) == [1.0, 1.0, 1.5, 1.5]


def _lines(n, bad_index, bad):
    lines = [b"%d.500 -9.100 0.000 146 137 106" % i for i in range(n)]
    lines[bad_index] = bad
    return b"\n".join(lines) + b"\n"


def test_corrupt_bytes_inside_numbers_are_repaired_with_a_warning(tmp_path):
    """The real defects: 0x10 inside a number (Area_5/office_19 ceiling_1.txt) and a corrupt byte
    whose replacement by a space would give 7 fields (Area_3/hallway_2, line 926337)."""
    area = _room(tmp_path, room="office_19", files={
        "ceiling_1.txt": _lines(50, 20, b"20.500 -9.100 103.0\x100000 146 137 106"),
        "floor_1.txt": _lines(50, 30, b"19.302 -9.1\x000 1.785 146 137 106"),
        "wall_1.txt": _lines(50, 40, b"40.500 -9.100 0.000 14\xb76 137 106"),
    })
    warnings = []
    info = ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv", warn=warnings.append)
    text = "\n".join(warnings)
    assert "ceiling_1.txt:21: corrupt byte(s)" in text and "'20.500 -9.100 103.00000 146 137 106'" in text
    assert "floor_1.txt:31: corrupt byte(s)" in text and "'19.302 -9.10 1.785 146 137 106'" in text
    assert "wall_1.txt:41" in text
    assert info["n_points"] == 150 and info["dropped_lines"] == {}
    t = pq.read_table(tmp_path / "p.parquet").to_pandas()
    assert np.isclose(t[t.cls == CLASS_ID["ceiling"]].z.max(), 103.0)
    assert ((t.cls == CLASS_ID["floor"]) & np.isclose(t.x, 19.302) & np.isclose(t.y, -9.10)).sum() == 1
    assert ((t.cls == CLASS_ID["wall"]) & np.isclose(t.x, 40.5)).sum() == 1
    one = _room(tmp_path / "one", room="office_19", files={"ceiling_1.txt": _lines(50, 20, b"1 2 103.0\x100000 1 2 3")})
    with pytest.raises(IngestError, match=r"ceiling_1.txt:21: corrupt byte.*scenes.strict: false"):
        ingest_area(one, tmp_path / "p2.parquet", tmp_path / "r2.csv", strict=True)
    with pytest.raises(IngestError, match=r"NUL byte.*scenes.strict: false"):
        ingest_area(_room(tmp_path / "nul", files={"floor_1.txt": b"1 2 3 4\x005 6\n"}), tmp_path / "p3.parquet",
                    tmp_path / "r3.csv", strict=True)


def test_tabs_runs_of_spaces_blank_lines_and_float_colours_are_read(tmp_path):
    messy = b"\n  1.0\t2.0   0.01 10 20 30  \n\n\n1.5 2.5\t\t0.02 11.0 21 31\r\n\n"
    area = _room(tmp_path, files={"floor_1.txt": messy, "wall_1.txt": b"3 4 0.5 100.0 200.0 0.0"})
    warnings = []
    info = ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv", warn=warnings.append, strict=True)
    assert info["n_points"] == 3 and not warnings
    t = pq.read_table(tmp_path / "p.parquet").to_pandas().sort_values("x")
    assert t.x.tolist() == [1.0, 1.5, 3.0] and t.r.tolist() == [10, 11, 100] and t.g.tolist() == [20, 21, 200]
    assert t.r.dtype == np.uint8


def test_another_format_is_an_error_not_a_thousand_dropped_lines(tmp_path):
    """Comma decimals are not a defect to survive line by line: the file is refused with the fix."""
    area = _room(tmp_path, files={"floor_1.txt": b"2,5478 0,8094 0,0000 10 20 30\n" * 50})
    with pytest.raises(IngestError, match=r"floor_1.txt: 50 of 50 lines do not parse.*comma decimals"):
        ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv")


def test_empty_annotation_file_is_skipped_with_warning(tmp_path):
    area = _room(tmp_path, files={"floor_1.txt": GOOD, "chair_1.txt": b""})
    warnings = []
    info = ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv", warn=warnings.append)
    assert info["n_points"] == 2 and any("chair_1.txt: empty" in w for w in warnings)


def test_room_without_annotations_folder(tmp_path):
    area = _room(tmp_path, files={"floor_1.txt": GOOD})
    (area / "office_2").mkdir()
    with pytest.raises(IngestError, match=r"office_2: no 'Annotations' folder"):
        ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv")


def test_unknown_class_clutter_or_error(tmp_path):
    area = _room(tmp_path, files={"floor_1.txt": GOOD, "plant_1.txt": GOOD})
    warnings = []
    ingest_area(area, tmp_path / "p.parquet", tmp_path / "r.csv", warn=warnings.append)
    assert any("unknown class 'plant' mapped to 'clutter'" in w for w in warnings)
    with pytest.raises(IngestError, match=r"plant_1.txt: unknown class 'plant'.*scenes.unknown_classes"):
        ingest_area(area, tmp_path / "p2.parquet", tmp_path / "r2.csv", unknown_classes="error")


def test_missing_area_folder(tmp_path):
    with pytest.raises(IngestError, match="area folder missing"):
        ingest_area(tmp_path / "Area_9", tmp_path / "p.parquet", tmp_path / "r.csv")


def _shift_s3dis(src, dst, dx, dy):
    """Copy an S3DIS area with every point moved by (dx, dy), computed on the text's exact values."""
    from indoornav.scenes.synthetic import format_points

    for p in sorted(src.rglob("*.txt")):
        a = np.loadtxt(p, ndmin=2)
        q = dst / p.relative_to(src)
        q.parent.mkdir(parents=True, exist_ok=True)
        a[:, 0] += dx
        a[:, 1] += dy
        q.write_bytes(format_points(a[:, :3], a[:, 3:6].astype(np.int64)))


def _shift_obj(src, dst, dx, dy):
    """The same for a y-up OBJ: world (x, y, z) = obj (x, -z, y)."""
    out = []
    for line in src.read_text().splitlines():
        if line.startswith("v "):
            f = line.split()
            x, y, z = (float(v) for v in f[1:4])
            line = " ".join(["v", repr(x + dx), repr(y), repr(z - dy)] + f[4:])
        out.append(line)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text("\n".join(out) + "\n")
    mtl = src.with_suffix(".mtl")
    if mtl.exists():
        dst.with_suffix(".mtl").write_bytes(mtl.read_bytes())


def test_a_copy_shifted_by_5e6_m_gives_the_same_plan_trajectories_and_renders(tmp_path):
    """Georeferenced coordinates (a UTM-like 5e6 m offset) are re-centred on an area origin
    stored in the metadata: same floor plan, same expert trajectories, same rendered depth."""
    from indoornav.floorplan import FloorPlanParams, build_floorplan
    from indoornav.artifacts import read_parquet_metadata
    from indoornav.rendering import CameraSpec, Renderer
    from indoornav.scenes.meshes import convert_area_meshes
    from indoornav.scenes.synthetic import SyntheticParams, generate_area, write_area
    import os
    import subprocess
    import sys
    from pathlib import Path

    from indoornav.mesh import load_mesh

    p = SyntheticParams.from_config({"width_range": [12.0, 13.0], "depth_range": [9.0, 10.0], "density": 500.0})
    area = generate_area("Area_8", seed=4, params=p)
    write_area(area, tmp_path / "a" / "s3dis", tmp_path / "a" / "mesh", seed=4)
    _shift_s3dis(tmp_path / "a" / "s3dis" / "Area_8", tmp_path / "b" / "s3dis" / "Area_8", 5e6, 5e6)
    _shift_obj(tmp_path / "a" / "mesh" / "Area_8" / "3d" / "semantic.obj",
               tmp_path / "b" / "mesh" / "Area_8" / "3d" / "semantic.obj", 5e6, 5e6)
    plans, meshes, steps, paths = {}, {}, {}, {}
    for k in "ab":
        d = tmp_path / k
        ingest_area(d / "s3dis" / "Area_8", d / "points.parquet", d / "rooms.csv")
        convert_area_meshes([d / "mesh" / "Area_8" / "3d" / "semantic.obj"], d / "mesh.ply", d / "labels.parquet",
                            rooms_csv=d / "rooms.csv", points=d / "points.parquet")
        plans[k] = build_floorplan(d / "points.parquet", d / "rooms.csv", FloorPlanParams())
        plans[k].save(d / "plan")
        meshes[k] = load_mesh(d / "mesh.ply", d / "labels.parquet")
        # One process per shard, as the workflow runs them (OMPL's random generator is process-wide).
        code = ("import sys; from indoornav.trajectories import generate_shard; "
                "generate_shard(sys.argv[1], sys.argv[2], 'Area_8', 'shard_000', seed=1, "
                "trajectories={'paths_per_area': 3, 'n_shards': 1})")
        subprocess.run([sys.executable, "-c", code, str(d / "plan"), str(d / "traj" / "shard_000.parquet")],
                       check=True, capture_output=True, env=dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1] / "src")))
        steps[k] = pq.read_table(d / "traj" / "shard_000.parquet").to_pandas()
        paths[k] = pq.read_table(d / "traj" / "shard_000.paths.parquet").to_pandas()
    assert read_parquet_metadata(tmp_path / "b" / "points.parquet")["world_origin"] == [5e6, 5e6, 0.0]
    assert plans["b"].meta["world_origin"] == [5e6, 5e6, 0.0]
    pa_ = pq.read_table(tmp_path / "a" / "points.parquet").to_pandas()
    pb_ = pq.read_table(tmp_path / "b" / "points.parquet").to_pandas()
    assert np.abs(pa_[["x", "y", "z"]].to_numpy() - pb_[["x", "y", "z"]].to_numpy()).max() <= 1e-6
    # The same floor plan, cell for cell, in the same local frame.
    assert plans["a"].origin == plans["b"].origin and np.array_equal(plans["a"].free, plans["b"].free)
    assert (tmp_path / "a" / "plan" / "floorplan.png").read_bytes() == (tmp_path / "b" / "plan" / "floorplan.png").read_bytes()
    # The same trajectories: episodes and every expert step.
    assert len(steps["a"]) > 10 and (paths["a"].status == "ok").all()
    cols = ["path_id", "start_x", "start_y", "start_yaw", "goal_x", "goal_y", "geodesic_m", "length_m", "status"]
    assert paths["a"][cols].equals(paths["b"][cols])
    cols = ["path_id", "step", "x", "y", "yaw", "row", "col", "action", "room", "behavior"]
    assert steps["a"][cols].equals(steps["b"][cols])
    # The same renders at the same poses (mesh vertices agree to float32 precision).
    assert np.abs(meshes["a"].vertices - meshes["b"].vertices).max() <= 1e-3
    poses = steps["a"][["x", "y", "yaw"]].to_numpy()[::10][:8]
    cam = CameraSpec(width=32, height=32)
    da = Renderer(meshes["a"], cam, nthreads=1, floor_z=plans["a"].meta["floor_z"]).render(poses, ("depth",))["depth"]
    db = Renderer(meshes["b"], cam, nthreads=1, floor_z=plans["b"].meta["floor_z"]).render(poses, ("depth",))["depth"]
    print(f"5e6 m shift: floorplan.png equal, points differ by {np.abs(pa_[['x', 'y', 'z']].to_numpy() - pb_[['x', 'y', 'z']].to_numpy()).max():.1e} m, "
          f"depth by {np.abs(da - db).max() * 1000:.2f} mm at most over {len(poses)} views")
    assert (da > 0).mean() > 0.5 and np.abs(da - db).max() <= 2e-3


def test_artifacts_are_the_same_bytes_on_another_machine(tmp_path, monkeypatch):
    """Another platform, host name and folder (faked) give the same points.parquet, rooms.csv,
    floor plan files and mesh: no platform, host or path strings in artifacts."""
    import platform
    import socket

    from indoornav.floorplan import FloorPlanParams, build_floorplan
    from indoornav.scenes.meshes import convert_area_meshes
    from indoornav.scenes.synthetic import SyntheticParams, generate_area, write_area

    area = generate_area("Area_9", seed=2, params=SyntheticParams.from_config(
        {"width_range": [10.0, 11.0], "depth_range": [8.0, 9.0], "density": 300.0}))
    files = {}
    for k, (plat, host) in enumerate([(platform.platform(), socket.gethostname()),
                                      ("Darwin-23.1.0-arm64-arm-64bit", "other-machine.example.org")]):
        monkeypatch.setattr(platform, "platform", lambda *a, plat=plat, **kw: plat)
        monkeypatch.setattr(platform, "node", lambda host=host: host)
        monkeypatch.setattr(socket, "gethostname", lambda host=host: host)
        d = tmp_path / f"machine_{k}" / "somewhere" / ("deeper" * k)
        write_area(area, d / "s3dis", d / "mesh", seed=2)
        ingest_area(d / "s3dis" / "Area_9", d / "out" / "points.parquet", d / "out" / "rooms.csv")
        convert_area_meshes([d / "mesh" / "Area_9" / "3d" / "semantic.obj"], d / "out" / "mesh.ply",
                            d / "out" / "mesh_labels.parquet", rooms_csv=d / "out" / "rooms.csv", points=d / "out" / "points.parquet")
        build_floorplan(d / "out" / "points.parquet", d / "out" / "rooms.csv", FloorPlanParams()).save(d / "out" / "plan")
        files[k] = {str(p.relative_to(d / "out")): p.read_bytes() for p in sorted((d / "out").rglob("*")) if p.is_file()}
    assert len(files[0]) == 8 and files[0].keys() == files[1].keys()
    for name in files[0]:
        assert files[0][name] == files[1][name], name
        assert b"machine_" not in files[0][name] and b"other-machine" not in files[1][name], name
