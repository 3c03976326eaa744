"""Floor plans: a 2D occupancy raster per area with its exact pixel <-> world transform.

Convention (ROS map_server): ``origin = (ox, oy)`` is the world position of the *lower-left
corner* of the lower-left pixel; row 0 is the top row of the image (largest y), columns grow
with x. Pixel ``(row, col)`` covers ``x in [ox + col*res, ox + (col+1)*res)`` and
``y in [oy + (H-1-row)*res, oy + (H-row)*res)``; its centre is returned by
:meth:`FloorPlan.pixel_to_world`. This class is the single place where that conversion lives.

Building a plan from points (paper section 5.1, made robust): the floor height is the median
z of the floor-class points; a cell is *busy* where at least ``min_points`` points of any class
except the ignored ones (ceiling, floor, beam) lie between ``floor_z + floor_epsilon`` and
``floor_z + robot_height``; *free* where the floor is supported and the cell is not busy; the
rest is *unknown* (no scan there: ROS's grey 205 in ``floorplan.png``,
:attr:`FloorPlan.unknown`; never free).

Supported floor, for real scans as they come (sparse, with scan shadows behind furniture):

1. cells holding floor points, closed over the gaps between them (a morphological closing of
   radius ``support_radius``; ``None`` = auto, 1.5 / sqrt(floor points per m^2), the spacing of
   a sparse scan, at least half a cell); obstacle cells are closed the same way, so a sparse
   wall whose faces miss a few cells still seals the room;
2. unknown pockets enclosed within the floor region (not reaching the raster's border, touching
   free cells on at least 10% of their boundary, and no wider than ``hole_size``: the diameter
   of the largest disc that fits inside) are free: scan shadows behind furniture, gaps in a
   sparse scan. Pockets enclosed by obstacles alone (the inside of a bookcase) stay unknown.

A plan whose floor coverage is low (floor points in under half of the free cells) or whose
free space falls into several pieces says so in a warning (logged, and in
``meta["warnings"]``) that suggests a resolution and the hole size.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import yaml

from .classes import CLASS_COLORS, CLASS_ID, CLASSES, DEFAULT_IGNORED_CLASSES
from .artifacts import read_parquet_metadata, read_png, sha256_file, write_png_atomic, write_text_atomic

FREE_VALUE = 255
BUSY_VALUE = 0
UNKNOWN_VALUE = 205  # ROS map_server's grey: p = 0.196, neither free nor occupied


class FloorPlanError(ValueError):
    """Bad input or parameters for a floor plan; the message names the file or key."""


@dataclass
class FloorPlan:
    free: np.ndarray  # (H, W) bool, True = free
    resolution: float  # metres per pixel
    origin: tuple[float, float]  # world (x, y) of the lower-left corner of pixel (H-1, 0)
    rooms: np.ndarray | None = None  # (H, W) uint16 room id (0 = none)
    doors: np.ndarray | None = None  # (H, W) bool
    room_names: dict[int, str] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    # (H, W) bool, True = unknown (no scan there; never free). None: every non-free cell is busy.
    unknown: np.ndarray | None = None

    @property
    def busy(self) -> np.ndarray:
        """(H, W) bool: known obstacle cells (neither free nor unknown)."""
        return ~self.free if self.unknown is None else ~self.free & ~self.unknown

    def cell_state(self, x, y) -> np.ndarray:
        """'free', 'busy', 'unknown' or 'outside' (the map) at world points, for messages."""
        row, col = self.world_to_pixel(x, y)
        ok = self.in_bounds(row, col)
        out = np.full(np.shape(row), "outside", dtype=object)
        r, c = row[ok], col[ok]
        st = np.where(self.free[r, c], "free", "busy").astype(object)
        if self.unknown is not None:
            st[self.unknown[r, c] & ~self.free[r, c]] = "unknown"
        out[ok] = st
        return out

    # -- geometry -------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    @property
    def height(self) -> int:
        return self.free.shape[0]

    @property
    def width(self) -> int:
        return self.free.shape[1]

    def world_to_pixel(self, x, y):
        """World metres -> integer (row, col) of the cell containing the point."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        col = np.floor((x - self.origin[0]) / self.resolution).astype(np.int64)
        row = self.height - 1 - np.floor((y - self.origin[1]) / self.resolution).astype(np.int64)
        return row, col

    def world_to_pixel_float(self, x, y):
        """World metres -> continuous (row, col) where integer values are cell centres."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        col = (x - self.origin[0]) / self.resolution - 0.5
        row = self.height - 0.5 - (y - self.origin[1]) / self.resolution
        return row, col

    def pixel_to_world(self, row, col):
        """(row, col), integer or continuous with integers at cell centres -> world metres."""
        row = np.asarray(row, dtype=np.float64)
        col = np.asarray(col, dtype=np.float64)
        x = self.origin[0] + (col + 0.5) * self.resolution
        y = self.origin[1] + (self.height - row - 0.5) * self.resolution
        return x, y

    def in_bounds(self, row, col):
        row = np.asarray(row)
        col = np.asarray(col)
        return (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)

    def is_free_world(self, x, y):
        row, col = self.world_to_pixel(x, y)
        ok = self.in_bounds(row, col)
        out = np.zeros(np.shape(row), dtype=bool)
        out[ok] = self.free[row[ok], col[ok]]
        return out

    def room_at(self, x, y):
        """Room id (0 = none) at world points."""
        if self.rooms is None:
            raise FloorPlanError("this floor plan has no rooms raster")
        row, col = self.world_to_pixel(x, y)
        ok = self.in_bounds(row, col)
        out = np.zeros(np.shape(row), dtype=np.int64)
        out[ok] = self.rooms[row[ok], col[ok]]
        return out

    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the raster in world metres."""
        ox, oy = self.origin
        return ox, ox + self.width * self.resolution, oy, oy + self.height * self.resolution

    # -- files ----------------------------------------------------------------------
    def save(self, directory: str | os.PathLike) -> dict[str, Path]:
        """Write floorplan.png/.yaml, rooms.png, doors.png into ``directory`` (atomically)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        paths = {"floorplan": d / "floorplan.png", "yaml": d / "floorplan.yaml"}
        img = np.where(self.free, FREE_VALUE, BUSY_VALUE).astype(np.uint8)
        if self.unknown is not None:
            img[self.unknown & ~self.free] = UNKNOWN_VALUE
        write_png_atomic(paths["floorplan"], img)
        if self.rooms is not None:
            paths["rooms"] = d / "rooms.png"
            write_png_atomic(paths["rooms"], self.rooms.astype(np.uint16))
        if self.doors is not None:
            paths["doors"] = d / "doors.png"
            write_png_atomic(paths["doors"], np.where(self.doors, 255, 0).astype(np.uint8))
        doc = {
            "image": "floorplan.png",
            "resolution": float(self.resolution),
            "origin": [float(self.origin[0]), float(self.origin[1]), 0.0],
            "negate": 0,
            "occupied_thresh": 0.65,
            "free_thresh": 0.196,
            "mode": "trinary",
            "indoornav": {
                **self.meta,
                "rooms_image": "rooms.png" if self.rooms is not None else None,
                "doors_image": "doors.png" if self.doors is not None else None,
                "room_names": {int(k): v for k, v in sorted(self.room_names.items())},
            },
        }
        write_text_atomic(paths["yaml"], yaml.safe_dump(doc, sort_keys=False))
        return paths

    @staticmethod
    def load(path: str | os.PathLike) -> "FloorPlan":
        """Load from a directory holding floorplan.yaml, or from the yaml file itself."""
        p = Path(path)
        yml = p / "floorplan.yaml" if p.is_dir() else p
        if not yml.is_file():
            raise FileNotFoundError(f"{yml}: floor plan yaml missing (run the floorplans stage first)")
        doc = yaml.safe_load(yml.read_text())
        for key in ("image", "resolution", "origin"):
            if key not in doc:
                raise FloorPlanError(f"{yml}: key {key!r} missing (expected ROS map_server keys)")
        img = read_png(yml.parent / doc["image"])
        if img.ndim == 3:
            img = img.mean(axis=2)
        occ = img.astype(np.float64) / 255.0
        if not doc.get("negate", 0):
            occ = 1.0 - occ
        free = occ < float(doc.get("free_thresh", 0.196))
        # map_server's trinary rule: occupied above occupied_thresh, unknown in between.
        unknown = ~free & ~(occ > float(doc.get("occupied_thresh", 0.65)))
        ext = doc.get("indoornav") or {}
        rooms = doors = None
        if ext.get("rooms_image"):
            rooms = read_png(yml.parent / ext["rooms_image"]).astype(np.uint16)
        if ext.get("doors_image"):
            doors = read_png(yml.parent / ext["doors_image"]) > 127
        ox, oy = float(doc["origin"][0]), float(doc["origin"][1])
        if len(doc["origin"]) > 2 and float(doc["origin"][2]) != 0.0:
            raise FloorPlanError(f"{yml}: origin yaw {doc['origin'][2]} is not supported (must be 0)")
        names = {int(k): str(v) for k, v in (ext.get("room_names") or {}).items()}
        meta = {k: v for k, v in ext.items() if k not in ("rooms_image", "doors_image", "room_names")}
        return FloorPlan(
            free=free,
            resolution=float(doc["resolution"]),
            origin=(ox, oy),
            rooms=rooms,
            doors=doors,
            room_names=names,
            meta=meta,
            unknown=unknown if unknown.any() else None,
        )


# ----------------------------------------------------------------------------------------
# Building from points
# ----------------------------------------------------------------------------------------


@dataclass
class FloorPlanParams:
    resolution: float = 0.05
    robot_height: float = 1.0
    floor_epsilon: float = 0.08
    min_points: int = 3
    margin: float = 0.5
    ignored_classes: tuple[str, ...] = DEFAULT_IGNORED_CLASSES
    max_cells: int = 200_000_000
    hole_size: float = 1.5  # enclosed unknown pockets up to this width (m) become free; 0 = off
    support_radius: float | str | None = None  # gaps between floor points closed (m); None/"auto"

    def validate(self, where: str = "floorplan") -> None:
        for key in ("resolution", "robot_height", "floor_epsilon"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise FloorPlanError(f"{where}.{key} = {v!r}: must be a positive number of metres")
        if self.floor_epsilon >= self.robot_height:
            raise FloorPlanError(
                f"{where}.floor_epsilon ({self.floor_epsilon}) must be below robot_height ({self.robot_height})"
            )
        if int(self.min_points) < 1:
            raise FloorPlanError(f"{where}.min_points = {self.min_points}: must be >= 1")
        if not (isinstance(self.hole_size, (int, float)) and np.isfinite(self.hole_size) and self.hole_size >= 0):
            raise FloorPlanError(f"{where}.hole_size = {self.hole_size!r}: must be a number of metres >= 0 (0 = off)")
        r = self.support_radius
        if not (r is None or r == "auto" or (isinstance(r, (int, float)) and np.isfinite(r) and r >= 0)):
            raise FloorPlanError(f"{where}.support_radius = {r!r}: must be 'auto' or a number of metres >= 0")
        for c in self.ignored_classes:
            if c not in CLASS_ID:
                raise FloorPlanError(f"{where}.ignored_classes: unknown class {c!r}; known: {', '.join(CLASSES)}")


def _iter_point_batches(points_path: str | os.PathLike, columns: list[str]) -> Iterable[dict[str, np.ndarray]]:
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(points_path)
    for i in range(pf.num_row_groups):
        t = pf.read_row_group(i, columns=columns)
        yield {c: t.column(c).to_numpy() for c in columns}


def estimate_floor_z(points_path: str | os.PathLike) -> float:
    """Median z of the floor-class points (robust to clutter and the odd stray point)."""
    fid = CLASS_ID["floor"]
    zs = []
    for b in _iter_point_batches(points_path, ["z", "cls"]):
        zs.append(b["z"][b["cls"] == fid])
    z = np.concatenate(zs) if zs else np.empty(0, np.float32)
    if z.size == 0:
        raise FloorPlanError(
            f"{points_path}: the area has no floor points (class 'floor'); a floor plan needs them "
            "to find the floor height and the free space"
        )
    return float(np.median(z.astype(np.float64)))


def grid_for_bounds(xmin, xmax, ymin, ymax, params: FloorPlanParams, where: str = "") -> tuple[tuple[float, float], tuple[int, int]]:
    """Origin (snapped to the resolution) and shape (H, W) covering the bounds plus margin.

    Raises before any allocation when the raster would exceed ``params.max_cells``.
    """
    res = float(params.resolution)
    ox = np.floor((xmin - params.margin) / res) * res
    oy = np.floor((ymin - params.margin) / res) * res
    # floor() + 1, not ceil(): a point exactly on the upper bound still gets a cell.
    w = int(np.floor((xmax + params.margin - ox) / res)) + 1
    h = int(np.floor((ymax + params.margin - oy) / res)) + 1
    cells = w * h
    if cells > params.max_cells:
        raise FloorPlanError(
            f"{where}floorplan.resolution = {res} m gives a {h} x {w} raster ({cells:,} cells, "
            f"about {cells * 12 / 2**30:.1f} GiB while building), above floorplan.max_cells = "
            f"{params.max_cells:,}; use a coarser resolution or raise max_cells"
        )
    # Round away the float noise of floor()*res so the yaml shows e.g. -14.85, not -14.850000000000001.
    return (round(float(ox), 9), round(float(oy), 9)), (h, w)


def build_floorplan(
    points_path: str | os.PathLike,
    rooms_csv: str | os.PathLike | None,
    params: FloorPlanParams | None = None,
) -> FloorPlan:
    """Floor plan of one area from its ``points.parquet`` (streamed by row group)."""
    import pandas as pd
    import pyarrow.parquet as pq

    params = params or FloorPlanParams()
    params.validate()
    points_path = Path(points_path)
    if not points_path.is_file():
        raise FileNotFoundError(f"{points_path}: points file missing (run the scenes stage first)")
    floor_z = estimate_floor_z(points_path)
    lo, hi = floor_z + params.floor_epsilon, floor_z + params.robot_height
    ignored = np.array([CLASS_ID[c] for c in params.ignored_classes], dtype=np.int64)
    fid, cid, did = CLASS_ID["floor"], CLASS_ID["ceiling"], CLASS_ID["door"]

    # Pass 1: bounds of everything but the ceiling (ceilings can overhang balconies).
    xmin = ymin = np.inf
    xmax = ymax = -np.inf
    for b in _iter_point_batches(points_path, ["x", "y", "cls"]):
        m = b["cls"] != cid
        if m.any():
            xmin = min(xmin, float(b["x"][m].min()))
            xmax = max(xmax, float(b["x"][m].max()))
            ymin = min(ymin, float(b["y"][m].min()))
            ymax = max(ymax, float(b["y"][m].max()))
    origin, (h, w) = grid_for_bounds(xmin, xmax, ymin, ymax, params)
    plan = FloorPlan(free=np.zeros((h, w), bool), resolution=params.resolution, origin=origin)

    busy_count = np.zeros(h * w, dtype=np.int32)
    floor_count = np.zeros(h * w, dtype=np.int32)
    door_count = np.zeros(h * w, dtype=np.int32)
    room_pairs: list[np.ndarray] = []
    # Pass 2: counts per cell.
    for b in _iter_point_batches(points_path, ["x", "y", "z", "cls", "room"]):
        row, col = plan.world_to_pixel(b["x"], b["y"])
        idx = row * w + col
        cls = b["cls"].astype(np.int64)
        z = b["z"]
        is_floor = cls == fid
        band = (z >= lo) & (z <= hi)
        obstacle = band & ~np.isin(cls, ignored)
        busy_count += np.bincount(idx[obstacle], minlength=h * w).astype(np.int32)
        floor_count += np.bincount(idx[is_floor], minlength=h * w).astype(np.int32)
        door = band & (cls == did)
        if door.any():
            door_count += np.bincount(idx[door], minlength=h * w).astype(np.int32)
        if is_floor.any():
            key = idx[is_floor].astype(np.int64) * 65536 + b["room"][is_floor].astype(np.int64)
            u, c = np.unique(key, return_counts=True)
            room_pairs.append(np.stack([u, c], axis=1))
    floor_any = (floor_count > 0).reshape(h, w)
    support, per_cell = support_radius(params, floor_any, int(floor_count.sum()), with_density=True)
    # A sparse scan holds fewer than min_points points per cell on any surface: ask for what
    # a surface of that density gives (at least one point), not for what a dense scan gives.
    min_points = int(max(1, min(int(params.min_points), int(per_cell))))
    busy_raw = (busy_count >= min_points).reshape(h, w)
    free, unknown, busy, stats = supported_free_space(floor_any, busy_raw, params, support)
    plan.free = free
    plan.unknown = unknown

    # Room per free cell: the room that owns most of its floor points.
    rooms = np.zeros(h * w, dtype=np.uint16)
    if room_pairs:
        pairs = np.concatenate(room_pairs)
        u, inv = np.unique(pairs[:, 0], return_inverse=True)
        counts = np.bincount(inv, weights=pairs[:, 1])
        # Merge duplicates then pick, per cell, the room with the largest count.
        cell = u // 65536
        room = (u % 65536).astype(np.uint16)
        order = np.lexsort((-counts, cell))
        cell_o, room_o = cell[order], room[order]
        first = np.ones(len(cell_o), bool)
        first[1:] = cell_o[1:] != cell_o[:-1]
        rooms[cell_o[first]] = room_o[first]
    rooms = rooms.reshape(h, w)
    rooms[~free] = 0
    rooms = _fill_rooms(rooms, free)
    plan.rooms = rooms
    plan.doors = (door_count >= params.min_points).reshape(h, w)

    if rooms_csv is not None and Path(rooms_csv).is_file():
        df = pd.read_csv(rooms_csv)
        plan.room_names = {int(r.id): str(r.name) for r in df.itertuples()}
    plan.meta = {
        "floor_z": floor_z,
        "robot_height": float(params.robot_height),
        "floor_epsilon": float(params.floor_epsilon),
        "min_points": int(params.min_points),
        "ignored_classes": list(params.ignored_classes),
        "source": points_path.name,
        "source_sha256": sha256_file(points_path),
        "n_points": int(pq.ParquetFile(points_path).metadata.num_rows),
        # world = stored + world_origin (large coordinates are re-centred at ingest).
        "world_origin": [float(v) for v in (read_parquet_metadata(points_path).get("world_origin") or [0.0, 0.0, 0.0])],
        "hole_size": float(params.hole_size),
        "min_points_used": min_points,
        **stats,
    }
    warnings = coverage_warnings(plan, params, stats, where=f"{points_path.parent.name}: ")
    if warnings:
        plan.meta["warnings"] = warnings
    for w_ in warnings:
        logging.getLogger(__name__).warning("%s", w_)
    return plan


def _disk(radius_cells: int) -> np.ndarray:
    import cv2

    k = 2 * int(radius_cells) + 1
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def _close(mask: np.ndarray, radius_cells: int) -> np.ndarray:
    """Morphological closing with a disc (pixels outside the raster count as empty)."""
    import cv2

    if radius_cells <= 0 or not mask.any():
        return mask.copy()
    pad = int(radius_cells) + 1
    m = np.pad(mask.astype(np.uint8), pad)
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _disk(radius_cells), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return m[pad:-pad, pad:-pad].astype(bool)


def support_radius(params: FloorPlanParams, floor_any: np.ndarray, n_floor_points: int, with_density: bool = False):
    """The gap between floor points that is closed (m): the configured one, or 1.5 x the mean
    spacing of the floor points (measured over the 0.5 m cells that hold any), at least half a
    cell. With ``with_density``: (radius, floor points per cell)."""
    res = float(params.resolution)
    r = params.support_radius
    f = max(1, int(round(0.5 / res)))
    h, w = floor_any.shape
    hh, ww = -(-h // f) * f, -(-w // f) * f
    big = np.zeros((hh, ww), bool)
    big[:h, :w] = floor_any
    coarse = big.reshape(hh // f, f, ww // f, f).any(axis=(1, 3))
    area = coarse.sum() * (f * res) ** 2
    density = n_floor_points / area if area > 0 and n_floor_points > 0 else 0.0
    if r is not None and r != "auto":
        out = float(r)
    elif density <= 0:
        out = 0.5 * res
    else:
        out = float(min(max(1.5 / np.sqrt(density), 0.5 * res), 0.5))
    return (out, density * res * res) if with_density else out


def supported_free_space(floor_any: np.ndarray, busy_raw: np.ndarray, params: FloorPlanParams, support: float):
    """(free, unknown, busy, stats) from the cells holding floor points and the obstacle cells."""
    import cv2

    res = float(params.resolution)
    k = int(round(support / res))
    busy = _close(busy_raw, k) if k > 0 else busy_raw.copy()
    floor = _close(floor_any, k) if k > 0 else floor_any.copy()
    free = floor & ~busy
    unknown = ~free & ~busy
    n_filled = 0
    if params.hole_size > 0 and unknown.any():
        n, lab = cv2.connectedComponents(unknown.astype(np.uint8), connectivity=4)
        border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        # Inscribed radius of each pocket: the largest distance (cells) to a known cell.
        dist = cv2.distanceTransform(np.pad(unknown.astype(np.uint8), 1), cv2.DIST_L2, 5)[1:-1, 1:-1]
        width = np.zeros(n)
        np.maximum.at(width, lab.ravel(), dist.ravel())
        width = 2.0 * width * res
        # Boundary of each pocket: known cells 4-adjacent to it, free or busy.
        nf = np.zeros(n)
        nb = np.zeros(n)
        full = slice(None)
        for a, b in (((slice(1, None), full), (slice(None, -1), full)),
                     ((slice(None, -1), full), (slice(1, None), full)),
                     ((full, slice(1, None)), (full, slice(None, -1))),
                     ((full, slice(None, -1)), (full, slice(1, None)))):
            u = unknown[a]
            la = lab[a][u]
            nf += np.bincount(la, weights=free[b][u], minlength=n)
            nb += np.bincount(la, weights=busy[b][u], minlength=n)
        fill = (width <= params.hole_size) & (nf >= 0.1 * np.maximum(nf + nb, 1)) & (nf > 0)
        fill[0] = False
        fill[border] = False
        if fill.any():
            add = fill[lab] & unknown
            n_filled = int(add.sum())
            free |= add
            unknown &= ~add
    n_free = int(free.sum())
    # Coverage: the share of the floor region (the floor closed over 0.5 m gaps) holding a floor point.
    region = _close(floor_any, max(k, int(round(0.25 / res)))) & ~busy
    n_region = int(region.sum())
    stats = {
        "support_radius": round(float(support), 6),
        "coverage": round(float((floor_any & region).sum() / n_region), 6) if n_region else 0.0,
        "free_cells": n_free,
        "unknown_cells": int(unknown.sum()),
        "filled_cells": n_filled,
    }
    stats.update(free_pieces(free, res))
    return free, unknown, busy, stats


def free_pieces(free: np.ndarray, resolution: float, min_area_m2: float = 1.0) -> dict[str, Any]:
    """Connected pieces (8-connected) of free space of at least ``min_area_m2``: count, largest share."""
    import cv2

    if not free.any():
        return {"free_pieces": 0, "free_pieces_1m2": 0, "largest_piece_share": 0.0}
    n, lab, st, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=8)
    areas = st[1:, cv2.CC_STAT_AREA] * resolution**2
    return {
        "free_pieces": int(n - 1),
        "free_pieces_1m2": int((areas >= min_area_m2).sum()),
        "largest_piece_share": round(float(areas.max() / areas.sum()), 6),
    }


def _suggest_resolution(plan: FloorPlan, stats: dict) -> float:
    """A resolution at which most cells would hold a floor point (>= 2 expected per cell)."""
    res = float(plan.resolution)
    cov = max(float(stats.get("coverage", 1.0)), 1e-3)
    # coverage ~ 1 - exp(-points per cell): points per cell now, then the side for 2 per cell.
    lam_cell = -np.log(max(1.0 - min(cov, 0.999), 1e-6))
    side = res * np.sqrt(2.0 / max(lam_cell, 1e-6))
    return float(min(1.0, max(res * 2, np.ceil(side / 0.05) * 0.05)))


def coverage_warnings(plan: FloorPlan, params: FloorPlanParams, stats: dict, where: str = "") -> list[str]:
    """Warnings for a plan built from a sparse or partial scan, each with the key to change."""
    out = []
    res = float(plan.resolution)
    if stats["free_cells"] and stats["coverage"] < 0.5:
        out.append(
            f"{where}floor coverage is low: only {stats['coverage']:.0%} of the floor cells hold a floor point at "
            f"floorplan.resolution = {res} m; free space is the floor closed over gaps up to "
            f"{2 * stats['support_radius']:.2f} m (floorplan.support_radius) and enclosed holes up to "
            f"floorplan.hole_size = {params.hole_size} m. If the plan looks speckled or sealed, use a coarser "
            f"floorplan.resolution (e.g. {_suggest_resolution(plan, stats):.2f}) or raise floorplan.hole_size"
        )
    if stats["free_pieces"] >= 2 and stats["largest_piece_share"] < 0.9:
        out.append(
            f"{where}free space falls into {stats['free_pieces']} pieces ({stats['free_pieces_1m2']} of at least "
            f"1 m^2; the largest holds {stats['largest_piece_share']:.0%} of it): rooms may be sealed by gaps in the "
            f"scan, furniture or closed doors; "
            f"raise floorplan.hole_size (now {params.hole_size} m) or floorplan.support_radius, or use a coarser "
            f"floorplan.resolution (e.g. {_suggest_resolution(plan, stats):.2f})"
        )
    if stats["unknown_cells"] and stats["free_cells"] == 0:
        out.append(f"{where}no free cell: the whole plan is busy or unknown (205)")
    return out


def _fill_rooms(rooms: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Free cells without a room (no floor point of their own) take the room of the nearest
    cell that has one."""
    import cv2

    need = free & (rooms == 0)
    if not need.any() or not (rooms > 0).any():
        return rooms
    src = np.where(rooms > 0, 0, 1).astype(np.uint8)
    _, labels = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    # Labels number the zero pixels (the labelled cells) in row-major order, from 1.
    seeds = np.flatnonzero(src.ravel() == 0)
    out = rooms.copy()
    idx = labels[need].astype(np.int64) - 1
    out[need] = rooms.ravel()[seeds[idx]]
    return out


def free_space_iou(a: np.ndarray, b: np.ndarray) -> float:
    a = np.asarray(a, bool)
    b = np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


# ----------------------------------------------------------------------------------------
# Preview (the paper's Figure 3, with room names)
# ----------------------------------------------------------------------------------------


def _room_palette(n: int) -> np.ndarray:
    rng = np.random.default_rng(12345)
    pal = rng.integers(90, 240, size=(max(n, 1) + 1, 3)).astype(np.uint8)
    pal[0] = (0, 0, 0)
    return pal


def render_preview(plan: FloorPlan, scale: int = 2, paths: list[np.ndarray] | None = None,
                   graph: dict | None = None) -> np.ndarray:
    """An RGB picture of the plan: rooms tinted, busy black, doors brown, room names written.

    ``paths`` are optional (N, 2) arrays of world (x, y) drawn on top (start blue, goal green);
    ``graph`` a room graph (:mod:`indoornav.roomgraph`) drawn under the names.
    """
    import cv2

    h, w = plan.shape
    img = np.zeros((h, w, 3), np.uint8)
    img[plan.free] = (255, 255, 255)
    if plan.unknown is not None:
        img[plan.unknown & ~plan.free] = (128, 128, 128)  # darker than any room tint (>= 180)
    if plan.rooms is not None:
        pal = _room_palette(int(plan.rooms.max()))
        tint = pal[plan.rooms]
        m = plan.free & (plan.rooms > 0)
        img[m] = (0.55 * 255 + 0.45 * tint[m]).astype(np.uint8)
    if plan.doors is not None:
        img[plan.doors] = CLASS_COLORS[CLASS_ID["door"]]
    img = cv2.resize(img, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    if paths:
        for p in paths:
            r, c = plan.world_to_pixel_float(p[:, 0], p[:, 1])
            pts = np.stack([(c + 0.5) * scale, (r + 0.5) * scale], axis=1).round().astype(np.int32)
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, (220, 30, 30), max(1, scale), cv2.LINE_AA)
            cv2.circle(img, tuple(int(v) for v in pts[0]), 3 * scale, (30, 60, 230), -1, cv2.LINE_AA)
            cv2.circle(img, tuple(int(v) for v in pts[-1]), 3 * scale, (30, 180, 40), -1, cv2.LINE_AA)
    if graph is not None:
        from .roomgraph import draw_room_graph

        draw_room_graph(img, graph, plan, scale)
    if plan.rooms is not None and plan.room_names:
        ids, inv = np.unique(plan.rooms[plan.rooms > 0], return_inverse=True)
        rr, cc = np.nonzero(plan.rooms > 0)
        for k, rid in enumerate(ids):
            sel = inv == k
            if sel.sum() < 40:
                continue
            name = plan.room_names.get(int(rid), str(rid))
            r0, c0 = np.median(rr[sel]), np.median(cc[sel])
            fs = 0.3 * scale
            (tw, th), _ = cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)
            org = (int(c0 * scale - tw / 2), int(r0 * scale + th / 2))
            cv2.putText(img, name, org, cv2.FONT_HERSHEY_SIMPLEX, fs, (20, 20, 20), 1, cv2.LINE_AA)
    return img


def save_preview(plan: FloorPlan, path: str | os.PathLike, scale: int = 2, paths=None, graph: dict | None = None) -> None:
    write_png_atomic(path, render_preview(plan, scale=scale, paths=paths, graph=graph))


def make_floorplan(points, rooms_csv, out_dir, params: dict, robot_height: float, preview=None, preview_scale: int = 2,
                   robot_radius: float = 0.18) -> FloorPlan:
    """Stage entry point: build, save (floorplan.png/.yaml, rooms.png, doors.png, and the room
    graph ``room_graph.json``, :mod:`indoornav.roomgraph`) and preview."""
    from .roomgraph import room_graph, save_room_graph

    import logging

    cfg = dict(params)
    scale = int(cfg.pop("preview_scale", preview_scale))
    cfg["ignored_classes"] = tuple(cfg.get("ignored_classes", DEFAULT_IGNORED_CLASSES))
    p = FloorPlanParams(robot_height=float(robot_height), **cfg)
    plan = build_floorplan(points, rooms_csv, p)
    plan.save(out_dir)
    graph = room_graph(plan, float(robot_radius))
    save_room_graph(graph, Path(out_dir) / "room_graph.json")
    if preview:
        save_preview(plan, preview, scale=scale, graph=graph)
    logging.getLogger(__name__).info(
        "floor plan %dx%d at %.3f m, floor z %.3f, %.1f m^2 free",
        plan.height, plan.width, plan.resolution, plan.meta["floor_z"], plan.free.sum() * plan.resolution**2,
    )
    return plan
