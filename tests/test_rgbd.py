"""RGB-D sequences as a scene source: layouts, and the round trip render -> noisy depth -> TSDF
fusion -> floor plan and depth rendered back."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from indoornav.scenes.rgbd import RgbdError, detect_layout, read_sequence


def _write_scannet(d, rgb, depth_mm, poses_c2w, K):
    for sub in ("color", "depth", "pose", "intrinsic"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    K4 = np.eye(4)
    K4[:3, :3] = K
    np.savetxt(d / "intrinsic" / "intrinsic_depth.txt", K4)
    for i in range(len(poses_c2w)):
        cv2.imwrite(str(d / "color" / f"{i}.jpg" if i % 2 else d / "color" / f"{i}.png"), rgb[i][:, :, ::-1])
        cv2.imwrite(str(d / "depth" / f"{i}.png"), depth_mm[i])
        np.savetxt(d / "pose" / f"{i}.txt", poses_c2w[i])


def test_layouts_are_recognised_and_read(tmp_path):
    rgb = np.full((2, 8, 8, 3), 100, np.uint8)
    depth = np.full((2, 8, 8), 1500, np.uint16)
    poses = np.stack([np.eye(4)] * 2)
    _write_scannet(tmp_path / "scannet", rgb, depth, poses, np.array([[4.0, 0, 3.5], [0, 4.0, 3.5], [0, 0, 1]]))
    seq = read_sequence(tmp_path / "scannet")
    assert seq.layout == "scannet" and len(seq.frames) == 2 and seq.depth_scale == 1000.0 and seq.K[0, 0] == 4.0
    # 7-Scenes: frame-<k>.color.png / .depth.png / .pose.txt, the dataset's intrinsics.
    s7 = tmp_path / "7scenes" / "seq-01"
    s7.mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(s7 / f"frame-{i:06d}.color.png"), rgb[0])
        cv2.imwrite(str(s7 / f"frame-{i:06d}.depth.png"), depth[0])
        np.savetxt(s7 / f"frame-{i:06d}.pose.txt", np.eye(4))
    seq = read_sequence(s7)
    assert seq.layout == "7scenes" and len(seq.frames) == 3 and seq.K[0, 0] == 585.0
    # TUM: associations by timestamp, quaternion poses, depth in 1/5000 m.
    tum = tmp_path / "tum"
    (tum / "rgb").mkdir(parents=True)
    (tum / "depth").mkdir()
    cv2.imwrite(str(tum / "rgb" / "1.0.png"), rgb[0])
    cv2.imwrite(str(tum / "depth" / "1.01.png"), depth[0])
    (tum / "rgb.txt").write_text("# rgb\n1.000 rgb/1.0.png\n")
    (tum / "depth.txt").write_text("# depth\n1.010 depth/1.01.png\n5.0 depth/none.png\n")
    (tum / "groundtruth.txt").write_text("# gt\n1.005 1 2 3 0 0 0.7071068 0.7071068\n")
    seq = read_sequence(tum)
    assert seq.layout == "tum" and len(seq.frames) == 1 and seq.depth_scale == 5000.0
    P = seq.frames[0].pose
    assert np.allclose(P[:3, 3], [1, 2, 3]) and np.allclose(P[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6)
    with pytest.raises(RgbdError, match="no RGB-D layout recognised; expected ScanNet"):
        detect_layout(tmp_path)
    bad = tmp_path / "scannet" / "pose" / "1.txt"
    bad.write_text("-inf -inf -inf -inf\n" * 4)
    with pytest.raises(RgbdError, match=r"pose/1.txt: NaN or infinite entries"):
        read_sequence(tmp_path / "scannet")


@pytest.mark.slow
def test_render_fuse_and_compare_round_trip(tmp_path):
    """Render RGB-D along poses in a synthetic area, add depth noise like a structured-light
    sensor (sigma = 1.2 mm + 1.9 mm (z - 0.4)^2, 1% dropouts, millimetre steps), write the ScanNet
    layout, fuse (TSDF, 2 cm voxels) and build the floor plan: free-space IoU >= 0.9 against the
    original plan, and the fused mesh's depth at the captured poses within a median 2 cm."""
    from indoornav.floorplan import FloorPlanParams, build_floorplan
    from indoornav.mesh import LabelledMesh, load_mesh
    from indoornav.rendering import CameraSpec, Renderer, world_to_camera
    from indoornav.scenes.sources import import_scene
    from indoornav.scenes.stanford2d3ds import floorplan_agreement, write_points
    from indoornav.scenes.synthetic import SyntheticParams, area_mesh, generate_area, sparse_scan_points

    area = generate_area("Area_5", seed=5, params=SyntheticParams.from_config(
        {"width_range": [10.0, 11.0], "depth_range": [8.0, 9.0], "density": 400.0}))
    write_points(sparse_scan_points(area, floor_density=400.0, seed=5), tmp_path / "orig.parquet")
    orig = build_floorplan(tmp_path / "orig.parquet", None, FloorPlanParams())
    mesh, _ = area_mesh(area)
    cam = CameraSpec(width=128, height=128, fov_deg=90.0, height_m=0.8)
    # Capture: a panorama (8 yaws) every 1.4 m over the free space, 0.3 m from obstacles.
    free = cv2.erode(orig.free.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (13, 13))) > 0
    rr, cc = np.nonzero(free)
    keep = (rr % 28 == 0) & (cc % 28 == 0)
    x, y = orig.pixel_to_world(rr[keep], cc[keep])
    poses = np.array([(a, b, w) for a, b in zip(x, y) for w in np.arange(8) * np.pi / 4])
    assert len(poses) >= 100
    out = Renderer(mesh, cam, nthreads=2, floor_z=area.floor_z).render(poses, ("rgb", "depth"))
    depth = out["depth"].astype(np.float64)
    rng = np.random.default_rng(0)
    noisy = np.where(depth > 0, depth + rng.normal(size=depth.shape) * (0.0012 + 0.0019 * (depth - 0.4) ** 2), 0.0)
    noisy[rng.random(depth.shape) < 0.01] = 0.0
    mm = np.clip(np.rint(noisy * 1000), 0, 65535).astype(np.uint16)
    Rt = world_to_camera(poses[:, 0], poses[:, 1], area.floor_z + cam.height_m, poses[:, 2])
    c2w = np.stack([np.linalg.inv(np.vstack([m, [0, 0, 0, 1]])) for m in Rt])
    _write_scannet(tmp_path / "seq", out["rgb"], mm, c2w, cam.K())

    # The scenes stage of an rgbd area: fused mesh -> labelled points and mesh, as an unlabelled mesh.
    info = import_scene("rgbd", tmp_path / "seq", tmp_path / "scene", "Area_5", seed=1,
                        options={"up": "z", "voxel": 0.02})
    assert info["layout"] == "scannet" and info["n_frames"] == len(poses)
    plan = build_floorplan(tmp_path / "scene" / "points.parquet", None, FloorPlanParams())
    T = np.array(json.loads((tmp_path / "scene" / "import" / "frame.json").read_text())["transform"])
    r = floorplan_agreement(orig, plan, b_to_a=np.linalg.inv(T))
    assert r["iou"] >= 0.9, r
    print(f"rgbd round trip: free-space IoU {r['iou']:.3f} against the original plan")

    fused = load_mesh(tmp_path / "scene" / "import" / "mesh.ply", tmp_path / "scene" / "import" / "mesh_labels.parquet")
    Ti = np.linalg.inv(T)
    v = fused.vertices.astype(np.float64) @ Ti[:3, :3].T + Ti[:3, 3]  # back into the captured frame
    back = Renderer(LabelledMesh(v, fused.triangles, fused.vertex_colors, fused.face_cls, fused.face_instance,
                                 fused.face_room), cam, nthreads=2, floor_z=area.floor_z).render(poses, ("depth",))["depth"]
    both = (back > 0) & (mm > 0)
    assert both.sum() >= 0.95 * (mm > 0).sum()
    err = np.abs(back[both] - mm[both] / 1000.0)
    print(f"rgbd round trip: depth rendered back, median error {np.median(err) * 100:.2f} cm")
    assert np.median(err) <= 0.02, np.median(err)
