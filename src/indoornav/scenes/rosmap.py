"""ROS map_server occupancy maps (pgm / png + yaml) as indoornav floor plans and scenes.

For buildings with a 2D map only. :func:`load_ros_map` follows map_server's convention
exactly: ``origin = [x, y, yaw]`` is the world position of the lower-left corner of the
lower-left pixel, image row 0 is the top (largest y); for each pixel (channels averaged,
alpha ignored) ``p = (255 - value) / 255`` if ``negate == 0`` else ``value / 255``; the cell
is occupied if ``p > occupied_thresh``, free if ``p < free_thresh``, unknown otherwise, and
unknown counts as busy. ``mode: raw`` reads the value itself as occupancy in percent (free
if ``value / 100 < free_thresh``; values above 100 are unknown). indoornav's
:class:`~indoornav.floorplan.FloorPlan` uses the same origin convention, so the grid is
taken as is. A non-zero yaw is an error (the floor plan has no rotation).

A map has no 3D geometry, so for renders :func:`extrude_map_mesh` builds a stand-in scene:
grey walls (class ``wall``) standing on every boundary between a free and a busy cell
(collinear cell edges merged into one quad, facing the free side), a floor (class
``floor``) under the free cells and a ceiling (class ``ceiling``) over the whole map. With it the whole workflow
(trajectories, renders, training, evaluation) runs on a map-only building; the RGB and
semantic images then show walls, floor and ceiling only, and depth is exact for walls as
thick as the map's busy cells. :func:`convert_ros_map` writes the floor plan, the mesh and
(optionally) points sampled from the mesh, so the usual points -> floor plan stage also runs.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import yaml

from ..classes import CLASS_COLORS, CLASS_ID
from ..floorplan import FloorPlan, FloorPlanError
from ..artifacts import sha256_file, write_text_atomic
from ..mesh import LabelledMesh, save_mesh

log = logging.getLogger(__name__)

MODES = ("trinary", "scale", "raw")
WALL_GREY = (160, 160, 160)


class RosMapError(FloorPlanError):
    """A map yaml or image that cannot be read; the message names the file and key."""


def _num(doc: dict, key: str, yml: Path, default=None) -> float:
    if key not in doc:
        if default is None:
            raise RosMapError(f"{yml}: key {key!r} missing (map_server yaml needs image, resolution, origin)")
        return float(default)
    v = doc[key]
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise RosMapError(f"{yml}: key {key!r} = {v!r} is not a number") from None
    if not np.isfinite(f):
        raise RosMapError(f"{yml}: key {key!r} = {v!r} is not finite")
    return f


def read_map_image(path: Path) -> np.ndarray:
    """The image as uint8 grey values (channels averaged with integer division, as map_server does)."""
    import cv2

    if not path.is_file():
        raise RosMapError(f"{path}: map image missing (the yaml's 'image' key names it, relative to the yaml)")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RosMapError(f"{path}: not a readable image (expected pgm or png)")
    if img.dtype != np.uint8:
        raise RosMapError(f"{path}: {img.dtype} image; map_server maps are 8-bit (convert it to 8-bit grey)")
    if img.ndim == 3:
        ch = img.shape[2]
        if ch in (2, 4):  # grey+alpha or colour+alpha: alpha is not averaged
            img = img[:, :, : ch - 1]
        img = (img.astype(np.int32).sum(axis=2) // img.shape[2]).astype(np.uint8)
    return img


def occupancy_from_image(
    img: np.ndarray, negate: int, occupied_thresh: float, free_thresh: float, mode: str = "trinary"
):
    """(free, occupied) bool rasters of a map image by map_server's rule; the rest is unknown."""
    v = img.astype(np.float64)
    if mode == "raw":
        val = 255.0 - v if negate else v
        known = val <= 100
        p = val / 100.0
        return known & (p < free_thresh), known & (p > occupied_thresh)
    p = v / 255.0 if negate else (255.0 - v) / 255.0
    return p < free_thresh, p > occupied_thresh


def map_files(yaml_path: str | os.PathLike) -> list[str]:
    """The files a map_server map is read from (its yaml and the image it names), for the
    workflow's rule input; just the yaml when it is missing or does not name an image."""
    yml = Path(yaml_path)
    out = [str(yml)]
    try:
        doc = yaml.safe_load(yml.read_text())
        img = Path(str(doc["image"]))
    except Exception:
        return out
    out.append(str(img if img.is_absolute() else yml.parent / img))
    return out


def load_ros_map(yaml_path: str | os.PathLike) -> FloorPlan:
    """A map_server map (yaml + pgm/png) as a :class:`FloorPlan` (free = known free; unknown -> busy).

    The plan has an all-zero rooms raster (no room information) and no doors; ``meta`` holds
    the map's keys, ``floor_z = 0`` and the image's sha256.
    """
    yml = Path(yaml_path)
    if not yml.is_file():
        raise FileNotFoundError(f"{yml}: map yaml missing")
    try:
        doc = yaml.safe_load(yml.read_text())
    except yaml.YAMLError as e:
        raise RosMapError(f"{yml}: not valid YAML ({e})") from None
    if not isinstance(doc, dict):
        raise RosMapError(f"{yml}: expected a mapping with map_server keys (image, resolution, origin, ...)")
    if "image" not in doc:
        raise RosMapError(f"{yml}: key 'image' missing (the map picture, pgm or png, relative to the yaml)")
    res = _num(doc, "resolution", yml)
    if res <= 0:
        raise RosMapError(f"{yml}: key 'resolution' = {res}: must be > 0 metres per pixel")
    origin = doc.get("origin")
    if origin is None:
        raise RosMapError(f"{yml}: key 'origin' missing (expected [x, y, yaw] of the lower-left pixel's corner)")
    if not isinstance(origin, (list, tuple)) or len(origin) not in (2, 3):
        raise RosMapError(f"{yml}: key 'origin' = {origin!r}; expected [x, y, yaw]")
    try:
        ox, oy = float(origin[0]), float(origin[1])
        yaw = float(origin[2]) if len(origin) == 3 else 0.0
    except (TypeError, ValueError):
        raise RosMapError(f"{yml}: key 'origin' = {origin!r} has a value that is not a number") from None
    if yaw != 0.0:
        raise RosMapError(
            f"{yml}: key 'origin' has yaw {yaw} (origin[2]); rotated maps are not supported: "
            "rotate the image by the yaw and set the yaw to 0"
        )
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise RosMapError(f"{yml}: key 'negate' = {negate!r}; expected 0 or 1")
    occ_t = _num(doc, "occupied_thresh", yml, default=0.65)
    free_t = _num(doc, "free_thresh", yml, default=0.196)
    if not (0.0 <= free_t <= occ_t <= 1.0):
        raise RosMapError(
            f"{yml}: keys 'free_thresh' = {free_t} and 'occupied_thresh' = {occ_t}: need 0 <= free_thresh <= occupied_thresh <= 1"
        )
    mode = str(doc.get("mode", "trinary")).lower()
    if mode not in MODES:
        raise RosMapError(f"{yml}: key 'mode' = {doc.get('mode')!r}; expected one of {', '.join(MODES)}")
    img_path = Path(str(doc["image"]))
    if not img_path.is_absolute():
        img_path = yml.parent / img_path
    img = read_map_image(img_path)
    free, occupied = occupancy_from_image(img, int(negate), occ_t, free_t, mode)
    h, w = free.shape
    meta = {
        "source": str(img_path.name),
        "source_sha256": sha256_file(img_path),
        "source_format": "ros_map_server",
        "negate": int(negate),
        "occupied_thresh": occ_t,
        "free_thresh": free_t,
        "mode": mode,
        "n_occupied": int(occupied.sum()),
        "n_unknown": int((~free & ~occupied).sum()),
        "floor_z": 0.0,
    }
    log.info("%s: %d x %d map, %d free cells", yml, h, w, int(free.sum()))
    return FloorPlan(
        free=free,
        resolution=res,
        origin=(ox, oy),
        rooms=np.zeros((h, w), np.uint16),
        doors=np.zeros((h, w), bool),
        room_names={},
        meta=meta,
        unknown=(~free & ~occupied) if mode == "trinary" and (~free & ~occupied).any() else None,
    )


def write_ros_map(
    plan: FloorPlan, yaml_path: str | os.PathLike, negate: int = 0, image_name: str | None = None
) -> Path:
    """Write a plan as a map_server pair (P5 pgm + yaml): free 254, busy 0 (inverted if negate)."""
    from ..artifacts import write_bytes_atomic

    yml = Path(yaml_path)
    name = image_name or yml.with_suffix(".pgm").name
    img = np.where(plan.free, 254, 0).astype(np.uint8)
    if negate:
        img = 255 - img
    h, w = img.shape
    write_bytes_atomic(yml.parent / name, f"P5\n{w} {h}\n255\n".encode() + img.tobytes())
    doc = {
        "image": name,
        "resolution": float(plan.resolution),
        "origin": [float(plan.origin[0]), float(plan.origin[1]), 0.0],
        "negate": int(negate),
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    write_text_atomic(yml, yaml.safe_dump(doc, sort_keys=False))
    return yml


# ----------------------------------------------------------------------------------------
# Extrusion
# ----------------------------------------------------------------------------------------


def _runs(e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True along axis 1 of a 2D bool array: (row, first col, last col)."""
    h, w = e.shape
    p = np.zeros((h, w + 2), bool)
    p[:, 1:-1] = e
    start = p[:, 1:-1] & ~p[:, :-2]
    stop = p[:, 1:-1] & ~p[:, 2:]
    rs, cs = np.nonzero(start)
    _, ce = np.nonzero(stop)  # row-major order pairs starts with stops
    return rs, cs, ce


def wall_segments(plan: FloorPlan) -> tuple[np.ndarray, np.ndarray]:
    """Merged free/busy boundary segments: (S, 2, 2) world endpoints and (S, 2) unit normals
    pointing into the free side. Outside the raster counts as busy."""
    h, w = plan.shape
    res = float(plan.resolution)
    ox, oy = plan.origin
    F = np.zeros((h + 2, w + 2), bool)
    F[1:-1, 1:-1] = plan.free
    segs, normals = [], []
    # Horizontal boundaries between padded rows r and r+1: y = oy + (h - r) * res.
    for e, ny in ((F[:-1] & ~F[1:], 1.0), (~F[:-1] & F[1:], -1.0)):
        r, c0, c1 = _runs(e)
        y = oy + (h - r) * res
        x0 = ox + (c0 - 1) * res
        x1 = ox + c1 * res
        segs.append(np.stack([np.stack([x0, y], 1), np.stack([x1, y], 1)], 1))
        normals.append(np.tile([0.0, ny], (len(r), 1)))
    # Vertical boundaries between padded cols c and c+1: x = ox + c * res.
    for e, nx in ((F[:, :-1] & ~F[:, 1:], -1.0), (~F[:, :-1] & F[:, 1:], 1.0)):
        c, r0, r1 = _runs(e.T)
        x = ox + c * res
        y_top = oy + (h - r0 + 1) * res  # top edge of padded row r0 = original row r0 - 1
        y_bot = oy + (h - r1) * res
        segs.append(np.stack([np.stack([x, y_bot], 1), np.stack([x, y_top], 1)], 1))
        normals.append(np.tile([nx, 0.0], (len(c), 1)))
    return np.concatenate(segs).astype(np.float64), np.concatenate(normals)


def extrude_map_mesh(
    plan: FloorPlan,
    wall_height: float = 2.5,
    floor_z: float | None = None,
    wall_color: tuple[int, int, int] = WALL_GREY,
) -> LabelledMesh:
    """A renderable stand-in scene for a 2D map: walls on free/busy boundaries, floor, ceiling.

    Walls: one quad (2 triangles) per merged boundary segment, from ``floor_z`` to
    ``floor_z + wall_height``, wound to face the free side; class wall, instance 1. Floor:
    one rectangle per run of free cells in a row (class floor, instance 2, facing up);
    ceiling: one rectangle over the map's extent (class ceiling, instance 3, facing down). Rooms are 0 (a map has none). ``floor_z`` defaults to
    ``plan.meta['floor_z']`` or 0.
    """
    if not (np.isfinite(wall_height) and wall_height > 0):
        raise ValueError(f"wall_height = {wall_height!r}: must be a positive number of metres")
    z0 = float(plan.meta.get("floor_z", 0.0) if floor_z is None else floor_z)
    z1 = z0 + float(wall_height)
    seg, nrm = wall_segments(plan)
    p0, p1 = seg[:, 0], seg[:, 1]
    d = p1 - p0
    # Winding (p0, p1, p1+up, p0+up) has normal d x up = (d_y, -d_x); flip where it faces away.
    flip = (d[:, 1] * nrm[:, 0] - d[:, 0] * nrm[:, 1]) < 0
    a = np.where(flip[:, None], p1, p0)
    b = np.where(flip[:, None], p0, p1)
    s = len(seg)
    wv = np.empty((s, 4, 3))
    wv[:, 0, :2], wv[:, 0, 2] = a, z0
    wv[:, 1, :2], wv[:, 1, 2] = b, z0
    wv[:, 2, :2], wv[:, 2, 2] = b, z1
    wv[:, 3, :2], wv[:, 3, 2] = a, z1
    quad = np.array([[0, 1, 2], [0, 2, 3]])
    wt = (np.arange(s)[:, None, None] * 4 + quad[None]).reshape(-1, 3)
    # Floor: one rectangle per run of free cells along a row (so sampled floor points, like
    # the map, mark only the free cells); ceiling: one rectangle over the whole map.
    res = float(plan.resolution)
    ox, oy = plan.origin
    h = plan.height
    r, c0, c1 = _runs(plan.free)
    fx0, fx1 = ox + c0 * res, ox + (c1 + 1) * res
    fy0, fy1 = oy + (h - 1 - r) * res, oy + (h - r) * res
    nf = len(r)
    fv = np.empty((nf, 4, 3))
    fv[:, :, 2] = z0
    fv[:, 0, 0], fv[:, 0, 1] = fx0, fy0  # counter-clockwise seen from above: normal +z
    fv[:, 1, 0], fv[:, 1, 1] = fx1, fy0
    fv[:, 2, 0], fv[:, 2, 1] = fx1, fy1
    fv[:, 3, 0], fv[:, 3, 1] = fx0, fy1
    x0, x1, y0, y1 = plan.extent()
    cv = np.array([[x0, y0, z1], [x0, y1, z1], [x1, y1, z1], [x1, y0, z1]])  # normal -z
    verts = np.concatenate([wv.reshape(-1, 3), fv.reshape(-1, 3), cv])
    n_w = 4 * s
    ft = (np.arange(nf)[:, None, None] * 4 + quad[None]).reshape(-1, 3) + n_w
    tris = np.concatenate([wt, ft, quad + n_w + 4 * nf])
    colors = np.concatenate(
        [
            np.tile(np.asarray(wall_color, np.uint8), (n_w, 1)),
            np.tile(np.asarray(CLASS_COLORS[CLASS_ID["floor"]], np.uint8), (4 * nf, 1)),
            np.tile(np.asarray(CLASS_COLORS[CLASS_ID["ceiling"]], np.uint8), (4, 1)),
        ]
    )
    nt = len(wt)
    cls = np.r_[np.full(nt, CLASS_ID["wall"]), np.full(2 * nf, CLASS_ID["floor"]), np.full(2, CLASS_ID["ceiling"])]
    inst = np.r_[np.full(nt, 1), np.full(2 * nf, 2), np.full(2, 3)]
    return LabelledMesh(verts, tris, colors, cls, inst, np.zeros(len(tris), np.int32))


def convert_ros_map(
    yaml_path: str | os.PathLike,
    scene_dir: str | os.PathLike,
    floorplan_dir: str | os.PathLike | None = None,
    wall_height: float = 2.5,
    points_density: float | None = None,
    seed: int = 0,
) -> dict:
    """The scenes (and optionally floorplans) stage for a map-only building.

    Writes ``scene_dir/mesh.ply`` + ``mesh_labels.parquet`` (the extruded stand-in),
    ``rooms.csv`` (header only: a map has no rooms), and with ``points_density`` (points per
    m^2) a ``points.parquet`` sampled from that mesh so the usual floor-plan builder runs;
    with ``floorplan_dir`` the map itself is saved there as the floor plan (exact).
    """
    from ..artifacts import derive_seed
    from .stanford2d3ds import sample_mesh_points, write_points

    from .frame import choose_origin, is_zero

    plan = load_ros_map(yaml_path)
    # A georeferenced map (origin at UTM-like 5e6 m): plan, mesh and points in a local frame,
    # world = local + world_origin (float32 mesh vertices would keep 0.5 m steps there).
    x0, x1, y0, y1 = plan.extent()
    origin = choose_origin([x0, y0, 0.0], [x1, y1, 0.0])
    plan.meta["world_origin"] = list(origin)
    if not is_zero(origin):
        plan.origin = (round(plan.origin[0] - origin[0], 9), round(plan.origin[1] - origin[1], 9))
    scene_dir = Path(scene_dir)
    mesh = extrude_map_mesh(plan, wall_height=wall_height)
    save_mesh(mesh, scene_dir / "mesh.ply", scene_dir / "mesh_labels.parquet")
    write_text_atomic(scene_dir / "rooms.csv", "id,name,type\n")
    out = {"free_cells": int(plan.free.sum()), "shape": list(plan.shape), "n_faces": int(mesh.n_faces)}
    if points_density:
        s = derive_seed(seed, Path(yaml_path).stem, "rosmap_points")
        pts = sample_mesh_points(mesh, points_density, s, where="scenes.per_area.<area>.density")
        write_points(pts, scene_dir / "points.parquet", seed=s,
                     extra={"source": Path(yaml_path).name, "world_origin": list(origin)})
        out["n_points"] = int(pts.num_rows)
    if floorplan_dir is not None:
        plan.save(floorplan_dir)
    return out
