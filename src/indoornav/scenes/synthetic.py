"""A seeded procedural office floor, written exactly like S3DIS / 2D-3D-S.

Every object is a union of axis-aligned boxes, so the generator knows its true geometry:
the free-space raster at any resolution and robot height, the room polygons and the door
positions are exact (:func:`ground_truth_free`, :attr:`SyntheticArea.rooms`,
:attr:`SyntheticArea.doors`). The tests measure the floor-plan builder against them.

Layout: a main hallway across the floor, one or two cross hallways (a cross junction or a T),
blocks of rooms on both sides (offices, conference rooms, pantry, WC, storage; deep blocks get
a back row reached through the front rooms), walls with door openings and open door leaves,
windows on the outer walls, columns, ceiling beams, ceiling, floor, and furniture per room type
(tables, chairs, bookcases, sofas, boards, clutter).

Outputs (see :func:`write_area`):

* ``Area_k/<roomType>_<i>/Annotations/<class>_<j>.txt`` and the whole-room
  ``<roomType>_<i>.txt``, lines ``x y z r g b`` (3-decimal metres, integer colours), points
  sampled on the surfaces on a jittered grid at ``density`` points per square metre with
  Gaussian noise along the normal;
* ``Area_k/3d/semantic.obj`` + ``semantic.mtl`` (under the mesh root): the same geometry as triangles, y-up as the
  real 2D-3D-S stores it, face materials named ``class_instance_roomType_roomNum_areaNum``;
* ``Area_k/ground_truth.json``: boxes, rooms and doors.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..classes import CLASS_ID, DEFAULT_IGNORED_CLASSES
from ..artifacts import atomic_path, derive_seed, write_json_atomic
from ..mesh import LabelledMesh

# Base colours (RGB) per class; instances vary around them.
BASE_COLORS: dict[str, tuple[int, int, int]] = {
    "ceiling": (225, 225, 220),
    "floor": (150, 120, 95),
    "wall": (215, 205, 180),
    "beam": (200, 200, 195),
    "column": (190, 185, 175),
    "window": (140, 175, 210),
    "door": (130, 85, 50),
    "table": (165, 120, 70),
    "chair": (60, 60, 75),
    "sofa": (120, 40, 45),
    "bookcase": (95, 70, 45),
    "board": (240, 240, 240),
    "clutter": (110, 130, 100),
}


@dataclass
class SyntheticParams:
    """Parameters of the generator (config key ``scenes.synthetic``)."""

    width_range: tuple[float, float] = (30.0, 60.0)
    depth_range: tuple[float, float] = (20.0, 39.5)
    density: float = 2000.0  # points per square metre of surface
    noise: float = 0.002  # std of the Gaussian noise along the surface normal, metres
    wall_thickness: float = 0.15
    ceiling_height: tuple[float, float] = (2.8, 3.2)
    door_width: tuple[float, float] = (0.9, 1.2)
    door_height: float = 2.1
    hallway_width: tuple[float, float] = (1.8, 2.6)

    @staticmethod
    def from_config(cfg: dict[str, Any] | None) -> "SyntheticParams":
        cfg = dict(cfg or {})
        kw = {}
        for k, v in cfg.items():
            if k not in SyntheticParams.__dataclass_fields__:
                continue
            kw[k] = tuple(v) if isinstance(v, list) else v
        p = SyntheticParams(**kw)
        if p.density <= 0:
            raise ValueError(f"scenes.synthetic.density = {p.density}: must be > 0 points per m^2")
        if p.noise < 0:
            raise ValueError(f"scenes.synthetic.noise = {p.noise}: must be >= 0 metres")
        return p


@dataclass
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    cls: str
    instance: int  # index of the object within (room, class), 1-based as in S3DIS file names
    room: str  # room name, e.g. "office_3"
    color: tuple[int, int, int]
    # Faces to sample/mesh: order -x, +x, -y, +y, -z, +z.
    faces: tuple[bool, bool, bool, bool, bool, bool] = (True,) * 6


@dataclass
class Room:
    name: str
    type: str
    rect: tuple[float, float, float, float]  # interior (x0, y0, x1, y1), inside the walls
    cell: tuple[float, float, float, float]  # the layout cell (wall centre lines)


@dataclass
class Door:
    center: tuple[float, float]
    width: float
    axis: str  # "x": the wall runs along x (door in a horizontal wall); "y": along y
    rooms: tuple[str, str]


@dataclass
class SyntheticArea:
    name: str  # "Area_1"
    number: int
    floor_z: float
    ceiling_z: float
    boxes: list[Box]
    rooms: list[Room]
    doors: list[Door]
    floor_rects: list[tuple[tuple[float, float, float, float], str]]  # (rect, room)
    seed: int
    params: SyntheticParams = field(default_factory=SyntheticParams)

    def room_names(self) -> list[str]:
        return [r.name for r in self.rooms]

    def bounds(self) -> tuple[float, float, float, float]:
        lo = np.array([b.lo for b in self.boxes])
        hi = np.array([b.hi for b in self.boxes])
        return float(lo[:, 0].min()), float(hi[:, 0].max()), float(lo[:, 1].min()), float(hi[:, 1].max())

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "seed": self.seed,
            "floor_z": self.floor_z,
            "ceiling_z": self.ceiling_z,
            "params": asdict(self.params),
            "rooms": [asdict(r) for r in self.rooms],
            "doors": [asdict(d) for d in self.doors],
            "floor_rects": [{"rect": r, "room": n} for r, n in self.floor_rects],
            "boxes": [asdict(b) for b in self.boxes],
        }


# ----------------------------------------------------------------------------------------
# Layout
# ----------------------------------------------------------------------------------------

_ROOM_WIDTH = {
    "office": (3.0, 4.5),
    "conferenceRoom": (6.0, 9.0),
    "pantry": (3.5, 5.0),
    "WC": (2.6, 3.6),
    "storage": (2.2, 3.2),
}
_ROOM_PROBS = {"office": 0.58, "conferenceRoom": 0.14, "pantry": 0.08, "WC": 0.08, "storage": 0.12}
_REQUIRED = ("office", "conferenceRoom", "pantry", "WC", "storage")


def _r(x: float) -> float:
    """Round layout coordinates to the centimetre so the text files are exact."""
    return round(float(x), 2)


class _Builder:
    def __init__(self, name: str, number: int, seed: int, p: SyntheticParams):
        self.name, self.number, self.p = name, number, p
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.boxes: list[Box] = []
        self.rooms: list[Room] = []
        self.doors: list[Door] = []
        self.floor_rects: list[tuple[tuple[float, float, float, float], str]] = []
        self.counters: dict[tuple[str, str], int] = {}
        self.type_count: dict[str, int] = {}
        self.keepout: dict[str, list[tuple[float, float, float, float]]] = {}

    # -- helpers --------------------------------------------------------------------
    def u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def color(self, cls: str, spread: int = 18) -> tuple[int, int, int]:
        base = np.array(BASE_COLORS[cls], dtype=np.int64)
        c = base + self.rng.integers(-spread, spread + 1, size=3)
        return tuple(int(v) for v in np.clip(c, 0, 255))

    def new_instance(self, room: str, cls: str) -> int:
        k = (room, cls)
        self.counters[k] = self.counters.get(k, 0) + 1
        return self.counters[k]

    def add(self, lo, hi, cls, room, instance=None, color=None, faces=None) -> int:
        if instance is None:
            instance = self.new_instance(room, cls)
        lo = tuple(_r(v) if i < 2 else round(float(v), 3) for i, v in enumerate(lo))
        hi = tuple(_r(v) if i < 2 else round(float(v), 3) for i, v in enumerate(hi))
        if any(h - l <= 1e-6 for l, h in zip(lo, hi)):
            return instance
        if faces is None:
            # Hide faces that lie on the floor or against the ceiling: a scanner never sees them.
            faces = [True] * 6
            if lo[2] <= self.floor_z + 1e-6:
                faces[4] = False
            if hi[2] >= self.ceiling_z - 1e-6:
                faces[5] = False
            faces = tuple(faces)
        self.boxes.append(Box(lo, hi, cls, instance, room, color or self.color(cls), faces))
        return instance

    def room_name(self, rtype: str) -> str:
        self.type_count[rtype] = self.type_count.get(rtype, 0) + 1
        return f"{rtype}_{self.type_count[rtype]}"

    # -- the floor ------------------------------------------------------------------
    def build(self) -> SyntheticArea:
        p = self.p
        # Place the area away from the origin, as real scans are, at a non-zero floor height.
        self.x0 = _r(self.u(-25.0, 10.0))
        self.y0 = _r(self.u(-15.0, 10.0))
        self.floor_z = round(self.u(-0.6, 0.6), 3)
        self.ceiling_z = round(self.floor_z + self.u(*p.ceiling_height), 3)
        W = _r(self.u(*p.width_range))
        D = _r(self.u(*p.depth_range))
        X0, Y0 = self.x0, self.y0
        t = p.wall_thickness

        cells: list[tuple[tuple[float, float, float, float], str]] = []  # (rect, type)
        # Main hallway along x.
        wh = _r(self.u(*p.hallway_width))
        yh = _r(Y0 + self.u(0.38, 0.62) * (D - wh))
        # Cross hallways along y: 1 or 2, each through (cross) or on one side only (T).
        n_cross = int(self.rng.integers(1, 3))
        xs = sorted(self.rng.uniform(0.25, 0.75, size=n_cross) if n_cross == 1 else [self.u(0.2, 0.4), self.u(0.6, 0.8)])
        cross = []
        for f in xs:
            wv = _r(self.u(*p.hallway_width))
            xv = _r(X0 + f * (W - wv))
            kind = self.rng.choice(["through", "up", "down"], p=[0.5, 0.25, 0.25])
            cross.append((xv, wv, str(kind)))
        cells.append(((X0, yh, X0 + W, yh + wh), "hallway"))
        # Strips above and below the main hallway, cut by cross hallways that enter them.
        for side, (sy0, sy1) in (("down", (Y0, yh)), ("up", (yh + wh, Y0 + D))):
            cuts = [(X0, None)]
            for xv, wv, kind in cross:
                if kind == "through" or kind == side:
                    cells.append(((xv, sy0, xv + wv, sy1), "hallway"))
                    cuts.append((xv, xv + wv))
            # Blocks between the cuts.
            edges = [X0]
            for c in cuts[1:]:
                edges += [c[0], c[1]]
            edges.append(X0 + W)
            for bx0, bx1 in zip(edges[0::2], edges[1::2]):
                if bx1 - bx0 < 2.0:
                    continue
                self._split_block((bx0, sy0, bx1, sy1), side, cells)

        self._assign_types(cells)
        self._make_rooms_and_walls(cells, (X0, Y0, X0 + W, Y0 + D))
        self._make_doors()
        self._make_floors_ceilings()
        self._make_columns_and_beams()
        for room in self.rooms:
            self._furnish(room)
        return SyntheticArea(
            name=self.name,
            number=self.number,
            floor_z=self.floor_z,
            ceiling_z=self.ceiling_z,
            boxes=self.boxes,
            rooms=self.rooms,
            doors=self.doors,
            floor_rects=self.floor_rects,
            seed=self.seed,
            params=self.p,
        )

    def _split_block(self, rect, side, cells):
        """Rooms along the hallway side of a block; deep blocks get a back row."""
        bx0, by0, bx1, by1 = rect
        depth = by1 - by0
        rows = [(by0, by1)]
        if depth > 10.0:
            front = _r(self.u(4.5, 6.5))
            if side == "up":  # hallway below: front row at the bottom of the block
                rows = [(by0, by0 + front), (by0 + front, by1)]
            else:
                rows = [(by1 - front, by1), (by0, by1 - front)]
        for ry0, ry1 in rows:
            x = bx0
            while bx1 - x > 0.01:
                rtype = str(self.rng.choice(list(_ROOM_PROBS), p=list(_ROOM_PROBS.values())))
                w = _r(self.u(*_ROOM_WIDTH[rtype]))
                if bx1 - x - w < 2.4:  # too little left for another room: take it all
                    w = bx1 - x
                cells.append(((_r(x), ry0, _r(x + w), ry1), rtype))
                x = _r(x + w)

    def _assign_types(self, cells):
        have = {t for _, t in cells}
        rooms = [i for i, (_, t) in enumerate(cells) if t != "hallway"]
        for need in _REQUIRED:
            if need in have:
                continue
            counts = {}
            for _, t in cells:
                counts[t] = counts.get(t, 0) + 1
            cand = [i for i in rooms if cells[i][1] == "office" and counts["office"] > 1] or rooms
            i = int(self.rng.choice(cand))
            cells[i] = (cells[i][0], need)
            have = {t for _, t in cells}

    def _make_rooms_and_walls(self, cells, outer):
        t = self.p.wall_thickness
        self.cells = []
        # Name rooms in a stable order: hallways first (left to right), then the rest.
        order = sorted(range(len(cells)), key=lambda i: (cells[i][1] != "hallway", cells[i][0][1], cells[i][0][0]))
        for i in order:
            rect, rtype = cells[i]
            self.cells.append((rect, rtype, self.room_name(rtype)))
        # Walls on every cell edge except between two hallways (junctions stay open).
        n = len(self.cells)
        self.open_sides: list[set[str]] = [set() for _ in range(n)]
        hsegs: dict[float, list[tuple[float, float, tuple[int, int] | tuple[int]]]] = {}
        vsegs: dict[float, list[tuple[float, float, tuple[int, int] | tuple[int]]]] = {}
        for i in range(n):
            (x0, y0, x1, y1), ti, _ = self.cells[i]
            for j in range(i + 1, n):
                (u0, v0, u1, v1), tj, _ = self.cells[j]
                both_hall = ti == "hallway" and tj == "hallway"
                for yy, ia, ja in ((y1, "top", "bottom"), (y0, "bottom", "top")):
                    if abs(yy - (v0 if ia == "top" else v1)) < 1e-6:
                        a, b = max(x0, u0), min(x1, u1)
                        if b - a > 1e-6:
                            if both_hall:
                                self.open_sides[i].add(ia)
                                self.open_sides[j].add(ja)
                            else:
                                hsegs.setdefault(yy, []).append((a, b, (i, j)))
                for xx, ia, ja in ((x1, "right", "left"), (x0, "left", "right")):
                    if abs(xx - (u0 if ia == "right" else u1)) < 1e-6:
                        a, b = max(y0, v0), min(y1, v1)
                        if b - a > 1e-6:
                            if both_hall:
                                self.open_sides[i].add(ia)
                                self.open_sides[j].add(ja)
                            else:
                                vsegs.setdefault(xx, []).append((a, b, (i, j)))
        # Outer walls: the bounding rectangle.
        X0, Y0, X1, Y1 = outer
        for i, ((x0, y0, x1, y1), _, _) in enumerate(self.cells):
            if abs(y0 - Y0) < 1e-6:
                hsegs.setdefault(y0, []).append((x0, x1, (i,)))
            if abs(y1 - Y1) < 1e-6:
                hsegs.setdefault(y1, []).append((x0, x1, (i,)))
            if abs(x0 - X0) < 1e-6:
                vsegs.setdefault(x0, []).append((y0, y1, (i,)))
            if abs(x1 - X1) < 1e-6:
                vsegs.setdefault(x1, []).append((y0, y1, (i,)))
        self.wall_segs = [("x", c, a, b, owners) for c, segs in hsegs.items() for a, b, owners in segs]
        self.wall_segs += [("y", c, a, b, owners) for c, segs in vsegs.items() for a, b, owners in segs]
        self.wall_segs.sort(key=lambda s: (s[0], s[1], s[2]))
        # Interiors: shrink by half a wall on walled sides, extend by half a wall on open sides.
        for i, ((x0, y0, x1, y1), rtype, name) in enumerate(self.cells):
            op = self.open_sides[i]
            h = t / 2
            rx0 = x0 - h if "left" in op else x0 + h
            rx1 = x1 + h if "right" in op else x1 - h
            ry0 = y0 - h if "bottom" in op else y0 + h
            ry1 = y1 + h if "top" in op else y1 - h
            self.rooms.append(Room(name, rtype, (_r(rx0), _r(ry0), _r(rx1), _r(ry1)), (x0, y0, x1, y1)))
            self.keepout[name] = []

    def _connected_order(self):
        """Room indices with a door plan: every room gets a door to a hallway or to a room already reached."""
        n = len(self.cells)
        adj: dict[int, list[tuple[str, float, float, float, int]]] = {i: [] for i in range(n)}
        for axis, c, a, b, owners in self.wall_segs:
            if len(owners) == 2:
                i, j = owners
                adj[i].append((axis, c, a, b, j))
                adj[j].append((axis, c, a, b, i))
        return adj

    def _make_doors(self):
        p, t = self.p, self.p.wall_thickness
        adj = self._connected_order()
        reached = {i for i, (_, rt, _) in enumerate(self.cells) if rt == "hallway"}
        doors_on: dict[int, list[tuple[float, float]]] = {}  # wall seg index -> door intervals
        seg_index = {(s[0], s[1], s[2], s[3], s[4]): k for k, s in enumerate(self.wall_segs)}
        pending = [i for i in range(len(self.cells)) if i not in reached]
        guard = 0
        while pending and guard < 10 * len(self.cells):
            guard += 1
            progress = False
            for i in list(pending):
                cands = []
                for axis, c, a, b, j in adj[i]:
                    if j not in reached or b - a < p.door_width[1] + 2 * t + 0.6:
                        continue
                    pri = 0 if self.cells[j][1] == "hallway" else 1
                    cands.append((pri, -(b - a), axis, c, a, b, j))
                if not cands:
                    continue
                cands.sort()
                _, _, axis, c, a, b, j = cands[0]
                owners = next(s[4] for s in self.wall_segs if s[0] == axis and s[1] == c and s[2] == a and s[3] == b)
                k = seg_index[(axis, c, a, b, owners)]
                w = _r(self.u(*p.door_width))
                lo, hi = a + t + 0.3, b - t - 0.3 - w
                d0 = _r(self.u(lo, hi)) if hi > lo else _r((a + b - w) / 2)
                doors_on.setdefault(k, []).append((d0, _r(d0 + w)))
                ri, rj = self.cells[i][2], self.cells[j][2]
                ctr = (_r(d0 + w / 2), c) if axis == "x" else (c, _r(d0 + w / 2))
                self.doors.append(Door(ctr, w, axis, (ri, rj)))
                reached.add(i)
                pending.remove(i)
                progress = True
            if not progress:
                break
        # Build the wall boxes, cut by doors (with a lintel above) and windows (outer walls).
        z0, z1 = self.floor_z, self.ceiling_z
        for k, (axis, c, a, b, owners) in enumerate(self.wall_segs):
            room = self.cells[owners[0]][2]
            inst = self.new_instance(room, "wall")
            col = self.color("wall", 8)
            cuts = sorted(doors_on.get(k, []))
            windows = []
            if len(owners) == 1 and self.cells[owners[0]][1] not in ("hallway", "WC", "storage"):
                L = b - a
                nwin = int(L // 3.5)
                for q in range(nwin):
                    wc = a + (q + 0.5) * L / max(nwin, 1)
                    windows.append((_r(wc - 0.6), _r(wc + 0.6)))
            self._wall_with_openings(axis, c, a - t / 2, b + t / 2, cuts, windows, room, inst, col)
            for d0, d1 in cuts:
                # Door leaf, open at 90 degrees into the non-hallway room (or the first owner).
                i, j = owners
                target = i if self.cells[i][1] != "hallway" else j
                rtarget = self.cells[target][0]
                sign = 1.0 if (rtarget[1] + rtarget[3]) / 2 > c and axis == "x" or (rtarget[0] + rtarget[2]) / 2 > c and axis == "y" else -1.0
                dname = self.cells[target][2]
                w = d1 - d0
                leaf_t = 0.04
                if axis == "x":
                    ys = sorted([c + sign * t / 2, c + sign * (t / 2 + w)])
                    self.add((d0, ys[0], z0), (d0 + leaf_t, ys[1], z0 + p.door_height - 0.02), "door", dname)
                    # keep-outs in both rooms in front of the door
                    for rr in (i, j):
                        rn = self.cells[rr][2]
                        self.keepout[rn].append((d0 - 0.4, c - w - 1.0, d1 + 0.4, c + w + 1.0))
                else:
                    xs_ = sorted([c + sign * t / 2, c + sign * (t / 2 + w)])
                    self.add((xs_[0], d0, z0), (xs_[1], d0 + leaf_t, z0 + p.door_height - 0.02), "door", dname)
                    for rr in (i, j):
                        rn = self.cells[rr][2]
                        self.keepout[rn].append((c - w - 1.0, d0 - 0.4, c + w + 1.0, d1 + 0.4))

    def _wall_with_openings(self, axis, c, a, b, doors, windows, room, inst, col):
        """Wall boxes along [a, b] at centre line c, cut by doors (lintel) and windows (sill/head)."""
        t = self.p.wall_thickness
        z0, z1 = self.floor_z, self.ceiling_z
        dh = z0 + self.p.door_height
        sill, head = z0 + 0.9, z0 + 2.1

        def box(s0, s1, h0, h1, cls="wall", inst_=None, color=None, thick=t):
            if axis == "x":
                self.add((s0, c - thick / 2, h0), (s1, c + thick / 2, h1), cls, room, inst_ if inst_ else inst, color or col)
            else:
                self.add((c - thick / 2, s0, h0), (c + thick / 2, s1, h1), cls, room, inst_ if inst_ else inst, color or col)

        # Windows may not overlap doors.
        openings = [(d0, d1, "door") for d0, d1 in doors]
        for w0, w1 in windows:
            if all(w1 < d0 - 0.3 or w0 > d1 + 0.3 for d0, d1 in doors):
                openings.append((w0, w1, "window"))
        openings.sort()
        x = a
        for o0, o1, kind in openings:
            box(x, o0, z0, z1)
            if kind == "door":
                box(o0, o1, dh, z1)
            else:
                box(o0, o1, z0, sill)
                box(o0, o1, head, z1)
                box(o0, o1, sill, head, cls="window", inst_=self.new_instance(room, "window"), color=self.color("window", 10), thick=t / 3)
            x = o1
        box(x, b, z0, z1)

    def _make_floors_ceilings(self):
        t = self.p.wall_thickness
        for room in self.rooms:
            x0, y0, x1, y1 = room.rect
            self.floor_rects.append(((x0, y0, x1, y1), room.name))
            self.add((x0, y0, self.floor_z - 0.05), (x1, y1, self.floor_z), "floor", room.name,
                     faces=(False, False, False, False, False, True))
            self.add((x0, y0, self.ceiling_z), (x1, y1, self.ceiling_z + 0.05), "ceiling", room.name,
                     faces=(False, False, False, False, True, False))
        # Floor (and ceiling) in each door opening, owned by the non-hallway room.
        for d in self.doors:
            owner = d.rooms[0]
            cx, cy = d.center
            hw = d.width / 2
            if d.axis == "x":
                r = (_r(cx - hw), _r(cy - t / 2), _r(cx + hw), _r(cy + t / 2))
            else:
                r = (_r(cx - t / 2), _r(cy - hw), _r(cx + t / 2), _r(cy + hw))
            self.floor_rects.append((r, owner))
            inst = self.counters.get((owner, "floor"), 1)
            self.add((r[0], r[1], self.floor_z - 0.05), (r[2], r[3], self.floor_z), "floor", owner, instance=inst,
                     faces=(False, False, False, False, False, True))

    def _make_columns_and_beams(self):
        z0, z1 = self.floor_z, self.ceiling_z
        for room in self.rooms:
            x0, y0, x1, y1 = room.rect
            if room.type == "hallway":
                # Beams across the hallway every few metres (above the robot, ignored by the plan).
                along_x = (x1 - x0) >= (y1 - y0)
                L = (x1 - x0) if along_x else (y1 - y0)
                n = int(L // 6.0)
                for q in range(n):
                    s = (x0 if along_x else y0) + (q + 0.5) * L / n
                    if along_x:
                        self.add((s - 0.15, y0, z1 - 0.35), (s + 0.15, y1, z1), "beam", room.name)
                    else:
                        self.add((x0, s - 0.15, z1 - 0.35), (x1, s + 0.15, z1), "beam", room.name)
                continue
            if self.rng.random() < 0.35 and (x1 - x0) > 3.2 and (y1 - y0) > 3.2:
                # A column in a corner of the room.
                cs = self.u(0.35, 0.55)
                corners = [(x0, y0), (x1 - cs, y0), (x0, y1 - cs), (x1 - cs, y1 - cs)]
                self.rng.shuffle(corners)
                for cx, cy in corners:
                    fp = (cx, cy, cx + cs, cy + cs)
                    if not self._blocked(room.name, fp, 0.0):
                        self.add((cx, cy, z0), (cx + cs, cy + cs, z1), "column", room.name)
                        self.keepout[room.name].append(fp)
                        break
            if room.type == "conferenceRoom" and self.rng.random() < 0.7:
                along_x = (x1 - x0) >= (y1 - y0)
                if along_x:
                    s = (x0 + x1) / 2
                    self.add((s - 0.2, y0, z1 - 0.4), (s + 0.2, y1, z1), "beam", room.name)
                else:
                    s = (y0 + y1) / 2
                    self.add((x0, s - 0.2, z1 - 0.4), (x1, s + 0.2, z1), "beam", room.name)

    # -- furniture ------------------------------------------------------------------
    def _blocked(self, room: str, fp, gap: float) -> bool:
        x0, y0, x1, y1 = fp
        for k0, k1, k2, k3 in self.keepout[room]:
            if x0 < k2 + gap and x1 > k0 - gap and y0 < k3 + gap and y1 > k1 - gap:
                return True
        return False

    def _inside(self, room: Room, fp, margin: float = 0.0) -> bool:
        x0, y0, x1, y1 = room.rect
        return fp[0] >= x0 + margin - 1e-9 and fp[1] >= y0 + margin - 1e-9 and fp[2] <= x1 - margin + 1e-9 and fp[3] <= y1 - margin + 1e-9

    def _place(self, room: Room, w: float, d: float, against_wall: bool, gap: float, tries: int = 40):
        """A free footprint (x0, y0, x1, y1, facing) of size w x d; facing = direction to room centre."""
        x0, y0, x1, y1 = room.rect
        for _ in range(tries):
            if against_wall:
                side = int(self.rng.integers(0, 4))
                if side in (0, 1):  # bottom / top wall: long side along x
                    fw, fd = w, d
                    if x1 - x0 < fw + 0.1:
                        continue
                    fx = self.u(x0, x1 - fw)
                    fy = y0 if side == 0 else y1 - fd
                    facing = (0.0, 1.0) if side == 0 else (0.0, -1.0)
                else:
                    fw, fd = d, w
                    if y1 - y0 < fd + 0.1:
                        continue
                    fy = self.u(y0, y1 - fd)
                    fx = x0 if side == 2 else x1 - fw
                    facing = (1.0, 0.0) if side == 2 else (-1.0, 0.0)
                fp = (fx, fy, fx + fw, fy + fd)
            else:
                if x1 - x0 < w + 2 * gap or y1 - y0 < d + 2 * gap:
                    return None
                fx = self.u(x0 + gap, x1 - gap - w)
                fy = self.u(y0 + gap, y1 - gap - d)
                fp = (fx, fy, fx + w, fy + d)
                facing = (0.0, 0.0)
            if self._inside(room, fp) and not self._blocked(room.name, fp, gap):
                return fp, facing
        return None

    def _claim(self, room: Room, fp, pad: float = 0.0):
        self.keepout[room.name].append((fp[0] - pad, fp[1] - pad, fp[2] + pad, fp[3] + pad))

    def _table(self, room: Room, fp, top=0.74):
        z0 = self.floor_z
        inst = self.new_instance(room.name, "table")
        col = self.color("table")
        x0, y0, x1, y1 = fp
        self.add((x0, y0, z0 + top - 0.04), (x1, y1, z0 + top), "table", room.name, inst, col)
        lw = 0.05
        for lx, ly in ((x0 + 0.03, y0 + 0.03), (x1 - 0.03 - lw, y0 + 0.03), (x0 + 0.03, y1 - 0.03 - lw), (x1 - 0.03 - lw, y1 - 0.03 - lw)):
            self.add((lx, ly, z0), (lx + lw, ly + lw, z0 + top - 0.04), "table", room.name, inst, col)

    def _chair(self, room: Room, cx, cy, facing):
        """A chair centred at (cx, cy) whose sitter faces ``facing`` (unit axis vector)."""
        z0 = self.floor_z
        inst = self.new_instance(room.name, "chair")
        col = self.color("chair")
        s = 0.23
        fp = (cx - s, cy - s, cx + s, cy + s)
        if not self._inside(room, fp) or self._blocked(room.name, fp, 0.0):
            self.counters[(room.name, "chair")] -= 1
            return
        self.add((cx - 0.25, cy - 0.25, z0), (cx + 0.25, cy + 0.25, z0 + 0.06), "chair", room.name, inst, col)
        self.add((cx - 0.03, cy - 0.03, z0 + 0.06), (cx + 0.03, cy + 0.03, z0 + 0.43), "chair", room.name, inst, col)
        self.add((cx - s, cy - s, z0 + 0.43), (cx + s, cy + s, z0 + 0.48), "chair", room.name, inst, col)
        fx, fy = facing
        bx, by = cx - fx * (s - 0.03), cy - fy * (s - 0.03)
        if abs(fx) > 0:
            self.add((bx - 0.03, cy - s, z0 + 0.48), (bx + 0.03, cy + s, z0 + 0.9), "chair", room.name, inst, col)
        else:
            self.add((cx - s, by - 0.03, z0 + 0.48), (cx + s, by + 0.03, z0 + 0.9), "chair", room.name, inst, col)
        self._claim(room, fp)

    def _block(self, room: Room, fp, h, cls):
        z0 = self.floor_z
        self.add((fp[0], fp[1], z0), (fp[2], fp[3], z0 + h), cls, room.name)
        self._claim(room, fp)

    def _board(self, room: Room):
        x0, y0, x1, y1 = room.rect
        z0 = self.floor_z
        w = min(self.u(1.2, 2.4), (x1 - x0) - 1.0)
        if w < 0.8:
            return
        fx = self.u(x0 + 0.3, x1 - 0.3 - w)
        side = self.rng.random() < 0.5
        fy0, fy1 = (y0, y0 + 0.03) if side else (y1 - 0.03, y1)
        fp = (fx, fy0, fx + w, fy1)
        if self._blocked(room.name, fp, 0.0):
            return
        self.add((fp[0], fp[1], z0 + 0.9), (fp[2], fp[3], z0 + 2.0), "board", room.name)
        self._claim(room, (fp[0], fp[1] - 0.3 if not side else fp[1], fp[2], fp[3] + 0.3 if side else fp[3]))

    def _sofa(self, room: Room):
        r = self._place(room, self.u(1.6, 2.2), 0.85, True, 0.0)
        if r is None:
            return
        fp, facing = r
        z0 = self.floor_z
        inst = self.new_instance(room.name, "sofa")
        col = self.color("sofa")
        self.add((fp[0], fp[1], z0), (fp[2], fp[3], z0 + 0.42), "sofa", room.name, inst, col)
        fx, fy = facing
        if fy > 0:
            back = (fp[0], fp[1], fp[2], fp[1] + 0.2)
        elif fy < 0:
            back = (fp[0], fp[3] - 0.2, fp[2], fp[3])
        elif fx > 0:
            back = (fp[0], fp[1], fp[0] + 0.2, fp[3])
        else:
            back = (fp[2] - 0.2, fp[1], fp[2], fp[3])
        self.add((back[0], back[1], z0 + 0.42), (back[2], back[3], z0 + 0.85), "sofa", room.name, inst, col)
        self._claim(room, fp)

    def _desk_with_chair(self, room: Room):
        w, d = self.u(1.2, 1.6), self.u(0.6, 0.8)
        r = self._place(room, w, d, True, 0.0)
        if r is None:
            return
        fp, facing = r
        self._table(room, fp)
        self._claim(room, fp)
        cx, cy = (fp[0] + fp[2]) / 2, (fp[1] + fp[3]) / 2
        fx, fy = facing
        ext = (fp[3] - fp[1]) / 2 if fy else (fp[2] - fp[0]) / 2
        self._chair(room, cx + fx * (ext + 0.35), cy + fy * (ext + 0.35), (-fx, -fy))

    def _furnish(self, room: Room):
        x0, y0, x1, y1 = room.rect
        rt = room.type
        area = (x1 - x0) * (y1 - y0)
        if rt == "office":
            for _ in range(1 if area < 14 else 2):
                self._desk_with_chair(room)
            if self.rng.random() < 0.8:
                r = self._place(room, self.u(0.8, 1.2), 0.35, True, 0.0)
                if r:
                    self._block(room, r[0], self.u(1.7, 2.1), "bookcase")
            if self.rng.random() < 0.4:
                self._board(room)
            for _ in range(int(self.rng.integers(1, 4))):
                s = self.u(0.3, 0.6)
                r = self._place(room, s, s, True, 0.0)
                if r:
                    self._block(room, r[0], self.u(0.3, 0.8), "clutter")
        elif rt == "conferenceRoom":
            tw = max(1.2, (x1 - x0) - 2.6)
            td = max(0.9, min(1.6, (y1 - y0) - 2.6))
            if (y1 - y0) > (x1 - x0):
                tw, td = max(0.9, min(1.6, (x1 - x0) - 2.6)), max(1.2, (y1 - y0) - 2.6)
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            fp = (cx - tw / 2, cy - td / 2, cx + tw / 2, cy + td / 2)
            if self._inside(room, fp, 1.2) and not self._blocked(room.name, fp, 0.8):
                self._table(room, fp)
                self._claim(room, fp)
                n_long = int(tw // 0.75)
                for q in range(n_long):
                    px = fp[0] + (q + 0.5) * tw / n_long
                    self._chair(room, px, fp[1] - 0.35, (0.0, 1.0))
                    self._chair(room, px, fp[3] + 0.35, (0.0, -1.0))
            self._board(room)
            if self.rng.random() < 0.5:
                self._sofa(room)
        elif rt == "hallway":
            if self.rng.random() < 0.5:
                self._sofa(room)
            for _ in range(int(self.rng.integers(0, 3))):
                s = self.u(0.3, 0.5)
                r = self._place(room, s, s, True, 0.0)
                if r:
                    self._block(room, r[0], self.u(0.4, 1.2), "clutter")
            if self.rng.random() < 0.4:
                r = self._place(room, self.u(0.8, 1.2), 0.35, True, 0.0)
                if r:
                    self._block(room, r[0], self.u(1.0, 2.0), "bookcase")
        elif rt == "pantry":
            r = self._place(room, min(2.4, (x1 - x0) - 0.6), 0.6, True, 0.0)
            if r:
                self._table(room, r[0], top=0.9)
                self._claim(room, r[0])
            r = self._place(room, 0.8, 0.8, False, 0.9)
            if r:
                fp = r[0]
                self._table(room, fp)
                self._claim(room, fp)
                c = ((fp[0] + fp[2]) / 2, (fp[1] + fp[3]) / 2)
                self._chair(room, c[0], fp[1] - 0.35, (0.0, 1.0))
                self._chair(room, c[0], fp[3] + 0.35, (0.0, -1.0))
            for _ in range(2):
                r = self._place(room, 0.6, 0.6, True, 0.0)
                if r:
                    self._block(room, r[0], self.u(0.8, 1.8), "clutter")
        elif rt == "WC":
            for _ in range(int(self.rng.integers(1, 3))):
                r = self._place(room, self.u(0.9, 1.4), 0.5, True, 0.0)
                if r:
                    self._block(room, r[0], 0.85, "clutter")
        elif rt == "storage":
            for _ in range(int(self.rng.integers(2, 5))):
                r = self._place(room, self.u(0.8, 1.4), 0.4, True, 0.0)
                if r:
                    self._block(room, r[0], self.u(1.8, 2.2), "bookcase")
            for _ in range(int(self.rng.integers(1, 4))):
                s = self.u(0.3, 0.7)
                r = self._place(room, s, s, True, 0.0)
                if r:
                    self._block(room, r[0], self.u(0.3, 1.0), "clutter")


def generate_area(name: str = "Area_1", seed: int = 0, params: SyntheticParams | None = None) -> SyntheticArea:
    """The synthetic area ``name`` (``Area_<k>``) for a base seed; each area gets its own layout."""
    params = params or SyntheticParams()
    head, _, num = name.rpartition("_")
    if head != "Area" or not num.isdigit():
        raise ValueError(f"synthetic area name {name!r}: expected 'Area_<number>', e.g. 'Area_1'")
    return _Builder(name, int(num), derive_seed(seed, "synthetic", name), params).build()


# ----------------------------------------------------------------------------------------
# Sampling points and meshing
# ----------------------------------------------------------------------------------------

# For face k (-x, +x, -y, +y, -z, +z): the fixed axis, its side, and the two in-plane axes.
_FACES = [(0, 0, 1, 2), (0, 1, 1, 2), (1, 0, 0, 2), (1, 1, 0, 2), (2, 0, 0, 1), (2, 1, 0, 1)]


def _face_points(lo, hi, k, density, rng):
    """Jittered-grid samples on face k of a box: every cell of side 1/sqrt(density) gets one."""
    fixed, side, a, b = _FACES[k]
    la, lb = hi[a] - lo[a], hi[b] - lo[b]
    s = 1.0 / math.sqrt(density)
    na, nb = max(1, int(math.ceil(la / s))), max(1, int(math.ceil(lb / s)))
    ia, ib = np.meshgrid(np.arange(na), np.arange(nb), indexing="ij")
    pa = lo[a] + (ia.ravel() + rng.random(na * nb)) * (la / na)
    pb = lo[b] + (ib.ravel() + rng.random(na * nb)) * (lb / nb)
    pts = np.empty((na * nb, 3))
    pts[:, a] = pa
    pts[:, b] = pb
    pts[:, fixed] = hi[fixed] if side else lo[fixed]
    normal = np.zeros(3)
    normal[fixed] = 1.0 if side else -1.0
    return pts, normal


def sample_room_points(area: SyntheticArea, room: str, seed: int) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """Points of one room as ``{"<class>_<j>": [(xyz (n,3) float64, rgb (n,3) uint8), ...]}``.

    Floor points under objects that stand on the floor are removed (a scanner cannot see
    there), so the floor plan's "unknown counts as busy" rule applies as on real scans.
    """
    p = area.params
    rng = np.random.default_rng(derive_seed(seed, "points", area.name, room))
    resting = [b for b in area.boxes if b.room == room and b.cls not in ("floor", "ceiling", "beam")
               and b.lo[2] <= area.floor_z + 1e-6]
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for b in area.boxes:
        if b.room != room:
            continue
        lo, hi = np.array(b.lo, float), np.array(b.hi, float)
        chunks = []
        for k in range(6):
            if not b.faces[k]:
                continue
            pts, normal = _face_points(lo, hi, k, p.density, rng)
            if b.cls == "floor" and resting:
                keep = np.ones(len(pts), bool)
                for r in resting:
                    keep &= ~((pts[:, 0] > r.lo[0]) & (pts[:, 0] < r.hi[0]) & (pts[:, 1] > r.lo[1]) & (pts[:, 1] < r.hi[1]))
                pts = pts[keep]
            if p.noise > 0:
                pts = pts + normal * rng.normal(0.0, p.noise, size=(len(pts), 1))
            chunks.append(pts)
        if not chunks:
            continue
        xyz = np.concatenate(chunks)
        shade = rng.integers(-10, 11, size=(len(xyz), 1))
        rgb = np.clip(np.array(b.color)[None, :] + shade, 0, 255).astype(np.uint8)
        out.setdefault(f"{b.cls}_{b.instance}", []).append((xyz, rgb))
    return out


def _box_mesh(b: Box, tile: float, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangles of a box's visible faces, large faces split into tiles with jittered colours."""
    lo, hi = np.array(b.lo, float), np.array(b.hi, float)
    verts, tris, cols = [], [], []
    n = 0
    base = np.array(b.color, dtype=np.int64)
    for k in range(6):
        if not b.faces[k]:
            continue
        fixed, side, a, c = _FACES[k]
        la, lc = hi[a] - lo[a], hi[c] - lo[c]
        na, nc = max(1, int(math.ceil(la / tile))), max(1, int(math.ceil(lc / tile)))
        ga = lo[a] + np.arange(na + 1) * (la / na)
        gc = lo[c] + np.arange(nc + 1) * (lc / nc)
        for i in range(na):
            for j in range(nc):
                q = np.zeros((4, 3))
                q[:, a] = [ga[i], ga[i + 1], ga[i + 1], ga[i]]
                q[:, c] = [gc[j], gc[j], gc[j + 1], gc[j + 1]]
                q[:, fixed] = hi[fixed] if side else lo[fixed]
                # Counter-clockwise seen from outside (normal = outward).
                e1, e2 = q[1] - q[0], q[2] - q[0]
                nrm = np.cross(e1, e2)
                want = np.zeros(3)
                want[fixed] = 1.0 if side else -1.0
                order = [0, 1, 2, 0, 2, 3] if nrm @ want > 0 else [0, 2, 1, 0, 3, 2]
                verts.append(q)
                tris.append(np.array(order).reshape(2, 3) + n)
                jitter = rng.integers(-12, 13) if na * nc > 1 else 0
                cols.append(np.repeat(np.clip(base + jitter, 0, 255)[None, :], 4, axis=0))
                n += 4
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3), np.uint8)
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(cols).astype(np.uint8)


def area_mesh(area: SyntheticArea, tile: float = 0.5) -> tuple[LabelledMesh, list[str]]:
    """The area as a labelled triangle mesh (world frame, z up) and one material name per face.

    Material names follow 2D-3D-S: ``class_instance_roomType_roomNum_areaNum``. The room ids
    in the mesh are those of :func:`indoornav.classes.room_ids`.
    """
    from ..classes import room_ids, split_room_name

    rids = room_ids(area.room_names())
    rng = np.random.default_rng(derive_seed(area.seed, "mesh", area.name))
    V, T, C, cls, inst, room, names = [], [], [], [], [], [], []
    n = 0
    inst_ids: dict[tuple[str, str, int], int] = {}
    for b in area.boxes:
        v, t, c = _box_mesh(b, tile, rng)
        if len(t) == 0:
            continue
        key = (b.room, b.cls, b.instance)
        iid = inst_ids.setdefault(key, len(inst_ids) + 1)
        rtype, rnum = split_room_name(b.room)
        V.append(v)
        T.append(t + n)
        C.append(c)
        cls.append(np.full(len(t), CLASS_ID[b.cls]))
        inst.append(np.full(len(t), iid))
        room.append(np.full(len(t), rids[b.room]))
        names += [f"{b.cls}_{b.instance}_{rtype}_{rnum}_{area.number}"] * len(t)
        n += len(v)
    mesh = LabelledMesh(
        vertices=np.concatenate(V),
        triangles=np.concatenate(T),
        vertex_colors=np.concatenate(C),
        face_cls=np.concatenate(cls),
        face_instance=np.concatenate(inst),
        face_room=np.concatenate(room),
    )
    return mesh, names


# ----------------------------------------------------------------------------------------
# Ground truth
# ----------------------------------------------------------------------------------------


def ground_truth_free(
    area: SyntheticArea,
    origin: tuple[float, float],
    shape: tuple[int, int],
    resolution: float,
    robot_height: float,
    floor_epsilon: float = 0.08,
    ignored_classes=DEFAULT_IGNORED_CLASSES,
    tolerance: float | None = None,
) -> np.ndarray:
    """The exact free-space raster on a given grid (ROS convention, row 0 at the top).

    A cell is free when its centre lies on a floor rectangle, outside every footprint of an
    object standing on the floor, and the cell does not touch the footprint of any object
    (not ignored) that reaches into the band ``(floor + floor_epsilon, floor + robot_height)``.
    Footprints are grown by ``tolerance`` (default 3 x the noise) for the scanner noise.
    """
    h, w = shape
    ox, oy = origin
    tol = 3 * area.params.noise if tolerance is None else tolerance
    lo_band, hi_band = area.floor_z + floor_epsilon, area.floor_z + robot_height
    cx = ox + (np.arange(w) + 0.5) * resolution
    cy = oy + (h - np.arange(h) - 0.5) * resolution
    floor = np.zeros((h, w), bool)

    def span(a0, a1, o, n):
        # Cell indices whose [o + i r, o + (i+1) r] intersects (a0, a1) (open interval).
        i0 = int(np.floor((a0 - o) / resolution))
        i1 = int(np.ceil((a1 - o) / resolution))
        return max(i0, 0), min(i1, n)

    for (x0, y0, x1, y1), _ in area.floor_rects:
        mx = (cx > x0) & (cx < x1)
        my = (cy > y0) & (cy < y1)
        floor |= my[:, None] & mx[None, :]
    busy = np.zeros((h, w), bool)
    for b in area.boxes:
        if b.cls in ignored_classes:
            continue
        resting = b.lo[2] <= area.floor_z + 1e-6
        in_band = b.hi[2] > lo_band and b.lo[2] < hi_band
        if resting:
            mx = (cx > b.lo[0]) & (cx < b.hi[0])
            my = (cy > b.lo[1]) & (cy < b.hi[1])
            floor &= ~(my[:, None] & mx[None, :])
        if not in_band:
            continue
        c0, c1 = span(b.lo[0] - tol, b.hi[0] + tol, ox, w)
        # rows: y increases upwards; row = h - 1 - floor((y - oy)/res)
        j0, j1 = span(b.lo[1] - tol, b.hi[1] + tol, oy, h)
        if c1 > c0 and j1 > j0:
            busy[h - j1 : h - j0, c0:c1] = True
    return floor & ~busy


# ----------------------------------------------------------------------------------------
# Writing the S3DIS / 2D-3D-S layout
# ----------------------------------------------------------------------------------------


def format_points(xyz: np.ndarray, rgb: np.ndarray) -> bytes:
    """S3DIS lines ``x y z r g b\\n`` (3-decimal metres, integer colours), vectorised.

    Equivalent to ``"%.3f %.3f %.3f %d %d %d"`` per line, but built as a byte matrix in numpy
    (tens of millions of lines per minute instead of a Python loop per line).
    """
    n = len(xyz)
    if n == 0:
        return b""
    mm = np.rint(np.asarray(xyz, np.float64) * 1000.0).astype(np.int64)
    cols = []
    for k in range(3):
        cols.append(_fixed3(mm[:, k]))
        cols.append(np.full((n, 1), ord(" "), np.uint8))
    for k in range(3):
        cols.append(_int_field(np.asarray(rgb[:, k], np.int64)))
        cols.append(np.full((n, 1), ord(" ") if k < 2 else ord("\n"), np.uint8))
    mat = np.concatenate(cols, axis=1)
    return mat[mat != 0].tobytes()


def _digits(v: np.ndarray, width: int) -> np.ndarray:
    """(n, width) ASCII digits of non-negative ints, left-padded with NUL (0) bytes."""
    out = np.zeros((len(v), width), np.uint8)
    x = v.copy()
    for i in range(width - 1, -1, -1):
        d = x % 10
        out[:, i] = d + ord("0")
        x //= 10
        if i < width - 1:
            # Strip leading zeros (keep at least one digit).
            lead = (x == 0) & (d == 0) & (v < 10 ** (width - 1 - i))
            out[lead, i] = 0
    return out


def _int_field(v: np.ndarray) -> np.ndarray:
    return _digits(np.clip(v, 0, 999), 3)


def _fixed3(mm: np.ndarray) -> np.ndarray:
    """Fixed-point thousandths -> ``-12.345`` as NUL-padded ASCII."""
    neg = mm < 0
    a = np.abs(mm)
    ip, fp = a // 1000, a % 1000
    width = max(1, len(str(int(ip.max())))) if len(ip) else 1
    sign = np.where(neg, ord("-"), 0).astype(np.uint8)[:, None]
    frac = np.stack([(fp // 100) % 10, (fp // 10) % 10, fp % 10], axis=1).astype(np.uint8) + ord("0")
    dot = np.full((len(mm), 1), ord("."), np.uint8)
    return np.concatenate([sign, _digits(ip, width), dot, frac], axis=1)


def write_area(area: SyntheticArea, s3dis_root: str | os.PathLike, mesh_root: str | os.PathLike | None = None, seed: int = 0) -> dict[str, Any]:
    """Write ``<s3dis_root>/Area_k/...`` (points) and ``<mesh_root>/area_k/3d/semantic.obj``.

    Files are written atomically; the area directory is complete once ``ground_truth.json``
    exists (written last).
    """
    root = Path(s3dis_root) / area.name
    n_points = 0
    for room in area.rooms:
        rdir = root / room.name
        ann = rdir / "Annotations"
        ann.mkdir(parents=True, exist_ok=True)
        objs = sample_room_points(area, room.name, seed)
        blobs = []
        for key in sorted(objs, key=lambda k: (k.rsplit("_", 1)[0], int(k.rsplit("_", 1)[1]))):
            xyz = np.concatenate([c[0] for c in objs[key]])
            rgb = np.concatenate([c[1] for c in objs[key]])
            data = format_points(xyz, rgb)
            blobs.append(data)
            n_points += len(xyz)
            _write(ann / f"{key}.txt", data)
        _write(rdir / f"{room.name}.txt", b"".join(blobs))
    if mesh_root is not None:
        from .stanford2d3ds import write_semantic_obj

        mesh, names = area_mesh(area)
        # 2D-3D-S names the folder area_N; we keep the area's own name so that the workflow's
        # paths carry one wildcard (the OBJ reader accepts both).
        obj = Path(mesh_root) / area.name / "3d" / "semantic.obj"
        write_semantic_obj(mesh, names, obj)
    write_json_atomic(root / "ground_truth.json", area.to_json())
    return {"area": area.name, "n_points": n_points, "n_rooms": len(area.rooms), "n_boxes": len(area.boxes)}


def _write(path: Path, data: bytes) -> None:
    with atomic_path(path, suffix=".part") as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def load_ground_truth(path: str | os.PathLike) -> SyntheticArea:
    """Read ``ground_truth.json`` back into a :class:`SyntheticArea`."""
    d = json.loads(Path(path).read_text())
    params = SyntheticParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["params"].items()})
    return SyntheticArea(
        name=d["name"],
        number=int(d["name"].rsplit("_", 1)[1]),
        floor_z=d["floor_z"],
        ceiling_z=d["ceiling_z"],
        boxes=[Box(tuple(b["lo"]), tuple(b["hi"]), b["cls"], b["instance"], b["room"], tuple(b["color"]), tuple(b["faces"])) for b in d["boxes"]],
        rooms=[Room(r["name"], r["type"], tuple(r["rect"]), tuple(r["cell"])) for r in d["rooms"]],
        doors=[Door(tuple(x["center"]), x["width"], x["axis"], tuple(x["rooms"])) for x in d["doors"]],
        floor_rects=[(tuple(f["rect"]), f["room"]) for f in d["floor_rects"]],
        seed=d["seed"],
        params=params,
    )


# ----------------------------------------------------------------------------------------
# Stage entry points (called by workflow/scripts)
# ----------------------------------------------------------------------------------------


def synthesize(area: str, seed: int, params: dict | None, s3dis_root, mesh_root) -> dict[str, Any]:
    """Generate and write one synthetic area (points, mesh, ground truth)."""
    import logging

    log = logging.getLogger(__name__)
    p = SyntheticParams.from_config(params)
    a = generate_area(area, seed=seed, params=p)
    x0, x1, y0, y1 = a.bounds()
    log.info("%s: %.1f x %.1f m, %d rooms, %d doors, %d boxes", area, x1 - x0, y1 - y0, len(a.rooms), len(a.doors), len(a.boxes))
    info = write_area(a, s3dis_root, mesh_root, seed=seed)
    log.info("%s: wrote %d points", area, info["n_points"])
    return info


def check_floorplan(floorplan_yaml, truth_json, out_json) -> dict[str, Any]:
    """IoU of a floor plan's free space against the synthetic ground truth, written as JSON."""
    from ..floorplan import FloorPlan, free_space_iou

    plan = FloorPlan.load(floorplan_yaml)
    area = load_ground_truth(truth_json)
    meta = plan.meta
    gt = ground_truth_free(
        area, plan.origin, plan.shape, plan.resolution, float(meta["robot_height"]),
        float(meta["floor_epsilon"]), tuple(meta["ignored_classes"]),
    )
    res = {
        "area": area.name,
        "resolution": plan.resolution,
        "iou": free_space_iou(plan.free, gt),
        "free_cells": int(plan.free.sum()),
        "true_free_cells": int(gt.sum()),
        "false_free": int((plan.free & ~gt).sum()),
        "false_busy": int((gt & ~plan.free).sum()),
        "floor_z_estimated": float(meta["floor_z"]),
        "floor_z_true": area.floor_z,
    }
    write_json_atomic(out_json, res)
    return res


# ----------------------------------------------------------------------------------------
# Sparse, occluded scans (real scans as they come), for tests and benchmarks
# ----------------------------------------------------------------------------------------


def _segment_hits_box(p0: np.ndarray, p1: np.ndarray, lo, hi) -> np.ndarray:
    """Segments p0[i] -> p1 (one point) that pass through the open box (lo, hi): slab test."""
    d = p1[None, :] - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (np.asarray(lo)[None, :] - p0) / d
        t1 = (np.asarray(hi)[None, :] - p0) / d
    tmin = np.where(np.isnan(t0), -np.inf, np.minimum(t0, t1))
    tmax = np.where(np.isnan(t1), np.inf, np.maximum(t0, t1))
    # A zero direction component outside the slab never enters it.
    inside = (p0 > np.asarray(lo)[None, :]) & (p0 < np.asarray(hi)[None, :])
    tmin = np.where((d == 0) & ~inside, np.inf, tmin)
    enter = np.clip(tmin.max(axis=1), 0.0, None)
    leave = np.minimum(tmax.min(axis=1), 1.0)
    return enter < leave - 1e-9


def sparse_scan_points(
    area: SyntheticArea,
    floor_density: float = 100.0,
    scanner_height: float = 1.4,
    seed: int = 0,
):
    """The area as a sparse, occluded scan: a points.parquet table (x, y, z, r, g, b, cls, instance, room).

    Points are sampled at ``area.params.density`` and kept at random down to ``floor_density``
    points per m^2 (every class alike). One scanner stands at each room's centre, at
    ``scanner_height`` above the floor: a floor point whose line of sight to its room's scanner
    passes through any object of that room (tables, chairs, bookcases, ...) is in the scan
    shadow and removed, as on a real single-station scan.
    """
    import pyarrow as pa

    from ..classes import room_ids

    rng = np.random.default_rng(derive_seed(seed, "sparse_scan", area.name))
    keep_p = min(1.0, floor_density / area.params.density)
    ids = room_ids(area.room_names())
    cols = {k: [] for k in ("x", "y", "z", "r", "g", "b", "cls", "instance", "room")}
    inst = 0
    for room in area.rooms:
        x0, y0, x1, y1 = room.rect
        scanner = np.array([(x0 + x1) / 2, (y0 + y1) / 2, area.floor_z + scanner_height])
        blockers = [b for b in area.boxes if b.room == room.name and b.cls not in ("floor", "ceiling", "wall", "beam")
                    and b.lo[2] < scanner[2] and not (np.all(scanner > b.lo) and np.all(scanner < b.hi))]
        objs = sample_room_points(area, room.name, seed)
        for key in sorted(objs):
            cls_name = key.rsplit("_", 1)[0]
            xyz = np.concatenate([c[0] for c in objs[key]])
            rgb = np.concatenate([c[1] for c in objs[key]])
            sel = rng.random(len(xyz)) < keep_p
            xyz, rgb = xyz[sel], rgb[sel]
            if cls_name == "floor" and blockers and len(xyz):
                hidden = np.zeros(len(xyz), bool)
                for b in blockers:
                    hidden |= _segment_hits_box(xyz, scanner, b.lo, b.hi)
                xyz, rgb = xyz[~hidden], rgb[~hidden]
            inst += 1
            n = len(xyz)
            for j, k in enumerate("xyz"):
                cols[k].append(xyz[:, j].astype(np.float32))
            for j, k in enumerate("rgb"):
                cols[k].append(rgb[:, j].astype(np.uint8))
            cols["cls"].append(np.full(n, CLASS_ID[cls_name], np.uint8))
            cols["instance"].append(np.full(n, inst, np.int32))
            cols["room"].append(np.full(n, ids[room.name], np.int32))
    return pa.table({k: np.concatenate(v) for k, v in cols.items()})
