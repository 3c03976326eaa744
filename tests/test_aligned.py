"""S3DIS Aligned_Version detection: rooms rotated one by one are flagged, fitting rooms pass."""

from __future__ import annotations

import numpy as np
import pytest

from indoornav.scenes.aligned import AlignedWarning, detect_aligned, detect_aligned_dir, detect_aligned_points

RNG = np.random.default_rng(0)


def rect_points(x0, y0, x1, y1, spacing=0.05):
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    X, Y = np.meshgrid(xs, ys)
    p = np.stack([X.ravel(), Y.ravel()], 1)
    return p + RNG.uniform(-0.01, 0.01, p.shape)


def line_points(a, b, n=60):
    t = np.linspace(0, 1, n)[:, None]
    return np.asarray(a) * (1 - t) + np.asarray(b) * t


def floor_layout():
    """Three offices (4 x 3 m) above a hallway (12 x 2 m), 0.2 m walls, one door each."""
    rooms = {}
    for k in range(3):
        x0 = k * 4.2
        floor = rect_points(x0, 2.2, x0 + 4.0, 5.2)
        walls = np.concatenate(
            [
                line_points((x0, 2.1), (x0 + 4, 2.1)),
                line_points((x0, 5.3), (x0 + 4, 5.3)),
                line_points((x0 - 0.1, 2.2), (x0 - 0.1, 5.2)),
                line_points((x0 + 4.1, 2.2), (x0 + 4.1, 5.2)),
            ]
        )
        door = line_points((x0 + 1.0, 2.1), (x0 + 2.0, 2.1), 40)  # in the wall shared with the hallway
        rooms[f"office_{k + 1}"] = {"floor": floor, "doors": [door], "other": walls}
    hall_doors = [line_points((k * 4.2 + 1.0, 2.1), (k * 4.2 + 2.0, 2.1), 40) for k in range(3)]
    rooms["hallway_1"] = {
        "floor": rect_points(-0.1, 0.0, 12.5, 2.0),
        "doors": hall_doors,
        "other": line_points((-0.1, -0.1), (12.5, -0.1)),
    }
    return rooms


def rotate_room(room, deg):
    c = room["floor"].mean(axis=0)
    a = np.radians(deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    f = lambda p: (p - c) @ R.T + c  # noqa: E731
    return {"floor": f(room["floor"]), "doors": [f(d) for d in room["doors"]], "other": f(room["other"])}


def test_rooms_that_fit_together_pass():
    rep = detect_aligned(floor_layout())
    assert not rep.suspected and rep.warning is None
    assert rep.overlapping_pairs == [] and rep.doors_total == 6 and rep.doors_unmatched == []


def rotate_area(rooms, deg):
    a = np.radians(deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    f = lambda p: p @ R.T  # noqa: E731
    return {
        n: {"floor": f(r["floor"]), "doors": [f(d) for d in r["doors"]], "other": f(r["other"])}
        for n, r in rooms.items()
    }


def test_building_at_an_angle_passes():
    assert not detect_aligned(rotate_area(floor_layout(), 30.0)).suspected


def test_rooms_rotated_one_by_one_are_flagged():
    """The Aligned_Version case: the building stands at 30 degrees in the raw frame and every
    room is turned back by -30 degrees about its own centre."""
    raw = rotate_area(floor_layout(), 30.0)
    rooms = {n: rotate_room(r, -30.0) for n, r in raw.items()}
    with pytest.warns(AlignedWarning, match="Aligned_Version"):
        rep = detect_aligned(rooms)
    assert rep.suspected
    flagged = {frozenset(p[:2]) for p in rep.overlapping_pairs}
    # Turned in place, the long hallway now cuts through office_1 (by hand: the hallway's
    # centre stays, its far end moves by about 6.3 (1 - cos 30) = 0.8 m in x, 3.1 m in y).
    assert frozenset({"office_1", "hallway_1"}) in flagged
    assert max(p[2] for p in rep.overlapping_pairs) > 0.3
    assert "Stanford3dDataset_v1.2" in rep.warning
    # One room turned by 180 degrees keeps its footprint but its door faces the back wall.
    good = floor_layout()
    good["office_3"] = rotate_room(good["office_3"], 180.0)
    rep = detect_aligned(good, warn=False)
    assert rep.doors_unmatched == ["office_3/door_1"] and rep.overlapping_pairs == []
    assert not rep.suspected  # one outer-looking door is not enough on its own


def test_doors_alone_can_flag_an_area():
    rooms = floor_layout()
    # Turn only the offices by 180 degrees: footprints unchanged, every office door leads nowhere.
    for k in range(3):
        rooms[f"office_{k + 1}"] = rotate_room(rooms[f"office_{k + 1}"], 180.0)
    with pytest.warns(AlignedWarning):
        rep = detect_aligned(rooms, min_doors=3, unmatched_door_fraction=0.4)
    assert rep.overlapping_pairs == [] and rep.suspected
    assert sorted(rep.doors_unmatched) == ["office_1/door_1", "office_2/door_1", "office_3/door_1"]


def write_s3dis_area(root, rooms):
    for name, r in rooms.items():
        ann = root / name / "Annotations"
        ann.mkdir(parents=True)

        def write(p, xy):
            z = np.zeros((len(xy), 1))
            c = np.full((len(xy), 3), 120)
            np.savetxt(p, np.c_[xy, z, c], fmt="%.3f %.3f %.3f %d %d %d")

        write(ann / "floor_1.txt", r["floor"])
        write(ann / "wall_1.txt", r["other"])
        for k, d in enumerate(r["doors"]):
            write(ann / f"door_{k + 1}.txt", d)
    # The real data's defects: a NUL byte instead of a space, and junk files.
    f = root / "hallway_1" / "Annotations" / "floor_1.txt"
    f.write_bytes(f.read_bytes().replace(b" ", b"\x00", 1))
    (root / "hallway_1" / "Annotations" / ".DS_Store").write_bytes(b"\x00\x01")


def test_area_folder_and_points_inputs(tmp_path):
    import pyarrow as pa

    from indoornav.classes import CLASS_ID
    from indoornav.artifacts import write_parquet_atomic

    good = floor_layout()
    write_s3dis_area(tmp_path / "raw" / "Area_1", good)
    assert not detect_aligned_dir(tmp_path / "raw" / "Area_1", every=1).suspected
    bad = dict(good)
    bad["office_2"] = rotate_room(good["office_2"], 45.0)
    write_s3dis_area(tmp_path / "x" / "Area_1", bad)
    with pytest.warns(AlignedWarning):
        assert detect_aligned_dir(tmp_path / "x" / "Area_1", every=2).suspected
    # A path that names the Aligned_Version is reported even when rooms happen to fit.
    write_s3dis_area(tmp_path / "Stanford3dDataset_v1.2_Aligned_Version" / "Area_1", good)
    with pytest.warns(AlignedWarning, match="names the S3DIS Aligned_Version"):
        assert detect_aligned_dir(tmp_path / "Stanford3dDataset_v1.2_Aligned_Version" / "Area_1").suspected
    # points.parquet input (room ids, classes, instances as the scenes stage writes them).
    cols = {k: [] for k in ("x", "y", "cls", "instance", "room")}
    inst = 1
    for rid, (name, r) in enumerate(sorted(bad.items()), start=1):
        for cname, arrs in (("floor", [r["floor"]]), ("wall", [r["other"]]), ("door", r["doors"])):
            for a in arrs:
                cols["x"].append(a[:, 0])
                cols["y"].append(a[:, 1])
                cols["cls"].append(np.full(len(a), CLASS_ID[cname], np.uint8))
                cols["instance"].append(np.full(len(a), inst, np.int32))
                cols["room"].append(np.full(len(a), rid, np.int32))
                inst += 1
    t = pa.table(
        {k: pa.array(np.concatenate(v).astype(np.float32) if k in "xy" else np.concatenate(v)) for k, v in cols.items()}
    )
    write_parquet_atomic(t, tmp_path / "points.parquet")
    with pytest.warns(AlignedWarning):
        rep = detect_aligned_points(tmp_path / "points.parquet")
    assert rep.suspected and rep.n_rooms == 4


def test_synthetic_area_raw_passes_and_rotated_rooms_fail():
    """On the synthetic office floor: the rooms as generated fit; each room turned about its
    own centre (as the Aligned_Version does) does not."""
    synth = pytest.importorskip("indoornav.scenes.synthetic")
    from indoornav.classes import CLASS_ID

    params = synth.SyntheticParams(width_range=(20.0, 22.0), depth_range=(12.0, 14.0), density=150.0)
    area = synth.generate_area("Area_1", seed=5, params=params)
    rooms = {}
    for name in area.room_names():
        floor, doors, other = [], [], []
        for key, chunks in synth.sample_room_points(area, name, seed=5).items():
            cname = key.rsplit("_", 1)[0]
            xy = np.concatenate([c[0][:, :2] for c in chunks])
            (floor if cname == "floor" else doors if cname == "door" else other).append(xy)
        rooms[name] = {"floor": np.concatenate(floor), "doors": doors, "other": np.concatenate(other)}
    assert sum(len(r["doors"]) for r in rooms.values()) >= 4
    rep = detect_aligned(rooms, warn=False)
    assert not rep.suspected, rep
    angles = np.random.default_rng(0).uniform(20, 70, len(rooms)) * np.random.default_rng(1).choice([-1, 1], len(rooms))
    turned = {n: rotate_room(r, a) for (n, r), a in zip(sorted(rooms.items()), angles)}
    rep = detect_aligned(turned, warn=False)
    assert rep.suspected and len(rep.overlapping_pairs) >= 2, rep


def test_s3dis_ingest_warns_on_the_aligned_version(tmp_path):
    """The s3dis source runs the check: rooms turned one by one are said (scenes.strict: an error)."""
    from indoornav.scenes.s3dis import IngestError, ingest_area

    good = floor_layout()
    write_s3dis_area(tmp_path / "raw" / "Area_1", good)
    msgs = []
    info = ingest_area(tmp_path / "raw" / "Area_1", tmp_path / "p.parquet", tmp_path / "r.csv", warn=msgs.append)
    assert not info["aligned_suspected"] and not any("Aligned_Version" in m for m in msgs)
    bad = dict(good)
    bad["office_2"] = rotate_room(good["office_2"], 45.0)
    write_s3dis_area(tmp_path / "x" / "Area_1", bad)
    msgs = []
    info = ingest_area(tmp_path / "x" / "Area_1", tmp_path / "p2.parquet", tmp_path / "r2.csv", warn=msgs.append)
    assert info["aligned_suspected"]
    assert any("rooms do not fit together, as in the S3DIS Aligned_Version" in m and "office_2" in m
               and "Use the raw Stanford3dDataset_v1.2" in m for m in msgs), msgs
    f = tmp_path / "x" / "Area_1" / "hallway_1" / "Annotations" / "floor_1.txt"
    f.write_bytes(f.read_bytes().replace(b"\x00", b" "))  # strict stops on the NUL byte first
    with pytest.raises(IngestError, match=r"Aligned_Version.*scenes.strict: false"):
        ingest_area(tmp_path / "x" / "Area_1", tmp_path / "p3.parquet", tmp_path / "r3.csv", strict=True)
