"""Detect the S3DIS ``Aligned_Version`` (rooms rotated one by one) before building a floor plan.

S3DIS ships two versions of every area. The raw one (``Stanford3dDataset_v1.2``) keeps all
rooms of an area in one frame, the frame of the 2D-3D-S meshes, so rooms fit together and
an area floor plan is meaningful. The ``Aligned_Version`` rotates each room on its own (to
align its walls with the axes): rooms no longer fit together, footprints overlap and doors
open onto nothing, and an area floor plan built from it is wrong. Use the raw version.

:func:`detect_aligned` looks for the two symptoms:

* **overlapping rooms**: each room's floor footprint on a grid of ``resolution`` metres,
  eroded by one cell (so rooms that share a wall do not count), against every other room's;
  a pair overlapping by more than ``overlap_threshold`` of the smaller footprint, or by
  ``overlap_min_area`` square metres or more, is flagged;
* **doors that meet no other room**: a door instance whose centroid has no point of another
  room within ``door_reach`` metres. Outer doors legitimately meet nothing, so this only
  counts when more than ``unmatched_door_fraction`` of at least ``min_doors`` doors do. The
  default reach (1 m) allows for doors annotated in one room only, whose centre lies half a
  door width from the other room's door jambs.

Limits: a room turned by a few degrees overlaps its neighbours by slivers that the one-cell
erosion hides; such rooms are found only through their doors, if at all.

The s3dis source runs it on every area it ingests (:func:`indoornav.scenes.s3dis.ingest_area`,
on a subsample of each room's floor, door and wall points kept while streaming): a warning
naming the rooms, or an error with ``scenes.strict: true``. Rotating the rooms back is not
attempted: the Aligned_Version's angles files do not say about which point each room turned.

It returns an :class:`AlignedReport` with a warning text (also issued as a Python warning
and logged when ``warn=True``). Inputs: a mapping room name -> points (see
:func:`detect_aligned`), an S3DIS area folder (:func:`detect_aligned_dir`) or an ingested
``points.parquet`` (:func:`detect_aligned_points`).
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

RAW_HINT = (
    "Use the raw Stanford3dDataset_v1.2 (not Stanford3dDataset_v1.2_Aligned_Version): the raw "
    "version keeps all rooms of an area in one frame, the frame of the 2D-3D-S meshes."
)


class AlignedWarning(UserWarning):
    """The input looks like the S3DIS Aligned_Version."""


@dataclass
class AlignedReport:
    suspected: bool
    n_rooms: int
    overlapping_pairs: list[tuple[str, str, float]] = field(default_factory=list)
    doors_total: int = 0
    doors_unmatched: list[str] = field(default_factory=list)
    warning: str | None = None
    params: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["overlapping_pairs"] = [list(p) for p in self.overlapping_pairs]
        return d


def _room_parts(name: str, value) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(floor xy, all xy, [door xy per instance]) of one room's input."""
    if isinstance(value, Mapping):
        if "floor" not in value:
            raise KeyError(f"room {name!r}: mapping has no 'floor' points (keys: {sorted(value)})")
        floor = np.asarray(value["floor"], np.float64)[:, :2]
        doors = [np.asarray(d, np.float64)[:, :2] for d in value.get("doors", [])]
        allp = [floor] + doors + ([np.asarray(value["other"], np.float64)[:, :2]] if "other" in value else [])
        return floor, np.concatenate(allp), doors
    arr = np.asarray(value, np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise ValueError(f"room {name!r}: expected an (N, 2+) array of points or a mapping with 'floor'/'doors'")
    return arr[:, :2], arr[:, :2], []


def detect_aligned(
    area_points_by_room: Mapping[str, Any],
    resolution: float = 0.1,
    overlap_threshold: float = 0.02,
    overlap_min_area: float = 0.25,
    door_reach: float = 1.0,
    unmatched_door_fraction: float = 0.5,
    min_doors: int = 4,
    warn: bool = True,
    where: str = "area",
) -> AlignedReport:
    """Check whether the rooms of one area fit together (raw S3DIS) or not (Aligned_Version).

    ``area_points_by_room`` maps a room name to its points: an (N, 2 or 3) array (used as
    the floor footprint; no door check), or a mapping with ``"floor"`` (floor points),
    optional ``"doors"`` (a list of arrays, one per door instance) and optional ``"other"``
    (any other points of the room, e.g. walls, used when matching doors).
    """
    if resolution <= 0:
        raise ValueError(f"resolution = {resolution}: must be > 0 metres")
    names = sorted(area_points_by_room)
    parts = {n: _room_parts(n, area_points_by_room[n]) for n in names}
    nonempty = [n for n in names if len(parts[n][0])]
    params = {
        "resolution": resolution,
        "overlap_threshold": overlap_threshold,
        "overlap_min_area": overlap_min_area,
        "door_reach": door_reach,
        "unmatched_door_fraction": unmatched_door_fraction,
        "min_doors": min_doors,
    }
    if not nonempty:
        return AlignedReport(False, len(names), params=params, warning=None)
    allxy = np.concatenate([parts[n][1] for n in nonempty])
    lo = allxy.min(axis=0) - 2 * resolution - door_reach
    ny = int(np.ceil((allxy[:, 1].max() + 2 * resolution + door_reach - lo[1]) / resolution)) + 1

    def cells(xy):
        q = np.floor((xy - lo) / resolution).astype(np.int64)
        return np.unique(q[:, 0] * ny + q[:, 1])

    # Eroded floor footprints and pairwise overlaps.
    foot = {}
    for n in nonempty:
        c = cells(parts[n][0])
        inner = c[np.isin(c + 1, c) & np.isin(c - 1, c) & np.isin(c + ny, c) & np.isin(c - ny, c)]
        foot[n] = inner
    keys = np.concatenate([foot[n] for n in nonempty]) if nonempty else np.zeros(0, np.int64)
    owner = np.concatenate([np.full(len(foot[n]), i) for i, n in enumerate(nonempty)])
    order = np.argsort(keys, kind="stable")
    keys, owner = keys[order], owner[order]
    shared = np.flatnonzero(keys[1:] == keys[:-1])
    counts: dict[tuple[int, int], int] = {}
    if len(shared):
        # All rooms owning each shared cell (cells are unique within a room).
        u, start, cnt = np.unique(keys, return_index=True, return_counts=True)
        for s, k in zip(start[cnt > 1], cnt[cnt > 1]):
            rs = sorted(owner[s : s + k].tolist())
            for i in range(len(rs)):
                for j in range(i + 1, len(rs)):
                    counts[(rs[i], rs[j])] = counts.get((rs[i], rs[j]), 0) + 1
    pairs = []
    for (i, j), c in sorted(counts.items()):
        a, b = nonempty[i], nonempty[j]
        frac = c / max(1, min(len(foot[a]), len(foot[b])))
        if frac > overlap_threshold or c * resolution**2 >= overlap_min_area:
            pairs.append((a, b, round(float(frac), 4)))

    # Doors: does another room have a point within door_reach of the door's centroid?
    room_cells = {n: cells(parts[n][1]) for n in nonempty}
    rk = np.concatenate([room_cells[n] * 1024 + i for i, n in enumerate(nonempty)])
    rk.sort()
    r = int(np.ceil(door_reach / resolution))
    off = np.array(
        [
            (a, b)
            for a in range(-r, r + 1)
            for b in range(-r, r + 1)
            if (a * a + b * b) * resolution**2 <= (door_reach + resolution) ** 2
        ]
    )
    win = off[:, 0] * ny + off[:, 1]
    doors_total, unmatched = 0, []
    others = np.arange(len(nonempty))
    for i, n in enumerate(nonempty):
        for k, d in enumerate(parts[n][2]):
            if len(d) == 0:
                continue
            doors_total += 1
            q = np.floor((d.mean(axis=0) - lo) / resolution).astype(np.int64)
            cand = ((q[0] * ny + q[1] + win)[:, None] * 1024 + others[others != i][None, :]).ravel()
            pos = np.minimum(np.searchsorted(rk, cand), len(rk) - 1)
            if not (rk[pos] == cand).any():
                unmatched.append(f"{n}/door_{k + 1}")
    door_flag = doors_total >= min_doors and len(unmatched) > unmatched_door_fraction * doors_total
    suspected = bool(pairs) or door_flag
    text = None
    if suspected:
        bits = []
        if pairs:
            shown = ", ".join(f"{a} / {b} ({100 * f:.0f}%)" for a, b, f in pairs[:5])
            more = f" and {len(pairs) - 5} more" if len(pairs) > 5 else ""
            bits.append(f"{len(pairs)} room pairs overlap (share of the smaller floor): {shown}{more}")
        if door_flag:
            bits.append(f"{len(unmatched)} of {doors_total} doors meet no other room")
        text = (
            f"{where}: rooms do not fit together, as in the S3DIS Aligned_Version, which rotates each room "
            f"on its own: {'; '.join(bits)}. An area floor plan from it is wrong. {RAW_HINT}"
        )
        if warn:
            log.warning(text)
            warnings.warn(text, AlignedWarning, stacklevel=2)
    return AlignedReport(suspected, len(names), pairs, doors_total, unmatched, text, params)


# ----------------------------------------------------------------------------------------
# Inputs
# ----------------------------------------------------------------------------------------


def _read_xy(path: Path, every: int = 1) -> np.ndarray:
    """x, y of an S3DIS annotation file (NUL bytes read as spaces), every ``every``-th line."""
    data = path.read_bytes().replace(b"\x00", b" ")
    try:
        import pyarrow as pa
        import pyarrow.csv as pcsv

        t = pcsv.read_csv(
            pa.BufferReader(data),
            read_options=pcsv.ReadOptions(column_names=["x", "y", "z", "r", "g", "b"]),
            parse_options=pcsv.ParseOptions(delimiter=" ", invalid_row_handler=lambda row: "skip"),
            convert_options=pcsv.ConvertOptions(
                include_columns=["x", "y"], column_types={"x": pa.float64(), "y": pa.float64()}
            ),
        )
        xy = np.stack([t.column(0).to_numpy(zero_copy_only=False), t.column(1).to_numpy(zero_copy_only=False)], axis=1)
    except Exception:
        vals = np.fromstring(data.decode("ascii", "replace"), sep=" ")
        xy = vals[: len(vals) // 6 * 6].reshape(-1, 6)[:, :2]
    xy = xy[np.isfinite(xy).all(axis=1)]
    return xy[::every]


def detect_aligned_dir(area_dir: str | os.PathLike, every: int = 10, **kw) -> AlignedReport:
    """:func:`detect_aligned` on an S3DIS area folder (``<room>/Annotations/<class>_<i>.txt``).

    Reads floor, door and wall files only (every ``every``-th point). A folder path that
    names ``Aligned_Version`` is reported as such even when the geometry looks fine.
    """
    area_dir = Path(area_dir)
    if not area_dir.is_dir():
        raise FileNotFoundError(f"{area_dir}: S3DIS area folder missing")
    rooms = {}
    for rdir in sorted(p for p in area_dir.iterdir() if p.is_dir() and (p / "Annotations").is_dir()):
        ann = rdir / "Annotations"
        floor = [_read_xy(p, every) for p in sorted(ann.glob("floor_*.txt"))]
        doors = [_read_xy(p, every) for p in sorted(ann.glob("door_*.txt"))]
        walls = [_read_xy(p, every) for p in sorted(ann.glob("wall_*.txt"))]
        if not floor:
            continue
        rooms[rdir.name] = {
            "floor": np.concatenate(floor),
            "doors": doors,
            "other": np.concatenate(walls) if walls else np.zeros((0, 2)),
        }
    if not rooms:
        raise FileNotFoundError(
            f"{area_dir}: no room folder with Annotations/floor_*.txt (is this an S3DIS Area_N folder?)"
        )
    named = any("aligned_version" in p.lower() for p in area_dir.resolve().parts)
    rep = detect_aligned(rooms, where=str(area_dir), **kw)
    if named and not rep.suspected:
        rep.warning = f"{area_dir}: the path names the S3DIS Aligned_Version (rooms rotated on their own). {RAW_HINT}"
        rep.suspected = True
        if kw.get("warn", True):
            warnings.warn(rep.warning, AlignedWarning, stacklevel=2)
    return rep


def detect_aligned_points(
    points_path: str | os.PathLike, rooms_csv: str | os.PathLike | None = None, **kw
) -> AlignedReport:
    """:func:`detect_aligned` on an ingested ``points.parquet`` (grouped by room and instance)."""
    import pyarrow.parquet as pq

    from ..classes import CLASS_ID

    t = pq.read_table(points_path, columns=["x", "y", "cls", "instance", "room"])
    x, y = t.column("x").to_numpy().astype(np.float64), t.column("y").to_numpy().astype(np.float64)
    cls, inst, room = t.column("cls").to_numpy(), t.column("instance").to_numpy(), t.column("room").to_numpy()
    names = {}
    if rooms_csv is not None and Path(rooms_csv).is_file():
        import pandas as pd

        names = {int(r.id): str(r.name) for r in pd.read_csv(rooms_csv).itertuples()}
    rooms = {}
    for rid in np.unique(room):
        if rid <= 0:
            continue
        m = room == rid
        xy = np.stack([x[m], y[m]], axis=1)
        c, i = cls[m], inst[m]
        fl = c == CLASS_ID["floor"]
        dm = c == CLASS_ID["door"]
        doors = [xy[dm & (i == k)] for k in np.unique(i[dm])]
        rooms[names.get(int(rid), f"room_{int(rid)}")] = {"floor": xy[fl], "doors": doors, "other": xy[~fl & ~dm]}
    return detect_aligned(rooms, where=str(points_path), **kw)
