"""RGB-D sequences as a scene source: colour + depth frames with camera poses and intrinsics,
fused by Open3D's TSDF integration into a coloured mesh, then treated as an unlabelled mesh
(up axis, floor and ceiling found, faces labelled by height; see :mod:`.unlabelled`).

Layouts read (``layout="auto"`` picks by the files present):

* ``scannet``: ScanNet's exported frames (the SensReader ``--export`` layout):
  ``color/<k>.jpg|png``, ``depth/<k>.png`` (uint16 millimetres), ``pose/<k>.txt`` (4x4
  camera-to-world), ``intrinsic/intrinsic_depth.txt`` (4x4, ``fx 0 cx; 0 fy cy``). Colour
  images of another size than the depth are resized to it (ScanNet's colour is 1296x968, its
  depth 640x480; the intrinsics used are the depth camera's).
* ``7scenes``: Microsoft 7-Scenes ``seq-XX/frame-<k>.color.png``, ``frame-<k>.depth.png``
  (uint16 mm, 65535 = no depth), ``frame-<k>.pose.txt`` (4x4 camera-to-world); the
  intrinsics are the dataset's (585 px focal length, 640x480, principal point at the
  centre) unless ``intrinsic.txt`` (3x3 or 4x4) lies beside the frames.
* ``tum``: TUM RGB-D ``rgb.txt`` / ``depth.txt`` (``timestamp path``), ``groundtruth.txt``
  (``timestamp tx ty tz qx qy qz qw``, camera-to-world), depth PNGs in 1/5000 m; frames are
  associated by nearest timestamps (within 20 ms, as the TUM tools do); intrinsics from
  ``intrinsic.txt`` beside them, else the Freiburg 1 defaults (517.3, 516.5, 318.6, 255.3).

Depth beyond ``depth_trunc`` metres and zero depth are ignored. Frames are integrated in
file order (deterministic on one machine; Open3D's integration is multi-threaded and its
mesh is not guaranteed byte-identical across machines).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

LAYOUTS = ("scannet", "7scenes", "tum")
SEVEN_SCENES_K = np.array([[585.0, 0.0, 320.0], [0.0, 585.0, 240.0], [0.0, 0.0, 1.0]])
TUM_FR1_K = np.array([[517.3, 0.0, 318.6], [0.0, 516.5, 255.3], [0.0, 0.0, 1.0]])


class RgbdError(ValueError):
    """An RGB-D sequence that cannot be read; the message names the file and what was expected."""


@dataclass
class Frame:
    color: Path
    depth: Path
    pose: np.ndarray  # 4x4 camera-to-world


@dataclass
class Sequence:
    layout: str
    frames: list[Frame]
    K: np.ndarray  # 3x3 of the depth camera
    depth_scale: float  # depth PNG units per metre


def _matrix(path: Path, shape=(4, 4)) -> np.ndarray:
    try:
        m = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as e:
        raise RgbdError(f"{path}: not a matrix of numbers ({e})") from None
    if m.shape == (4, 4) and shape == (3, 3):
        m = m[:3, :3]
    if m.shape != shape:
        raise RgbdError(f"{path}: a {m.shape[0]}x{m.shape[1]} matrix; expected {shape[0]}x{shape[1]}")
    if not np.isfinite(m).all():
        raise RgbdError(f"{path}: NaN or infinite entries (ScanNet marks frames without tracking so); "
                        "remove the frame or its pose")
    return m


def detect_layout(root: Path) -> str:
    if (root / "pose").is_dir() and (root / "depth").is_dir():
        return "scannet"
    if (root / "depth.txt").is_file() and (root / "rgb.txt").is_file():
        return "tum"
    if list(root.glob("frame-*.pose.txt")) or list(root.glob("seq-*/frame-*.pose.txt")):
        return "7scenes"
    raise RgbdError(
        f"{root}: no RGB-D layout recognised; expected ScanNet exported frames (color/, depth/, pose/, "
        "intrinsic/), 7-Scenes (frame-<k>.color.png, .depth.png, .pose.txt) or TUM RGB-D "
        "(rgb.txt, depth.txt, groundtruth.txt)"
    )


def _key(p: Path) -> tuple:
    stem = p.name.split(".")[0]
    digits = "".join(ch for ch in stem if ch.isdigit())
    return (int(digits) if digits else -1, stem)


def _scannet(root: Path) -> Sequence:
    Kp = root / "intrinsic" / "intrinsic_depth.txt"
    if not Kp.is_file():
        raise RgbdError(f"{Kp}: missing; ScanNet's exported frames carry the depth intrinsics there")
    K = _matrix(Kp, (3, 3))
    frames = []
    for dp in sorted((root / "depth").glob("*.png"), key=_key):
        k = dp.stem
        cp = next((root / "color" / f"{k}{e}" for e in (".jpg", ".png") if (root / "color" / f"{k}{e}").is_file()), None)
        pp = root / "pose" / f"{k}.txt"
        if cp is None or not pp.is_file():
            raise RgbdError(f"{dp}: no colour image color/{k}.jpg|png or pose pose/{k}.txt beside it")
        frames.append(Frame(cp, dp, _matrix(pp)))
    return Sequence("scannet", frames, K, 1000.0)


def _seven_scenes(root: Path) -> Sequence:
    poses = sorted(root.glob("frame-*.pose.txt"), key=_key) or sorted(root.glob("seq-*/frame-*.pose.txt"))
    Kp = root / "intrinsic.txt"
    K = _matrix(Kp, (3, 3)) if Kp.is_file() else SEVEN_SCENES_K
    frames = []
    for pp in poses:
        base = pp.name[: -len(".pose.txt")]
        cp, dp = pp.parent / f"{base}.color.png", pp.parent / f"{base}.depth.png"
        if not cp.is_file() or not dp.is_file():
            raise RgbdError(f"{pp}: no {cp.name} / {dp.name} beside it")
        frames.append(Frame(cp, dp, _matrix(pp)))
    return Sequence("7scenes", frames, K, 1000.0)


def _tum_list(path: Path) -> list[tuple[float, list[str]]]:
    out = []
    for i, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        f = line.split()
        try:
            out.append((float(f[0]), f[1:]))
        except (ValueError, IndexError):
            raise RgbdError(f"{path}:{i}: {line[:80]!r}; expected 'timestamp value ...'") from None
    return out


def _quat_pose(v: list[str], where: str) -> np.ndarray:
    try:
        tx, ty, tz, qx, qy, qz, qw = (float(a) for a in v[:7])
    except ValueError:
        raise RgbdError(f"{where}: expected 'timestamp tx ty tz qx qy qz qw'") from None
    q = np.array([qw, qx, qy, qz])
    n = np.linalg.norm(q)
    if not np.isfinite(q).all() or n == 0:
        raise RgbdError(f"{where}: quaternion {v[3:7]} is not a rotation")
    w, x, y, z = q / n
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = [tx, ty, tz]
    return T


def _tum(root: Path, max_dt: float = 0.02) -> Sequence:
    rgb, depth = _tum_list(root / "rgb.txt"), _tum_list(root / "depth.txt")
    gt_path = root / "groundtruth.txt"
    if not gt_path.is_file():
        raise RgbdError(f"{gt_path}: missing; TUM RGB-D poses come from groundtruth.txt")
    gt = _tum_list(gt_path)
    Kp = root / "intrinsic.txt"
    K = _matrix(Kp, (3, 3)) if Kp.is_file() else TUM_FR1_K
    rt = np.array([t for t, _ in rgb])
    gtt = np.array([t for t, _ in gt])
    frames = []
    for t, (dpath, *_) in depth:
        i = int(np.argmin(np.abs(rt - t))) if len(rt) else -1
        j = int(np.argmin(np.abs(gtt - t))) if len(gtt) else -1
        if i < 0 or j < 0 or abs(rt[i] - t) > max_dt or abs(gtt[j] - t) > max_dt:
            continue
        frames.append(Frame(root / rgb[i][1][0], root / dpath, _quat_pose(gt[j][1], f"{gt_path} (t = {gtt[j]})")))
    return Sequence("tum", frames, K, 5000.0)


def read_sequence(root: str | os.PathLike, layout: str = "auto") -> Sequence:
    root = Path(root)
    if not root.is_dir():
        raise RgbdError(f"{root}: not a folder; expected an RGB-D sequence ({', '.join(LAYOUTS)} layout)")
    layout = detect_layout(root) if layout == "auto" else layout
    if layout not in LAYOUTS:
        raise RgbdError(f"layout = {layout!r}: expected auto or one of {', '.join(LAYOUTS)}")
    seq = {"scannet": _scannet, "7scenes": _seven_scenes, "tum": _tum}[layout](root)
    if not seq.frames:
        raise RgbdError(f"{root}: no frames with colour, depth and pose found ({layout} layout)")
    return seq


def sequence_files(root: str | os.PathLike, layout: str = "auto") -> list[str]:
    """Every file a sequence is read from (the workflow's rule input); the folder when unreadable."""
    try:
        seq = read_sequence(root, layout)
    except (RgbdError, OSError):
        return [str(root)]
    root = Path(root)
    extra = [p for p in (root / "intrinsic" / "intrinsic_depth.txt", root / "intrinsic.txt", root / "rgb.txt",
                         root / "depth.txt", root / "groundtruth.txt") if p.is_file()]
    out = [str(p) for p in extra]
    for f in seq.frames:
        out += [str(f.color), str(f.depth)]
    if seq.layout == "scannet":
        out += [str(root / "pose" / f"{f.depth.stem}.txt") for f in seq.frames]
    elif seq.layout == "7scenes":
        out += [str(f.depth).replace(".depth.png", ".pose.txt") for f in seq.frames]
    return sorted(set(out))


def fuse(seq: Sequence, voxel: float = 0.03, depth_trunc: float = 6.0, weight_threshold: float = 1.0):
    """TSDF-fuse a sequence with Open3D's voxel block grid (``open3d.t``): (vertices (N, 3)
    float64, triangles (M, 3), colours (N, 3) uint8). ``weight_threshold``: observations a voxel
    needs to be on the surface."""
    import cv2
    import open3d as o3d
    import open3d.core as o3c

    dev = o3c.Device("CPU:0")
    vbg = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight", "color"),
        attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
        attr_channels=((1), (1), (3)),
        voxel_size=float(voxel),
        block_resolution=8,
        block_count=20000,
        device=dev,
    )
    K = o3c.Tensor(np.asarray(seq.K, np.float64), o3c.float64)
    for f in seq.frames:
        depth = cv2.imread(str(f.depth), cv2.IMREAD_UNCHANGED)
        color = cv2.imread(str(f.color), cv2.IMREAD_COLOR)
        if depth is None or color is None:
            raise RgbdError(f"{f.depth if depth is None else f.color}: not a readable image")
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise RgbdError(f"{f.depth}: {depth.dtype} image with {depth.ndim} dims; expected 16-bit single-channel depth")
        if seq.layout == "7scenes":
            depth = np.where(depth == 65535, 0, depth).astype(np.uint16)
        h, w = depth.shape
        if color.shape[:2] != (h, w):
            color = cv2.resize(color, (w, h), interpolation=cv2.INTER_AREA)
        color = np.ascontiguousarray(color[:, :, ::-1])
        if not np.isfinite(f.pose).all():
            raise RgbdError(f"{f.depth}: the pose of this frame is not finite")
        d = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(depth)))
        c = o3d.t.geometry.Image(o3c.Tensor(color))
        ext = o3c.Tensor(np.linalg.inv(f.pose), o3c.float64)  # world to camera
        blocks = vbg.compute_unique_block_coordinates(d, K, ext, float(seq.depth_scale), float(depth_trunc))
        vbg.integrate(blocks, d, c, K, K, ext, float(seq.depth_scale), float(depth_trunc))
    mesh = vbg.extract_triangle_mesh(weight_threshold=float(weight_threshold))
    if mesh.triangle.indices.shape[0] == 0:
        raise RgbdError("TSDF fusion produced no surface: check the depth scale, the poses (camera-to-world) and "
                        "the intrinsics")
    v = mesh.vertex.positions.numpy().astype(np.float64)
    t = mesh.triangle.indices.numpy().astype(np.int64)
    col = mesh.vertex.colors.numpy().astype(np.float64)
    if col.max() <= 1.0 + 1e-6:
        col = col * 255.0
    return _canonical(v, t, np.clip(np.rint(col), 0, 255).astype(np.uint8))


def _canonical(v: np.ndarray, t: np.ndarray, c: np.ndarray):
    """Vertices and faces in a fixed order (the voxel block grid's hash map hands them out in
    thread order), so that what is sampled from the mesh does not change from run to run."""
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0]))
    rank = np.empty(len(v), np.int64)
    rank[order] = np.arange(len(v))
    t = rank[t]
    # Each face starting at its smallest vertex (orientation kept), faces sorted.
    k = np.argmin(t, axis=1)
    t = np.stack([t[np.arange(len(t)), k], t[np.arange(len(t)), (k + 1) % 3], t[np.arange(len(t)), (k + 2) % 3]], 1)
    t = t[np.lexsort((t[:, 2], t[:, 1], t[:, 0]))]
    return v[order], t, c[order]


def rgbd_to_scene(root, out_dir, layout: str = "auto", voxel: float = 0.03, depth_trunc: float = 6.0,
                  seed: int = 0, **kw) -> dict:
    """The scenes stage for an RGB-D sequence: fuse, then as an unlabelled mesh (points.parquet,
    rooms.csv, frame.json, mesh.ply + mesh_labels.parquet in ``out_dir``)."""
    from .unlabelled import Scan, unlabelled_to_scene

    seq = read_sequence(root, layout)
    v, t, c = fuse(seq, voxel=voxel, depth_trunc=depth_trunc)
    log.info("%s: %d frames (%s layout) fused into %d vertices, %d faces", root, len(seq.frames), seq.layout,
             len(v), len(t))
    info = unlabelled_to_scene(root, out_dir, seed=seed, scan=Scan(v, c, t, Path(root).name), **kw)
    info.update({"layout": seq.layout, "n_frames": len(seq.frames), "voxel": voxel})
    return info
