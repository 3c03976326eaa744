"""Unlabelled scans: point clouds or meshes with no classes, turned into the usual point table.

Inputs: point clouds (PLY or PCD through open3d; ``.xyz`` / ``.xyzrgb`` / ``.txt`` / ``.pts`` /
``.csv`` text, ``x y z [r g b]`` per line, read by pyarrow's CSV reader) or meshes (PLY with
faces, OBJ), which are sampled on their surface.

What :func:`load_unlabelled` does, deterministically (numpy RANSAC with a seeded generator):

1. **Up axis.** Large planes are extracted greedily by RANSAC on a voxel-downsampled copy;
   the largest plane and the largest plane perpendicular to it give three Manhattan axes.
   With ``up`` given (``"z"``, ``"-y"``, a vector: a rough hint) the axis nearest to it is
   used; with ``up="auto"`` the axis along which the scan is thinnest (storey height is
   smaller than a floor's width), with its sign chosen so that more points (furniture) sit
   just above the floor than just below the ceiling. A scan with no second plane uses the
   largest plane's normal.
2. **Floor.** After rotating that axis onto +z, the floor is the lowest large horizontal
   plane (RANSAC inliers at least ``large_plane_fraction`` of the largest horizontal
   plane's); its normal is refined by a least-squares fit to its inliers and the final
   rotation makes it exactly +z. The ceiling is the highest large horizontal plane at least
   1.5 m above the floor (else the 99.5th percentile of z).
3. **Labels.** ``floor`` within ``floor_tolerance`` of the floor height, ``ceiling`` within
   ``ceiling_tolerance`` of the ceiling height or above, ``clutter`` for the rest, so the
   usual obstacle band (floor + epsilon .. floor + robot height) of the floor-plan builder
   works. Instances and rooms are 0 (rooms.csv has no rows).
4. **Transform.** ``p_out = R p_in + t`` (4x4 in the result): the minimal rotation taking
   the up axis to +z (so the x-y frame keeps its yaw) and a shift putting the floor at z = 0
   (``floor_at_zero``).

Renders need a mesh: a mesh input is transformed and labelled by the same rule
(:func:`label_mesh_by_height`); for a point cloud :func:`reconstruct_mesh` offers open3d's
Poisson or ball-pivoting surface reconstruction (good enough for depth and semantic renders
of walls and floors, blobby on thin furniture; Poisson is multi-threaded in open3d and its
output is not guaranteed byte-identical across machines).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..classes import CLASS_COLORS, CLASS_ID
from ..mesh import LabelledMesh

log = logging.getLogger(__name__)

TEXT_SUFFIXES = (".xyz", ".xyzrgb", ".txt", ".pts", ".csv", ".xyzn")
AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


class UnlabelledError(ValueError):
    """A scan that cannot be read or oriented; the message names the file and the fix."""


# ----------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------


@dataclass
class Scan:
    xyz: np.ndarray  # (N, 3) float64
    rgb: np.ndarray | None  # (N, 3) uint8
    triangles: np.ndarray | None = None  # (M, 3) int64 when the source is a mesh
    source: str = ""


def _ply_has_faces(path: Path) -> bool:
    with open(path, "rb") as f:
        head = f.read(4096)
    end = head.find(b"end_header")
    for line in head[: end if end >= 0 else len(head)].splitlines():
        parts = line.split()
        if parts[:2] == [b"element", b"face"] and len(parts) > 2 and int(parts[2]) > 0:
            return True
    return False


_COMMA_DECIMAL = __import__("re").compile(rb"^[+-]?\d+,\d+$")


def _check_comma_decimals(path: Path, lines: list[bytes]) -> None:
    """'2,5478 0,8094 0,0000' (blank-separated numbers with decimal commas) is an error, not
    extra columns; a comma-separated file without blanks is CSV."""
    for i, ln in enumerate(lines[:50]):
        fields = ln.replace(b"\t", b" ").split()
        if len(fields) >= 3 and sum(bool(_COMMA_DECIMAL.match(f)) for f in fields[:3]) >= 2:
            raise UnlabelledError(
                f"{path}: line {i + 1} {ln[:80].decode(errors='replace')!r} uses decimal commas; expected "
                "'x y z [r g b]' with decimal points. Convert the file first, e.g. sed 's/,/./g' (the fields are "
                "separated by blanks, so no comma is a separator)"
            )


def _read_text_points(path: Path) -> Scan:
    import pyarrow as pa
    import pyarrow.csv as pcsv

    with open(path, "rb") as f:
        head = f.read(65536)
    lines = [ln for ln in head.splitlines() if ln.strip()]
    if not lines:
        raise UnlabelledError(f"{path}: empty point file; expected 'x y z [r g b]' per line")
    first = lines[0]
    _check_comma_decimals(path, lines)
    delim = "," if b"," in first else " "
    skip = 0
    try:
        [float(v) for v in first.replace(b",", b" ").split()]
    except ValueError:
        skip = 1  # a header line
        first = lines[1] if len(lines) > 1 else b""
    k = len(first.replace(b",", b" ").split())
    if k < 3:
        raise UnlabelledError(f"{path}: line {skip + 1} has {k} values; expected 'x y z [r g b]'")
    names = [f"c{i}" for i in range(k)]
    try:
        t = pcsv.read_csv(
            path,
            read_options=pcsv.ReadOptions(column_names=names, skip_rows=skip, block_size=16 << 20),
            parse_options=pcsv.ParseOptions(delimiter=delim, ignore_empty_lines=True),
            convert_options=pcsv.ConvertOptions(column_types={n: pa.float64() for n in names}),
        )
        arr = np.stack([t.column(i).to_numpy(zero_copy_only=False) for i in range(k)], axis=1)
    except (pa.ArrowInvalid, ValueError):
        import pandas as pd

        try:
            arr = pd.read_csv(path, sep=r"[\s,]+", header=None, skiprows=skip, engine="python").to_numpy(np.float64)
        except Exception as e:
            raise UnlabelledError(f"{path}: cannot read as 'x y z [r g b]' text ({e}); fix the bad line") from None
    if not np.isfinite(arr[:, :3]).all():
        bad = int(np.flatnonzero(~np.isfinite(arr[:, :3]).all(axis=1))[0])
        raise UnlabelledError(f"{path}: line {bad + 1 + skip}: coordinate is not a finite number")
    rgb = None
    if k >= 6:
        c = arr[:, 3:6]
        rgb = np.clip(np.rint(c * 255 if c.max() <= 1.0 else c), 0, 255).astype(np.uint8)
    return Scan(arr[:, :3].copy(), rgb, None, path.name)


def _check_finite(scan: Scan, path: Path) -> Scan:
    """Non-finite coordinates are an error naming the vertex / point (before they overflow later)."""
    bad = ~np.isfinite(scan.xyz).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        what = "vertex" if scan.triangles is not None else "point"
        raise UnlabelledError(
            f"{path}: {what} {i} (0-based, in file order) is {scan.xyz[i].tolist()}: {int(bad.sum())} {what}(s) with "
            f"NaN or infinite coordinates; expected finite metres. Remove them before importing (e.g. open3d's "
            "remove_non_finite_points() for a point cloud; for a mesh, also the faces that use them)"
        )
    return scan


def read_scan(path: str | os.PathLike) -> Scan:
    """Points (and triangles, for a mesh) of a PLY / PCD / OBJ / xyz-text scan, in its own frame."""
    path = Path(path)
    return _check_finite(_read_scan(path), path)


def _read_scan(path: Path) -> Scan:
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: scan file missing")
    suf = path.suffix.lower()
    if suf == ".obj":
        from .stanford2d3ds import parse_obj

        raw = parse_obj(path)
        rgb = None
        if raw.colors is not None and not np.isnan(raw.colors).any():
            rgb = np.clip(np.rint(raw.colors * 255), 0, 255).astype(np.uint8)
        return Scan(raw.vertices, rgb, raw.triangles, path.name)
    if suf == ".ply" and _ply_has_faces(path):
        m = o3d.io.read_triangle_mesh(str(path))
        v = np.asarray(m.vertices, np.float64)
        rgb = (
            np.clip(np.rint(np.asarray(m.vertex_colors) * 255), 0, 255).astype(np.uint8)
            if m.has_vertex_colors()
            else None
        )
        return Scan(v, rgb, np.asarray(m.triangles, np.int64), path.name)
    if suf in (".ply", ".pcd"):
        pc = o3d.io.read_point_cloud(str(path), remove_nan_points=False, remove_infinite_points=False)
        v = np.asarray(pc.points, np.float64)
        if len(v) == 0:
            raise UnlabelledError(f"{path}: no points read (is it a valid {suf[1:].upper()} file?)")
        rgb = np.clip(np.rint(np.asarray(pc.colors) * 255), 0, 255).astype(np.uint8) if pc.has_colors() else None
        return Scan(v, rgb, None, path.name)
    if suf in TEXT_SUFFIXES:
        return _read_text_points(path)
    raise UnlabelledError(
        f"{path}: unknown scan format {suf!r}; expected .ply, .pcd, .obj or text ({', '.join(TEXT_SUFFIXES)})"
    )


# ----------------------------------------------------------------------------------------
# Geometry
# ----------------------------------------------------------------------------------------


def voxel_downsample(xyz: np.ndarray, voxel: float) -> np.ndarray:
    """One point (the first, in input order) per occupied voxel; deterministic."""
    if len(xyz) == 0:
        return xyz
    q = np.floor((xyz - xyz.min(axis=0)) / voxel).astype(np.int64)
    dims = q.max(axis=0) + 1
    key = (q[:, 0] * dims[1] + q[:, 1]) * dims[2] + q[:, 2]
    _, first = np.unique(key, return_index=True)
    return xyz[np.sort(first)]


def fit_plane(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (unit normal n, offset d with n.p + d = 0) through points."""
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[-1]
    return n, -float(n @ c)


def ransac_plane(p: np.ndarray, threshold: float, iterations: int, rng: np.random.Generator, sample: int = 20000):
    """Best plane by RANSAC (scored on a subsample), refined by least squares on its inliers.

    Returns (normal, d, inlier mask over ``p``).
    """
    s = p if len(p) <= sample else p[rng.choice(len(p), sample, replace=False)]
    idx = rng.integers(0, len(s), size=(iterations, 3))
    a, b, c = s[idx[:, 0]], s[idx[:, 1]], s[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n = n[ok] / norm[ok, None]
    d = -(n * a[ok]).sum(axis=1)
    best, best_count = 0, -1
    for i in range(0, len(n), 64):
        cnt = (np.abs(s @ n[i : i + 64].T + d[i : i + 64]) < threshold).sum(axis=0)
        j = int(np.argmax(cnt))
        if cnt[j] > best_count:
            best, best_count = i + j, int(cnt[j])
    nn, dd = n[best], float(d[best])
    for _ in range(2):
        inl = np.abs(p @ nn + dd) < threshold
        if inl.sum() < 3:
            break
        nn, dd = fit_plane(p[inl])
    inl = np.abs(p @ nn + dd) < threshold
    return nn, dd, inl


def extract_planes(
    p: np.ndarray, threshold: float, rng, max_planes: int = 10, min_fraction: float = 0.02, iterations: int = 400
):
    """Greedy RANSAC planes: [(normal, d, n_inliers, inlier points)], largest first-found first."""
    planes = []
    rest = p
    n0 = len(p)
    for _ in range(max_planes):
        if len(rest) < max(30, min_fraction * n0):
            break
        n, d, inl = ransac_plane(rest, threshold, iterations, rng)
        k = int(inl.sum())
        if k < min_fraction * n0:
            break
        planes.append((n, d, k, rest[inl]))
        rest = rest[~inl]
    return planes


def rotation_to_z(u: np.ndarray) -> np.ndarray:
    """The minimal rotation taking unit vector ``u`` onto +z (Rodrigues)."""
    u = np.asarray(u, np.float64)
    u = u / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(u, z)
    s = np.linalg.norm(v)
    c = float(u @ z)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _parse_up(up) -> np.ndarray | None:
    if up is None or (isinstance(up, str) and up == "auto"):
        return None
    if isinstance(up, str):
        sign = -1.0 if up.startswith("-") else 1.0
        key = up.lstrip("+-").lower()
        if key not in AXES:
            raise UnlabelledError(f"up = {up!r}: expected 'auto', an axis ('x', '-y', 'z', ...) or a 3-vector")
        return sign * np.asarray(AXES[key], np.float64)
    v = np.asarray(up, np.float64).reshape(-1)
    if v.shape != (3,) or not np.isfinite(v).all() or np.linalg.norm(v) == 0:
        raise UnlabelledError(f"up = {up!r}: expected a non-zero 3-vector")
    return v / np.linalg.norm(v)


@dataclass
class Frame:
    transform: np.ndarray  # 4x4, p_out = R p_in + t
    floor_z: float  # in the output frame
    ceiling_z: float | None
    up_in_source: np.ndarray  # the up axis in source coordinates
    info: dict[str, Any] = field(default_factory=dict)


def detect_frame(
    xyz: np.ndarray,
    up="auto",
    voxel: float = 0.05,
    plane_threshold: float = 0.03,
    large_plane_fraction: float = 0.25,
    floor_at_zero: bool = True,
    seed: int = 0,
) -> Frame:
    """Find the up axis, the floor and the ceiling of a scan (see the module docstring)."""
    rng = np.random.default_rng(seed)
    xyz = np.asarray(xyz, np.float64)
    if len(xyz) < 100:
        raise UnlabelledError(f"scan has {len(xyz)} points; need at least 100 to find the floor")
    down = voxel_downsample(xyz, voxel)
    planes = extract_planes(down, plane_threshold, rng)
    if not planes:
        raise UnlabelledError(
            "no plane found in the scan (expected a floor); check the units (metres) and plane_threshold"
        )
    hint = _parse_up(up)
    n1 = planes[0][0]
    perp = [p for p in planes[1:] if abs(p[0] @ n1) < 0.2]
    if perp:
        n2 = perp[0][0] - (perp[0][0] @ n1) * n1
        n2 /= np.linalg.norm(n2)
        axes = [n1, n2, np.cross(n1, n2)]
    else:
        axes = [n1]
    if hint is not None:
        u = max(axes, key=lambda a: abs(a @ hint))
        u = u if u @ hint >= 0 else -u
        how = "hint"
    else:
        ext = [np.subtract(*np.percentile(down @ a, [99, 1])) for a in axes]
        u = axes[int(np.argmin(ext))]
        h = down @ u
        lo, hi = np.percentile(h, [1, 99])
        near_lo = np.count_nonzero((h > lo + 0.15) & (h < lo + 1.0))
        near_hi = np.count_nonzero((h < hi - 0.15) & (h > hi - 1.0))
        if near_hi > near_lo:
            u = -u
        how = "auto"
    R0 = rotation_to_z(u)
    # Horizontal planes in the rotated frame; the floor is the lowest large one.
    horiz = []
    for n, d, k, pts in planes:
        nz = R0 @ n
        if abs(nz[2]) > np.cos(np.radians(10)):
            horiz.append((float(np.median((pts @ R0.T)[:, 2])), k, pts))
    if not horiz:
        raise UnlabelledError(
            "no horizontal plane found after orienting the scan; pass up='z' (or the scan's up axis) explicitly"
        )
    kmax = max(k for _, k, _ in horiz)
    large = sorted([hp for hp in horiz if hp[1] >= large_plane_fraction * kmax], key=lambda hp: hp[0])
    floor_h, _, floor_pts = large[0]
    # Refine the floor normal on the full-resolution points near it.
    rot = xyz @ R0.T
    near = np.abs(rot[:, 2] - floor_h) < plane_threshold
    nf, _ = fit_plane(rot[near])
    if nf[2] < 0:
        nf = -nf
    R = rotation_to_z(nf) @ R0
    z = xyz @ R[2]
    floor_z = float(np.median(z[np.abs(z - (z[near].mean())) < plane_threshold]))
    ceiling_z = None
    cands = [hp for hp in large[1:] if hp[0] - floor_h > 1.5]
    if cands:
        ch = cands[-1][0]
        near_c = np.abs((xyz @ R0.T)[:, 2] - ch) < plane_threshold
        ceiling_z = float(np.median(z[near_c]))
    else:
        zz = np.percentile(z, 99.5)
        if zz - floor_z > 1.5:
            ceiling_z = float(zz)
    t = np.zeros(3)
    if floor_at_zero:
        t[2] = -floor_z
        if ceiling_z is not None:
            ceiling_z -= floor_z
        floor_z = 0.0
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    info = {
        "up_method": how,
        "n_planes": len(planes),
        "n_horizontal_planes": len(horiz),
        "tilt_deg": float(np.degrees(np.arccos(np.clip(R[2] @ np.array([0, 0, 1.0]), -1, 1)))),
    }
    return Frame(T, floor_z, ceiling_z, R[2].copy(), info)


def apply_transform(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    return np.asarray(xyz, np.float64) @ T[:3, :3].T + T[:3, 3]


def label_by_height(
    z: np.ndarray, floor_z: float, ceiling_z: float | None, floor_tolerance: float, ceiling_tolerance: float
) -> np.ndarray:
    cls = np.full(len(z), CLASS_ID["clutter"], np.uint8)
    cls[np.abs(z - floor_z) <= floor_tolerance] = CLASS_ID["floor"]
    if ceiling_z is not None:
        cls[z >= ceiling_z - ceiling_tolerance] = CLASS_ID["ceiling"]
    return cls


def label_mesh_by_height(
    mesh_vertices, triangles, frame: Frame, floor_tolerance=0.05, ceiling_tolerance=0.05, rgb=None
) -> LabelledMesh:
    """A source mesh in the detected frame, each face labelled by its centroid height."""
    v = np.asarray(mesh_vertices, np.float64)
    t = np.asarray(triangles, np.int64)
    cz = v[t].mean(axis=1)[:, 2]
    cls = label_by_height(cz, frame.floor_z, frame.ceiling_z, floor_tolerance, ceiling_tolerance)
    if rgb is None:
        pal = np.asarray(CLASS_COLORS, np.uint8)
        rgb = np.zeros((len(v), 3), np.uint8)
        rgb[t.ravel()] = pal[np.repeat(cls, 3)]
    return LabelledMesh(v, t, rgb, cls, np.zeros(len(t)), np.zeros(len(t)))


# ----------------------------------------------------------------------------------------
# The loader
# ----------------------------------------------------------------------------------------


def load_unlabelled(
    path: str | os.PathLike,
    up="auto",
    voxel: float = 0.05,
    plane_threshold: float = 0.03,
    floor_tolerance: float = 0.05,
    ceiling_tolerance: float = 0.05,
    floor_at_zero: bool = True,
    mesh_density_per_m2: float = 2500.0,
    seed: int = 0,
    scan: "Scan | None" = None,
):
    """An unlabelled scan as a point table in a z-up frame with floor/ceiling/clutter labels.

    Returns ``(table, frame, mesh)``: the pyarrow point table (points.parquet columns), the
    :class:`Frame` (``frame.transform`` is the 4x4 applied to the source coordinates) and,
    when the source is a mesh, that mesh in the new frame with per-face labels (else None).
    """
    import pyarrow as pa

    from .stanford2d3ds import sample_mesh_points

    from .frame import origin_of

    scan = read_scan(path) if scan is None else _check_finite(scan, Path(path))
    # Georeferenced scans (UTM-like 5e5 / 5e6 m): re-centred in float64 before anything is float32.
    origin = np.asarray(origin_of(scan.xyz), np.float64)
    if origin.any():
        scan.xyz = scan.xyz - origin[None, :]
    mesh = None
    if scan.triangles is not None:
        if len(scan.triangles) == 0:
            raise UnlabelledError(f"{path}: mesh has no faces")
        src = LabelledMesh(
            scan.xyz,
            scan.triangles,
            scan.rgb if scan.rgb is not None else np.full((len(scan.xyz), 3), 128),
            np.full(len(scan.triangles), CLASS_ID["clutter"]),
            np.zeros(len(scan.triangles)),
            np.zeros(len(scan.triangles)),
        )
        pts = sample_mesh_points(src, mesh_density_per_m2, seed, where="scenes.per_area.<area>.density")
        xyz = np.stack([pts.column(k).to_numpy().astype(np.float64) for k in "xyz"], axis=1)
        rgb = np.stack([pts.column(k).to_numpy() for k in "rgb"], axis=1) if scan.rgb is not None else None
    else:
        xyz, rgb = scan.xyz, scan.rgb
    frame = detect_frame(
        xyz, up=up, voxel=voxel, plane_threshold=plane_threshold, floor_at_zero=floor_at_zero, seed=seed
    )
    out = apply_transform(frame.transform, xyz)
    cls = label_by_height(out[:, 2], frame.floor_z, frame.ceiling_z, floor_tolerance, ceiling_tolerance)
    if rgb is None:
        rgb = np.asarray(CLASS_COLORS, np.uint8)[cls]
    if scan.triangles is not None:
        mesh = label_mesh_by_height(
            apply_transform(frame.transform, scan.xyz),
            scan.triangles,
            frame,
            floor_tolerance,
            ceiling_tolerance,
            scan.rgb,
        )
    n = len(out)
    table = pa.table(
        {
            "x": pa.array(out[:, 0].astype(np.float32)),
            "y": pa.array(out[:, 1].astype(np.float32)),
            "z": pa.array(out[:, 2].astype(np.float32)),
            "r": pa.array(rgb[:, 0].astype(np.uint8)),
            "g": pa.array(rgb[:, 1].astype(np.uint8)),
            "b": pa.array(rgb[:, 2].astype(np.uint8)),
            "cls": pa.array(cls),
            "instance": pa.array(np.zeros(n, np.int32)),
            "room": pa.array(np.zeros(n, np.int32)),
        }
    )
    frame.info.update({"source": Path(path).name, "n_points": n, "n_floor": int((cls == CLASS_ID["floor"]).sum())})
    if origin.any():
        # frame.transform maps the source's own coordinates: p_out = R (p - origin) + t.
        S = np.eye(4)
        S[:3, 3] = -origin
        frame.transform = frame.transform @ S
    frame.info["world_origin"] = origin.tolist()
    return table, frame, mesh


def unlabelled_to_scene(
    path: str | os.PathLike,
    out_dir: str | os.PathLike,
    reconstruct: str | None = None,
    seed: int = 0,
    **kw,
) -> dict:
    """The scenes stage for an unlabelled scan: ``points.parquet``, ``rooms.csv`` (no rows),
    ``frame.json`` (the transform and heights) and, when the source is a mesh or
    ``reconstruct`` is ``"poisson"`` / ``"ball_pivoting"``, ``mesh.ply`` + ``mesh_labels.parquet``.
    Without a mesh, renders cannot run for this scene (the floor plan and trajectories can)."""
    from ..artifacts import write_json_atomic, write_text_atomic
    from ..mesh import save_mesh
    from .stanford2d3ds import write_points

    out_dir = Path(out_dir)
    table, frame, mesh = load_unlabelled(path, seed=seed, **kw)
    write_points(
        table,
        out_dir / "points.parquet",
        seed=seed,
        extra={"source": Path(path).name, "frame": frame.transform.tolist(), "world_origin": frame.info["world_origin"]},
    )
    write_text_atomic(out_dir / "rooms.csv", "id,name,type\n")
    if mesh is None and reconstruct:
        mesh = reconstruct_mesh(table, method=reconstruct)
    if mesh is not None:
        save_mesh(mesh, out_dir / "mesh.ply", out_dir / "mesh_labels.parquet")
    doc = {
        "transform": frame.transform.tolist(),
        "floor_z": frame.floor_z,
        "ceiling_z": frame.ceiling_z,
        "up_in_source": frame.up_in_source.tolist(),
        **frame.info,
        "mesh": mesh is not None,
    }
    write_json_atomic(out_dir / "frame.json", doc)
    return doc


# ----------------------------------------------------------------------------------------
# Surface reconstruction
# ----------------------------------------------------------------------------------------


def _columns(points) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    if hasattr(points, "column_names"):
        cols = points.column_names
        xyz = np.stack([points.column(k).to_numpy().astype(np.float64) for k in "xyz"], axis=1)
        rgb = np.stack([points.column(k).to_numpy() for k in "rgb"], axis=1) if "r" in cols else None
        cls = points.column("cls").to_numpy() if "cls" in cols else None
        return xyz, rgb, cls
    if isinstance(points, dict):
        xyz = np.stack([np.asarray(points[k], np.float64) for k in "xyz"], axis=1)
        rgb = np.stack([np.asarray(points[k]) for k in "rgb"], axis=1) if "r" in points else None
        return xyz, rgb, (np.asarray(points["cls"]) if "cls" in points else None)
    return np.asarray(points, np.float64).reshape(-1, 3), None, None


def orient_normals_indoors(p: np.ndarray, n: np.ndarray, floor_xy: np.ndarray, cell: float = 0.1) -> np.ndarray:
    """Flip normals to face the room they bound (fast, for indoor scans with a floor).

    Near-vertical normals point towards mid-height (floors up, ceilings down); the others
    point to the side where a step of ``cell`` lands above floor points (inside the room,
    not inside the wall), falling back to the direction of the floor points' centroid.
    """
    n = n.copy()
    zmid = 0.5 * (p[:, 2].min() + p[:, 2].max())
    vert = np.abs(n[:, 2]) > 0.7
    flip = vert & (n[:, 2] * (zmid - p[:, 2]) < 0)
    lo = floor_xy.min(axis=0) - 2 * cell
    q = np.floor((floor_xy - lo) / cell).astype(np.int64)
    shape = q.max(axis=0) + 3
    occ = np.zeros(shape, bool)
    occ[q[:, 0], q[:, 1]] = True

    def on_floor(xy):
        k = np.floor((xy - lo) / cell).astype(np.int64)
        ok = (k >= 0).all(axis=1) & (k[:, 0] < shape[0]) & (k[:, 1] < shape[1])
        out = np.zeros(len(xy), bool)
        out[ok] = occ[k[ok, 0], k[ok, 1]]
        return out

    h = ~vert
    fwd = on_floor(p[h, :2] + cell * n[h, :2])
    back = on_floor(p[h, :2] - cell * n[h, :2])
    c = floor_xy.mean(axis=0)
    towards_c = ((c - p[h, :2]) * n[h, :2]).sum(axis=1) >= 0
    keep = np.where(fwd != back, fwd, towards_c)
    flip[np.flatnonzero(h)[~keep]] = True
    n[flip] *= -1
    return n


def reconstruct_mesh(
    points,
    method: str = "poisson",
    depth: int = 8,
    voxel: float = 0.05,
    density_quantile: float = 0.05,
    orient: str = "auto",
) -> LabelledMesh:
    """A triangle mesh from points (a point table, a dict of columns or an (N, 3) array).

    ``poisson``: normals estimated (radius 3 voxels) and oriented (``orient="indoor"``:
    :func:`orient_normals_indoors`, fast, needs floor-labelled points; ``"tangent"``:
    open3d's consistent tangent-plane propagation, general but slow; ``"auto"`` picks indoor
    when floor points exist), open3d's screened Poisson at ``depth``, vertices in the lowest ``density_quantile`` of support
    removed, cropped to the points' bounding box. ``ball_pivoting``: radii 1.5 / 3 voxels.
    Each face takes the class (majority) and colour (mean) of the points in its centroid's
    voxel of side ``2 * voxel``, else of the nearest non-empty voxel found by growing the
    search; instances and rooms are 0.
    """
    import open3d as o3d

    if method not in ("poisson", "ball_pivoting"):
        raise ValueError(f"method = {method!r}: expected 'poisson' or 'ball_pivoting'")
    if orient not in ("auto", "indoor", "tangent"):
        raise ValueError(f"orient = {orient!r}: expected 'auto', 'indoor' or 'tangent'")
    xyz, rgb, cls = _columns(points)
    sel = voxel_downsample(xyz, voxel)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sel))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel, max_nn=30))
    if method == "poisson":
        has_floor = cls is not None and np.count_nonzero(cls == CLASS_ID["floor"]) >= 100
        if orient == "indoor" and not has_floor:
            raise UnlabelledError("orient='indoor' needs floor-labelled points (cls == floor); use orient='tangent'")
        if orient == "tangent" or not has_floor:
            pc.orient_normals_consistent_tangent_plane(12)
        else:
            nrm = orient_normals_indoors(sel, np.asarray(pc.normals), xyz[cls == CLASS_ID["floor"], :2])
            pc.normals = o3d.utility.Vector3dVector(nrm)
        m, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=depth, linear_fit=False)
        dens = np.asarray(dens)
        m.remove_vertices_by_mask(dens < np.quantile(dens, density_quantile))
        lo, hi = sel.min(axis=0) - voxel, sel.max(axis=0) + voxel
        m = m.crop(o3d.geometry.AxisAlignedBoundingBox(lo, hi))
    else:
        m = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
            pc, o3d.utility.DoubleVector([1.5 * voxel, 3 * voxel])
        )
    m.remove_unreferenced_vertices()
    v = np.asarray(m.vertices, np.float64)
    t = np.asarray(m.triangles, np.int64)
    if len(t) == 0:
        raise UnlabelledError("surface reconstruction produced no faces; try a larger voxel or method='ball_pivoting'")
    cell = 2 * voxel
    lo = xyz.min(axis=0)
    q = np.floor((xyz - lo) / cell).astype(np.int64)
    dims = q.max(axis=0) + 3
    key = ((q[:, 0] + 1) * dims[1] + q[:, 1] + 1) * dims[2] + q[:, 2] + 1
    ukey, inv = np.unique(key, return_inverse=True)
    inv = inv.ravel()
    if cls is None:
        cls = np.full(len(xyz), CLASS_ID["clutter"], np.uint8)
    # Majority class per voxel.
    pair = inv.astype(np.int64) * 256 + cls.astype(np.int64)
    up_, cnt = np.unique(pair, return_counts=True)
    vox, c = up_ // 256, up_ % 256
    order = np.lexsort((-cnt, vox))
    firsts = np.r_[True, vox[order][1:] != vox[order][:-1]]
    vcls = np.zeros(len(ukey), np.uint8)
    vcls[vox[order][firsts]] = c[order][firsts]
    if rgb is not None:
        vrgb = (
            np.stack([np.bincount(inv, weights=rgb[:, j].astype(np.float64)) for j in range(3)], 1)
            / np.bincount(inv)[:, None]
        )
    cen = v[t].mean(axis=1)
    qc = np.floor((cen - lo) / cell).astype(np.int64)
    fcls = np.full(len(t), CLASS_ID["clutter"], np.uint8)
    found = np.zeros(len(t), bool)
    face_vox = np.full(len(t), -1, np.int64)
    for r in range(3):  # grow the search: the voxel, then its 3^3, then 5^3 neighbourhood
        offs = np.array([(a, b, c) for a in range(-r, r + 1) for b in range(-r, r + 1) for c in range(-r, r + 1)])
        for o in offs:
            if found.all():
                break
            qq = qc[~found] + o
            k2 = ((qq[:, 0] + 1) * dims[1] + qq[:, 1] + 1) * dims[2] + qq[:, 2] + 1
            pos = np.searchsorted(ukey, k2)
            pos = np.minimum(pos, len(ukey) - 1)
            hit = ukey[pos] == k2
            idx = np.flatnonzero(~found)[hit]
            face_vox[idx] = pos[hit]
            found[idx] = True
    fcls[found] = vcls[face_vox[found]]
    pal = np.asarray(CLASS_COLORS, np.float64)
    col = np.zeros((len(v), 3))
    src = vrgb[face_vox.clip(0)] if rgb is not None else pal[fcls]
    col[t.ravel()] = np.repeat(src, 3, axis=0)
    return LabelledMesh(v, t, np.clip(np.rint(col), 0, 255).astype(np.uint8), fcls, np.zeros(len(t)), np.zeros(len(t)))
