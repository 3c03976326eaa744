"""Motion planning on a floor plan: clearance, geodesic distances, OMPL planning, episode sampling.

The robot is a disk of radius ``robot_radius``; it needs ``required = robot_radius + margin``
of free space around its centre. Validity is *continuous* and holds at every resolution:

* the exact clearance of a point is its Euclidean distance to the nearest busy cell (a
  ``res x res`` square; everything outside the raster counts as busy):
  :meth:`ClearanceMap.clearance_exact`;
* a cell is *valid* when the distance from its whole square to the nearest busy square is
  ``>= required + step / 2`` (an exact distance transform of the busy cells dilated by one
  cell), so every point of a valid cell has exact clearance ``>= required + step / 2``; the
  check step is ``step = min(res / 2, 2.5 cm)`` (``ClearanceMap.check_step``);
* a point is valid when its cell is; a segment (``motion_valid``, ``path_valid``, OMPL's
  motion checks) when points every ``<= step`` along it are: every point of the segment is
  then within ``step / 2`` of a checked point, so its exact clearance is ``>= required``.

The valid cells are the *inflated* free space: obstacles thickened by the robot radius plus
the margin, as the paper thickens the walls (section 6). Cells marked unknown (a ROS map's
grey 205 cells, ``unknown=``) count as busy for the robot but are reported as unknown.

Pieces other stages reuse:

* :class:`ClearanceMap` -- ``is_valid(x, y)`` (vectorised), ``motion_valid(p0, p1)``,
  ``clearance_at``, ``clearance_exact``, ``nearest_valid``; the closed-loop simulator detects
  collisions with it.
* :func:`geodesic_distance_field` -- shortest feasible distance (metres, ``inf`` where
  unreachable) from every cell to a goal on the inflated map; SPL's d0 in the evaluation.
* :func:`shortest_route` -- the geodesic path between two points (the planner's guide).
* :func:`sample_pairs` -- random start/goal episodes as Habitat's PointNav generator draws them.
* :class:`PathPlanner` -- OMPL RRT-Connect guided by the shortest route (default) or plain,
  plus the post-processing that keeps paths short and near the middle of free space.

Geodesic field: exact shortest paths on the 16-connected grid graph of valid cell centres
(8 neighbours plus the 8 knight moves; a diagonal or knight move needs the cells it crosses
valid), by SciPy's Dijkstra (``scipy.sparse.csgraph``) on a graph built once per map and
cached. The 16-neighbourhood overestimates a straight Euclidean distance by at most 2.75 %
(about 1 % on average).
"""

from __future__ import annotations

import logging
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .floorplan import FloorPlan

log = logging.getLogger(__name__)

__all__ = [
    "PlanningError",
    "ClearanceMap",
    "geodesic_distance_field",
    "geodesic_distance",
    "shortest_route",
    "field_value",
    "PlannerParams",
    "PlanResult",
    "PathPlanner",
    "Episode",
    "sample_pairs",
    "planner_names",
    "seed_ompl",
    "path_length",
    "resample_polyline",
    "habitat_ratio_keep_probability",
    "GUIDES",
]


class PlanningError(ValueError):
    """Bad input for planning (a point in an obstacle, an unknown planner, ...)."""


# ----------------------------------------------------------------------------------------
# Clearance and validity
# ----------------------------------------------------------------------------------------

_SQRT_HALF = math.sqrt(0.5)
_MAX_CHECK_STEP = 0.025  # m


def _check_step(res: float) -> float:
    return min(0.5 * float(res), _MAX_CHECK_STEP)
_KNN = 16  # nearest busy-cell centres examined per point by clearance_exact


@dataclass
class ClearanceMap:
    """Clearance (metres) of every cell of a floor plan and the robot-disk validity test."""

    plan: FloorPlan
    robot_radius: float
    margin: float
    clearance: np.ndarray  # (H, W) float64 m: cell centre to the nearest busy cell centre, minus res / 2
    valid: np.ndarray  # (H, W) bool: cell_clearance >= required + check_step / 2
    cell_clearance: np.ndarray | None = None  # (H, W) float64 m: exact distance of the cell's square to busy
    unknown: np.ndarray | None = None  # (H, W) bool: unknown cells (busy for the robot)
    _components: np.ndarray | None = field(default=None, repr=False)
    _grad: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    _lut: tuple | None = field(default=None, repr=False)  # scalar fast path (valid is not changed later)
    _field_cache: dict = field(default_factory=dict, repr=False)  # graphs and recent fields

    @staticmethod
    def from_floorplan(plan: FloorPlan, robot_radius: float = 0.18, margin: float = 0.05,
                       unknown: np.ndarray | None = None) -> "ClearanceMap":
        """Clearance and validity of ``plan``; ``unknown`` (default: ``plan.unknown`` when the
        plan has one) marks cells of unknown occupancy, busy for the robot, reported as unknown."""
        import cv2

        for key, v in (("robot.radius", robot_radius), ("trajectories.margin", margin)):
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise PlanningError(f"{key} = {v!r}: must be a non-negative number of metres")
        free = np.asarray(plan.free, bool)
        if unknown is None:
            unknown = getattr(plan, "unknown", None)
        if unknown is not None:
            unknown = np.asarray(unknown, bool)
            if unknown.shape != free.shape:
                raise PlanningError(f"unknown mask of shape {unknown.shape} does not match the floor plan {free.shape}")
            unknown = unknown & ~free
            if not unknown.any():
                unknown = None
        res = float(plan.resolution)
        padded = np.zeros((free.shape[0] + 2, free.shape[1] + 2), np.uint8)
        padded[1:-1, 1:-1] = free
        dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        clearance = np.maximum(dist.astype(np.float64) - 0.5, 0.0) * res
        clearance[~free] = 0.0
        # square-to-square distance: a busy cell at (dr, dc) cells is res * hypot(max(|dr| - 1, 0),
        # max(|dc| - 1, 0)) away = the centre distance to the busy cells dilated by one cell
        busy_dil = cv2.dilate((padded == 0).astype(np.uint8), np.ones((3, 3), np.uint8))
        sq = cv2.distanceTransform((busy_dil == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        cell_clearance = sq.astype(np.float64) * res
        cell_clearance[~free] = 0.0
        # cv2 works in float32: allow its rounding (~1e-7 m) at the threshold
        valid = cell_clearance >= float(robot_radius) + float(margin) + 0.5 * _check_step(res) - 1e-6
        return ClearanceMap(plan=plan, robot_radius=float(robot_radius), margin=float(margin),
                            clearance=clearance, valid=valid, cell_clearance=cell_clearance, unknown=unknown)

    # -- lookups ----------------------------------------------------------------------
    @property
    def required_clearance(self) -> float:
        return self.robot_radius + self.margin

    @property
    def resolution(self) -> float:
        return float(self.plan.resolution)

    @property
    def check_step(self) -> float:
        """Spacing of the points checked along a segment: res / 2, at most 2.5 cm (a coarse map
        then loses only 1.25 cm of free space to the check, see the module doc)."""
        return _check_step(float(self.plan.resolution))

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape  # type: ignore[return-value]

    def _cells(self, x, y):
        row, col = self.plan.world_to_pixel(x, y)
        ok = self.plan.in_bounds(row, col)
        return row, col, ok

    def _fast(self) -> tuple:
        if self._lut is None:
            plan = self.plan
            h, w = self.shape
            self._lut = (float(plan.origin[0]), float(plan.origin[1]), float(plan.resolution), h, w,
                         np.ascontiguousarray(self.valid, np.uint8).tobytes())
        return self._lut

    def is_valid(self, x, y):
        """True where the robot disk (plus margin) centred at world (x, y) fits (vectorised)."""
        if isinstance(x, float) and isinstance(y, float):
            ox, oy, res, h, w, flat = self._fast()
            c = math.floor((x - ox) / res)
            r = h - 1 - math.floor((y - oy) / res)
            return 0 <= r < h and 0 <= c < w and flat[r * w + c] == 1
        ox, oy, res, h, w, _ = self._fast()
        # the cell of FloorPlan.world_to_pixel, computed in place
        c = np.floor((np.asarray(x, np.float64) - ox) / res)
        r = (h - 1) - np.floor((np.asarray(y, np.float64) - oy) / res)
        ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        out = ok & self.valid.reshape(-1)[np.where(ok, r * w + c, 0).astype(np.intp)]
        return out if out.ndim else bool(out)

    def clearance_at(self, x, y):
        """Clearance in metres at world points (0 outside the map; the cell's value)."""
        row, col, ok = self._cells(x, y)
        out = np.zeros(np.shape(row), dtype=np.float64)
        out[ok] = self.clearance[row[ok], col[ok]]
        return out if out.ndim else float(out)

    def clearance_exact(self, x, y):
        """Exact continuous clearance (m) at world points: the distance to the nearest busy
        cell square or the map's edge (0 inside a busy cell or outside the map).

        Exact wherever the 16 nearest busy-cell centres decide it (always near walls); where
        they might not, the value is a lower bound (never an overestimate). Only the busy
        cells round the points are searched (a window wide enough for their clearance)."""
        import cv2
        from scipy.spatial import cKDTree

        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        shape = np.broadcast(x, y).shape
        xf, yf = np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()
        res = self.resolution
        plan = self.plan
        h, w = self.shape
        out = np.zeros(xf.shape, np.float64)
        row, col, ok = self._cells(xf, yf)
        inside = np.zeros(xf.shape, bool)
        inside[ok] = plan.free[row[ok], col[ok]]
        if inside.any():
            ri, ci = row[inside], col[inside]
            # the nearest busy square is within the cell's centre clearance + a cell diagonal
            m = int(math.ceil(float(self.clearance[ri, ci].max()) / res)) + 3
            r0, r1 = max(0, int(ri.min()) - m), min(h, int(ri.max()) + m + 1)
            c0, c1 = max(0, int(ci.min()) - m), min(w, int(ci.max()) + m + 1)
            # the window padded by one ring: the map's outside where the window reaches the edge
            pad = np.ones((r1 - r0 + 2, c1 - c0 + 2), np.uint8)
            pad[1:-1, 1:-1] = plan.free[r0:r1, c0:c1]
            if r0 == 0:
                pad[0, :] = 0
            if r1 == h:
                pad[-1, :] = 0
            if c0 == 0:
                pad[:, 0] = 0
            if c1 == w:
                pad[:, -1] = 0
            near_free = cv2.dilate(pad, np.ones((3, 3), np.uint8)) > 0
            br, bc = np.nonzero((pad == 0) & near_free)  # busy cells touching free space
            pts = np.stack([xf[inside], yf[inside]], axis=1)
            if br.size == 0:
                out[inside] = np.inf
            else:
                bx, by = plan.pixel_to_world(br - 1 + r0, bc - 1 + c0)
                tree = cKDTree(np.stack([bx, by], axis=1))
                k = min(_KNN, br.size)
                d, idx = tree.query(pts, k=k)
                d = d.reshape(len(pts), k)
                cen = tree.data[idx.reshape(len(pts), k)]  # (n, k, 2)
                dx = np.maximum(np.abs(cen[..., 0] - pts[:, None, 0]) - 0.5 * res, 0.0)
                dy = np.maximum(np.abs(cen[..., 1] - pts[:, None, 1]) - 0.5 * res, 0.0)
                best = np.hypot(dx, dy).min(axis=1)
                if k == _KNN:
                    # a centre beyond the k-th is at least d_k away, its square d_k - res / sqrt(2)
                    best = np.minimum(best, np.maximum(d[:, -1] - _SQRT_HALF * res, 0.0))
                out[inside] = best
        out = out.reshape(shape)
        return out if out.ndim else float(out)

    def clearance_bilinear(self, x, y):
        """Clearance interpolated bilinearly between cell centres (for smooth gradients)."""
        return _bilinear(self.plan, self.clearance, x, y)

    def clearance_gradient(self, x, y):
        """d clearance / d (x, y) at world points (bilinear on the central-difference field)."""
        if self._grad is None:
            gr, gc = np.gradient(self.clearance)
            # rows grow towards -y, columns towards +x
            self._grad = (gc / self.resolution, -gr / self.resolution)
        gx = _bilinear(self.plan, self._grad[0], x, y)
        gy = _bilinear(self.plan, self._grad[1], x, y)
        return gx, gy

    def band_grid(self, box: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, int, int]:
        """(grid, r0, c0): clearance, d/dx, d/dy stacked (H', W', 3) over ``box`` (r0, r1, c0,
        c1; default the whole map), equal to ``clearance_bilinear`` / ``clearance_gradient``'s
        values there as long as the box is at least one cell larger than the cells read (the
        gradient is one-sided only at the map's edge). The whole map's grid is cached."""
        h, w = self.shape
        if box is None or tuple(box) == (0, h, 0, w):
            key = "band_grid"
            if key not in self._field_cache:
                self.clearance_gradient(np.zeros(1), np.zeros(1))  # builds self._grad
                self._field_cache[key] = np.ascontiguousarray(np.stack([self.clearance, *self._grad], axis=2))
            return self._field_cache[key], 0, 0
        r0, r1, c0, c1 = box
        sub = self.clearance[r0:r1, c0:c1]
        gr, gc = np.gradient(sub) if min(sub.shape) > 1 else (np.zeros_like(sub), np.zeros_like(sub))
        res = self.resolution
        return np.ascontiguousarray(np.stack([sub, gc / res, -gr / res], axis=2)), r0, c0

    def clearance_and_gradient(self, x, y, grid: tuple[np.ndarray, int, int] | None = None):
        """(clearance, d/dx, d/dy), bilinear, in one gather (the elastic band's inner loop);
        ``grid`` from :meth:`band_grid` (default the whole map's)."""
        g, r0, c0 = grid if grid is not None else self.band_grid()
        r, c = self.plan.world_to_pixel_float(x, y)
        h, w = self.shape
        r = np.minimum(np.maximum(r, 0.0), h - 1) - r0
        c = np.minimum(np.maximum(c, 0.0), w - 1) - c0
        gh, gw = g.shape[:2]
        r = np.minimum(np.maximum(r, 0.0), gh - 1)
        c = np.minimum(np.maximum(c, 0.0), gw - 1)
        ri = np.minimum(r.astype(np.int64), max(gh - 2, 0))
        ci = np.minimum(c.astype(np.int64), max(gw - 2, 0))
        r1 = np.minimum(ri + 1, gh - 1)
        c1 = np.minimum(ci + 1, gw - 1)
        fr = (r - ri)[..., None]
        fc = (c - ci)[..., None]
        v = (g[ri, ci] * (1 - fr) * (1 - fc) + g[ri, c1] * (1 - fr) * fc
             + g[r1, ci] * fr * (1 - fc) + g[r1, c1] * fr * fc)
        return v[..., 0], v[..., 1], v[..., 2]

    def motion_valid(self, p0, p1) -> bool:
        """True when the segment p0 -> p1 is valid: its canonical check points (ceil(length /
        (res / 2)) + 1, evenly spaced, ends included) are all in valid cells."""
        x0, y0 = float(p0[0]), float(p0[1])
        x1, y1 = float(p1[0]), float(p1[1])
        dx, dy = x1 - x0, y1 - y0
        n = max(1, int(math.ceil(math.hypot(dx, dy) / self.check_step)))
        if n <= 64:  # the same points as the vectorised check (t = k / n), without numpy's overhead
            ox, oy, res, h, w, flat = self._fast()
            floor = math.floor
            for k in range(n + 1):
                t = k / n
                c = floor((x0 + t * dx - ox) / res)
                r = h - 1 - floor((y0 + t * dy - oy) / res)
                if not (0 <= r < h and 0 <= c < w and flat[r * w + c] == 1):
                    return False
            return True
        t = np.arange(n + 1) / n
        return bool(np.all(self.is_valid(x0 + t * dx, y0 + t * dy)))

    def path_valid(self, points) -> bool:
        """True when every segment of the polyline ``points`` (N, 2) is valid.

        Runs of collinear points (``densify`` output) are checked as the one segment they lie
        on, so a path and its densified copy get the same answer."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(p) == 1:
            return bool(self.is_valid(p[0, 0], p[0, 1]))
        q = _merge_collinear(p)
        return bool(np.all(_segments_valid(self, q))) if len(q) > 1 else bool(self.is_valid(*p[0]))

    def components(self) -> np.ndarray:
        """(H, W) int32 labels of the 4-connected components of the valid cells (0 = invalid).

        4-connectivity matches the geodesic graph (its diagonal moves need both side cells
        valid), so two cells share a label exactly when the geodesic between them is finite.
        """
        if self._components is None:
            import cv2

            _, lab = cv2.connectedComponents(self.valid.astype(np.uint8), connectivity=4)
            self._components = lab.astype(np.int32)
        return self._components

    def component_at(self, x, y):
        row, col, ok = self._cells(x, y)
        lab = self.components()
        out = np.zeros(np.shape(row), dtype=np.int64)
        out[ok] = lab[row[ok], col[ok]]
        return out if out.ndim else int(out)

    def nearest_valid(self, x: float, y: float) -> tuple[float, float, int, int, float]:
        """The valid cell centre nearest to (x, y): (x, y, row, col, distance_m)."""
        rr, cc = np.nonzero(self.valid)
        if rr.size == 0:
            raise PlanningError(
                f"no valid position on this floor plan for a robot of radius {self.robot_radius} m "
                f"with margin {self.margin} m (largest clearance {self.clearance.max():.3f} m); "
                "lower robot.radius or trajectories.margin"
            )
        xs, ys = self.plan.pixel_to_world(rr, cc)
        d2 = (xs - x) ** 2 + (ys - y) ** 2
        k = int(np.argmin(d2))
        return float(xs[k]), float(ys[k]), int(rr[k]), int(cc[k]), float(math.sqrt(d2[k]))

    # -- unknown cells ----------------------------------------------------------------
    def _valid_if_unknown_free(self) -> np.ndarray | None:
        """Validity with the unknown cells taken as free (None when the map has none)."""
        if self.unknown is None:
            return None
        if "valid_unknown_free" not in self._field_cache:
            import cv2

            free = np.asarray(self.plan.free, bool) | self.unknown
            pad = np.zeros((free.shape[0] + 2, free.shape[1] + 2), np.uint8)
            pad[1:-1, 1:-1] = free
            dil = cv2.dilate((pad == 0).astype(np.uint8), np.ones((3, 3), np.uint8))
            sq = cv2.distanceTransform((dil == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
            ok = sq.astype(np.float64) * self.resolution >= self.required_clearance + 0.5 * self.check_step - 1e-6
            self._field_cache["valid_unknown_free"] = ok & free
        return self._field_cache["valid_unknown_free"]

    def unknown_reason(self, x: float, y: float) -> str | None:
        """Why (x, y) is invalid because of unknown cells (None when unknown cells are not why)."""
        if self.unknown is None:
            return None
        row, col = (int(v) for v in self.plan.world_to_pixel(x, y))
        if not self.plan.in_bounds(row, col):
            return None
        if self.unknown[row, col]:
            return "is in an unknown cell (unobserved: grey, e.g. 205, in the map image)"
        alt = self._valid_if_unknown_free()
        if alt is not None and alt[row, col] and not self.valid[row, col]:
            return "is too close to unknown cells (unobserved: grey in the map image), not to an obstacle"
        return None

    def unknown_separation(self, p, q) -> bool:
        """True when p and q are in different valid regions that unknown cells alone separate."""
        alt = self._valid_if_unknown_free()
        if alt is None:
            return False
        key = "components_unknown_free"
        if key not in self._field_cache:
            import cv2

            self._field_cache[key] = cv2.connectedComponents(alt.astype(np.uint8), connectivity=4)[1]
        lab = self._field_cache[key]
        (r0, c0), (r1, c1) = ((int(v) for v in self.plan.world_to_pixel(*pt)) for pt in (p, q))
        return bool(lab[r0, c0] != 0 and lab[r0, c0] == lab[r1, c1])

    def explain_invalid(self, x: float, y: float, what: str = "point") -> str:
        """A message saying why (x, y) is invalid and where the nearest valid point is."""
        row, col = self.plan.world_to_pixel(x, y)
        row, col = int(row), int(col)
        unk = self.unknown_reason(x, y) if self.plan.in_bounds(row, col) else None
        if not self.plan.in_bounds(row, col):
            xmin, xmax, ymin, ymax = self.plan.extent()
            why = f"is outside the map (x in [{xmin:.2f}, {xmax:.2f}], y in [{ymin:.2f}, {ymax:.2f}] m)"
        elif unk is not None:
            why = unk
        elif not self.plan.free[row, col]:
            why = "is in an obstacle (busy cell)"
        else:
            cc = self.cell_clearance[row, col] if self.cell_clearance is not None else self.clearance[row, col]
            why = (f"is too close to an obstacle (clearance of its cell {cc:.3f} m < robot radius "
                   f"{self.robot_radius} + margin {self.margin} m + half the check step {0.5 * self.check_step:.4f} m)")
        nx, ny, nr, nc, d = self.nearest_valid(x, y)
        return (f"{what} ({x:.3f}, {y:.3f}) m = pixel (row {row}, col {col}) {why}; the nearest valid "
                f"point is ({nx:.3f}, {ny:.3f}) m = pixel (row {nr}, col {nc}), {d:.3f} m away")


def _bilinear(plan: FloorPlan, grid: np.ndarray, x, y):
    """Bilinear interpolation between cell centres of ``grid`` (H, W) or (H, W, K)."""
    r, c = plan.world_to_pixel_float(x, y)
    h, w = grid.shape[:2]
    r = np.minimum(np.maximum(r, 0.0), h - 1)
    c = np.minimum(np.maximum(c, 0.0), w - 1)
    r0 = np.minimum(r.astype(np.int64), max(h - 2, 0))
    c0 = np.minimum(c.astype(np.int64), max(w - 2, 0))
    r1 = np.minimum(r0 + 1, h - 1)
    c1 = np.minimum(c0 + 1, w - 1)
    fr = r - r0
    fc = c - c0
    if grid.ndim == 3:
        fr = fr[..., None]
        fc = fc[..., None]
    return (grid[r0, c0] * (1 - fr) * (1 - fc) + grid[r0, c1] * (1 - fr) * fc
            + grid[r1, c0] * fr * (1 - fc) + grid[r1, c1] * fr * fc)


# ----------------------------------------------------------------------------------------
# Geodesic distance field (16-connected grid graph, SciPy Dijkstra)
# ----------------------------------------------------------------------------------------

_MOVES: tuple[tuple[int, int], ...] = tuple(
    (dr, dc) for dr in range(-2, 3) for dc in range(-2, 3)
    if (dr, dc) != (0, 0) and math.gcd(abs(dr), abs(dc)) == 1
)
_MOVE_LEN = np.array([math.hypot(dr, dc) for dr, dc in _MOVES])
_FIELD_CACHE_SIZE = 4  # recent fields kept per map


def _crossed(dr: int, dc: int) -> list[tuple[int, int]]:
    """Offsets (relative to the source) of the cells the move (dr, dc) passes through."""
    if abs(dr) == 1 and abs(dc) == 1:
        return [(dr, 0), (0, dc)]
    if abs(dr) == 1 and abs(dc) == 2:
        return [(0, dc // 2), (dr, dc // 2)]
    if abs(dr) == 2 and abs(dc) == 1:
        return [(dr // 2, 0), (dr // 2, dc)]
    return []


@dataclass
class _Graph:
    """The 16-connected move graph of the valid cells of one box of the map."""

    box: tuple[int, int, int, int]  # r0, r1, c0, c1
    node: np.ndarray  # (h * w,) int64 node of each box cell, -1 where invalid
    cells: np.ndarray  # (n,) flat box index of each node
    csr: Any  # scipy.sparse.csr_matrix, move lengths in cells (times the mean cost factor)

    def node_of(self, row: int, col: int) -> int:
        r0, r1, c0, c1 = self.box
        if not (r0 <= row < r1 and c0 <= col < c1):
            return -1
        return int(self.node[(row - r0) * (c1 - c0) + (col - c0)])


def _build_graph(valid: np.ndarray, box: tuple[int, int, int, int], cost: np.ndarray | None = None) -> _Graph:
    import scipy.sparse as sp

    r0, r1, c0, c1 = box
    v = np.ascontiguousarray(valid[r0:r1, c0:c1])
    h, w = v.shape
    wp = w + 4
    vp = np.zeros((h + 4, wp), bool)
    vp[2:-2, 2:-2] = v
    vidx = np.flatnonzero(v)
    n = vidx.size
    rr, cc = np.divmod(vidx, w)
    pidx = (rr + 2) * wp + (cc + 2)
    pnode = np.full(vp.size, -1, np.int64 if n >= 2**31 - 1 else np.int32)
    pnode[pidx] = np.arange(n)
    oks, nbs = [], []
    for dr, dc in _MOVES:
        o = vp[2 + dr:h + 2 + dr, 2 + dc:w + 2 + dc].copy()
        for a, b in _crossed(dr, dc):
            o &= vp[2 + a:h + 2 + a, 2 + b:w + 2 + b]
        oks.append(o.ravel()[vidx])
        nbs.append(pnode[pidx + dr * wp + dc])
    cnt = np.zeros(n, np.int64)
    for o in oks:
        cnt += o
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(cnt, out=indptr[1:])
    m = int(indptr[-1])
    itype = np.int32 if max(m, n) < 2**31 - 1 else np.int64
    indices = np.empty(m, itype)
    data = np.empty(m, np.float64)
    c = None if cost is None else np.asarray(cost, np.float64)[r0:r1, c0:c1].ravel()[vidx]
    slot = indptr[:-1].copy()
    for k, (o, nb) in enumerate(zip(oks, nbs)):
        pos = slot[o]
        tgt = nb[o]
        indices[pos] = tgt
        data[pos] = _MOVE_LEN[k] if c is None else _MOVE_LEN[k] * 0.5 * (c[o] + c[tgt])
        slot += o
    csr = sp.csr_matrix((data, indices, indptr.astype(itype)), shape=(n, n))
    node = np.full(h * w, -1, np.int64)
    node[vidx] = np.arange(n)
    return _Graph(box, node, vidx, csr)


def _graph(cmap: ClearanceMap, cost: np.ndarray | None = None, cost_key: Any = None,
           box: tuple[int, int, int, int] | None = None) -> _Graph:
    """The graph of the whole map (cached on ``cmap`` for ``cost=None`` or a ``cost_key``), or
    of a box (not cached)."""
    h, w = cmap.shape
    whole = (0, h, 0, w)
    if box is not None and tuple(box) != whole:
        return _build_graph(cmap.valid, tuple(box), cost)
    if cost is not None and cost_key is None:
        return _build_graph(cmap.valid, whole, cost)
    key = ("graph", None if cost is None else cost_key)
    g = cmap._field_cache.get(key)
    if g is None:
        g = _build_graph(cmap.valid, whole, cost)
        # keep the plain graph and at most two weighted ones
        weighted = [k for k in cmap._field_cache if isinstance(k, tuple) and k[0] == "graph" and k[1] is not None]
        if cost is not None and len(weighted) >= 2:
            del cmap._field_cache[weighted[0]]
        cmap._field_cache[key] = g
    return g


def _dijkstra(g: _Graph, source: int, limit: float = np.inf, predecessors: bool = False):
    from scipy.sparse.csgraph import dijkstra

    return dijkstra(g.csr, directed=True, indices=int(source), limit=float(limit),
                    return_predecessors=predecessors)


def _to_grid(cmap: ClearanceMap, g: _Graph, d: np.ndarray) -> np.ndarray:
    h, w = cmap.shape
    r0, r1, c0, c1 = g.box
    out = np.full((h, w), np.inf)
    sub = np.full((r1 - r0) * (c1 - c0), np.inf)
    sub[g.cells] = d * cmap.resolution
    out[r0:r1, c0:c1] = sub.reshape(r1 - r0, c1 - c0)
    return out


def _goal_cell(cmap: ClearanceMap, xy, what: str = "goal") -> tuple[int, int]:
    x, y = float(xy[0]), float(xy[1])
    if not cmap.is_valid(x, y):
        raise PlanningError(cmap.explain_invalid(x, y, what))
    row, col = cmap.plan.world_to_pixel(x, y)
    return int(row), int(col)


def geodesic_distance_field(cmap: ClearanceMap, goal_xy, cost: np.ndarray | None = None,
                            max_distance: float | None = None, cost_key: Any = None) -> np.ndarray:
    """Shortest feasible distance (metres) from every cell to ``goal_xy`` on the inflated map.

    Returns an (H, W) float64 array, ``inf`` where unreachable (or invalid). The goal cell is
    0. ``cost`` is an optional per-cell cost factor (>= 1 recommended) that makes the field a
    weighted distance (the expert uses it to prefer clearance). ``max_distance`` stops the
    search there (exact for values <= it; values beyond are ``inf``). The move graph of the map
    is built once and cached on ``cmap`` (for ``cost=None``, or under ``cost_key`` for a
    weighted field), and so are the last few fields (a fresh copy is returned).
    Raises PlanningError when the goal is not a valid position.
    """
    row, col = _goal_cell(cmap, goal_xy)
    limit = np.inf if max_distance is None or not np.isfinite(max_distance) else float(max_distance)
    cacheable = cost is None or cost_key is not None
    fkey = ("field", row, col, None if cost is None else cost_key, limit)
    fields: OrderedDict = cmap._field_cache.setdefault("fields", OrderedDict())
    if cacheable and fkey in fields:
        fields.move_to_end(fkey)
        return fields[fkey].copy()
    g = _graph(cmap, cost, cost_key)
    d = _dijkstra(g, g.node_of(row, col), limit / cmap.resolution)
    out = _to_grid(cmap, g, d)
    if cacheable:
        fields[fkey] = out.copy()
        while len(fields) > _FIELD_CACHE_SIZE:
            fields.popitem(last=False)
    return out


def field_value(cmap: ClearanceMap, fieldgrid: np.ndarray, x, y):
    """Value of a distance field at world points (cell lookup; inf outside the map)."""
    row, col, ok = cmap._cells(x, y)
    out = np.full(np.shape(row), np.inf)
    out[ok] = fieldgrid[row[ok], col[ok]]
    return out if out.ndim else float(out)


def geodesic_distance(cmap: ClearanceMap, start_xy, goal_xy) -> float:
    """Geodesic start-goal distance (metres, inf when unreachable); see geodesic_distance_field."""
    if cmap.component_at(*start_xy) == 0 or cmap.component_at(*start_xy) != cmap.component_at(*goal_xy):
        return math.inf
    return shortest_route(cmap, start_xy, goal_xy)[0]


def _route_points(cmap: ClearanceMap, g: _Graph, pred: np.ndarray, src_xy, dst_node: int, dst_xy) -> np.ndarray:
    """World polyline src -> dst along the shortest-path tree ``pred`` (rooted at the source).

    [src, centre of src's cell, ..., centre of dst's cell, dst]: every segment lies in valid
    cells (a move's crossed cells are valid), so the polyline is itself a valid path."""
    nodes = []
    k = int(dst_node)
    while k >= 0:
        nodes.append(k)
        k = int(pred[k])
    nodes.reverse()
    r0, r1, c0, c1 = g.box
    flat = g.cells[np.asarray(nodes, np.int64)]
    rr, cc = flat // (c1 - c0) + r0, flat % (c1 - c0) + c0
    xs, ys = cmap.plan.pixel_to_world(rr, cc)
    pts = np.concatenate([[[float(src_xy[0]), float(src_xy[1])]], np.stack([xs, ys], axis=1),
                          [[float(dst_xy[0]), float(dst_xy[1])]]])
    return pts


def _exit_cells(box: tuple[int, int, int, int], h: int, w: int, r: int, c: int) -> float:
    """Cells from (r, c) to the nearest side of ``box`` that is not the map's edge (a lower
    bound on the length of any path from there that leaves the box)."""
    sides = []
    if box[0] > 0:
        sides.append(r - box[0])
    if box[1] < h:
        sides.append(box[1] - 1 - r)
    if box[2] > 0:
        sides.append(c - box[2])
    if box[3] < w:
        sides.append(box[3] - 1 - c)
    return float(min(sides)) if sides else math.inf


def shortest_route(cmap: ClearanceMap, start_xy, goal_xy) -> tuple[float, np.ndarray]:
    """(geodesic metres, route) from start to goal: the shortest 16-connected path of valid cell
    centres as a world polyline starting at ``start_xy`` and ending at ``goal_xy`` (an empty
    (0, 2) route and inf when unreachable). Raises PlanningError for an invalid point.

    Uses the map's cached graph when there is one; otherwise searches boxes around the two
    points, doubling the margin until the path found is provably the shortest (no path that
    leaves the box can be shorter: it would have to reach the box's edge from both points),
    so one query on a large map costs a box, not the map.
    """
    sr, sc = _goal_cell(cmap, start_xy, "start")
    gr, gc = _goal_cell(cmap, goal_xy, "goal")
    empty = np.zeros((0, 2))
    if cmap.component_at(*start_xy) != cmap.component_at(*goal_xy):
        return math.inf, empty
    h, w = cmap.shape
    res = cmap.resolution
    if ("graph", None) in cmap._field_cache:
        g = cmap._field_cache[("graph", None)]
        d, pred = _dijkstra(g, g.node_of(sr, sc), predecessors=True)
        dn = g.node_of(gr, gc)
        return float(d[dn] * res), _route_points(cmap, g, pred, start_xy, dn, goal_xy)
    margin = max(4.0 / res, 0.5 * math.hypot(sr - gr, sc - gc), 8.0)
    while True:
        m = int(math.ceil(margin))
        box = (max(0, min(sr, gr) - m), min(h, max(sr, gr) + m + 1), max(0, min(sc, gc) - m), min(w, max(sc, gc) + m + 1))
        if (box[1] - box[0]) * (box[3] - box[2]) > 0.75 * h * w:
            box = (0, h, 0, w)  # most of the map: search it once rather than box after box
        whole = box == (0, h, 0, w)
        g = _graph(cmap, box=box) if not whole else _graph(cmap)
        d, pred = _dijkstra(g, g.node_of(sr, sc), predecessors=True)
        dn = g.node_of(gr, gc)
        dist = float(d[dn])
        bound = math.inf if whole else _exit_cells(box, h, w, sr, sc) + _exit_cells(box, h, w, gr, gc)
        if whole or (np.isfinite(dist) and dist <= bound):
            if not np.isfinite(dist):
                return math.inf, empty
            return dist * res, _route_points(cmap, g, pred, start_xy, dn, goal_xy)
        margin *= 2.0


# ----------------------------------------------------------------------------------------
# Polylines
# ----------------------------------------------------------------------------------------


def path_length(points) -> float:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


def densify(points: np.ndarray, step: float) -> np.ndarray:
    """All vertices plus points every <= ``step`` metres on each segment."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    out = [p[:1]]
    for a, b in zip(p[:-1], p[1:]):
        if math.hypot(*(b - a)) < 1e-12:
            continue  # repeated vertex
        n = max(1, int(math.ceil(math.hypot(*(b - a)) / step)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)


def resample_polyline(points, step: float) -> np.ndarray:
    """Points at (nearly) uniform arc-length spacing <= ``step``, endpoints kept exactly."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.hypot(*np.diff(p, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-12])
    p = p[keep]
    if len(p) < 2:
        return p.copy()
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    n = max(1, int(math.ceil(s[-1] / step)))
    t = np.linspace(0.0, s[-1], n + 1)
    out = np.stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])], axis=1)
    out[0], out[-1] = p[0], p[-1]
    return out


def shortcut(cmap: ClearanceMap, points: np.ndarray, min_clearance: float | None = None,
             window: int = 400, max_jump_m: float = 12.0) -> np.ndarray:
    """Greedy string pulling: from each kept vertex jump to the farthest vertex (within
    ``window`` vertices and ``max_jump_m`` of path length) that it sees along a valid segment.

    With ``min_clearance`` a shortcut must also keep that clearance (or the lower clearance
    of the stretch of path it replaces), so the result never gets closer to obstacles.
    Deterministic (no randomness); the candidates of a vertex are checked in chunks from the
    farthest, so the answer is the farthest valid one without checking the nearer ones.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(p)
    if n <= 2:
        return p.copy()
    vclr = cmap.clearance_at(p[:, 0], p[:, 1]) if min_clearance is not None else None
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    reach = np.searchsorted(arc, arc + max_jump_m, side="right")  # first vertex beyond the jump
    out = [0]
    i = 0
    chunk = 32
    while i < n - 1:
        hi = max(i + 2, min(n, i + 1 + window, int(reach[i])))  # candidates i + 1 .. hi - 1
        need_all = None
        if vclr is not None:
            need_all = np.minimum(min_clearance, np.minimum.accumulate(vclr[i:hi])[1:])  # for j = i + 1 ..
        j = i + 1  # the path's own next segment
        top = hi
        while top > i + 2:
            lo = max(i + 2, top - chunk)
            js = np.arange(lo, top)
            xs, ys = _segment_samples(cmap, np.broadcast_to(p[i], (len(js), 2)), p[js])
            ok = cmap.is_valid(xs, ys).all(axis=1)
            if need_all is not None and ok.any():
                ok &= cmap.clearance_at(xs, ys).min(axis=1) >= need_all[js - i - 1] - 1e-9
            if ok.any():
                j = int(js[np.nonzero(ok)[0][-1]])
                break
            top = lo
        out.append(j)
        i = j
    return p[out]


# ----------------------------------------------------------------------------------------
# OMPL planning
# ----------------------------------------------------------------------------------------

_OMPL_SEEDED: list[int] = []
GUIDES = ("geodesic", "none")
# maps up to this many cells get one cached graph for every route; larger ones a box per query
_WHOLE_GRAPH_CELLS = 2_500_000


def seed_ompl(seed: int) -> None:
    """Seed OMPL's global RNG (once per process, before any planner exists).

    OMPL takes the seed only before its first random number generator is created; later
    calls cannot make sampling deterministic (and are ignored here), so byte-identical runs
    need a fresh process per shard (Snakemake runs each job in its own process).
    """
    from ompl import util as ou

    s = int(seed) % (2**32 - 1) + 1
    if _OMPL_SEEDED:
        if _OMPL_SEEDED[0] != s:
            log.debug("OMPL already seeded with %d in this process; seed %d ignored", _OMPL_SEEDED[0], s)
        return
    ou.setLogLevel(ou.LOG_ERROR)
    ou.RNG.setSeed(s)
    _OMPL_SEEDED.append(s)


def planner_names() -> list[str]:
    """Names of the OMPL geometric planners that can be selected."""
    from ompl import base as ob, geometric as og

    out = []
    for name in dir(og):
        obj = getattr(og, name)
        if isinstance(obj, type) and issubclass(obj, ob.Planner) and name not in ("SimpleSetup",):
            out.append(name)
    return sorted(out)


# Planners that check their termination condition from a helper thread (roadmap planners):
# they get a pure C++ timed condition (no deterministic iteration limit, see PlannerParams).
_THREADED_PLANNERS = ("PRM", "PRMstar", "LazyPRM", "LazyPRMstar", "SPARS", "SPARStwo")


@dataclass
class PlannerParams:
    # any OMPL geometric planner name; RRTConnect stops at its first solution (deterministic
    # with max_iterations); the optimising planners (RRTstar, PRM, ...) run to time_limit_s
    # and so are not byte-reproducible
    planner: str = "RRTConnect"
    # geodesic: the planner runs between waypoints of the shortest route (every
    # guide_spacing_m), each leg inside the route's corridor (guide_corridor_m either side);
    # none: the plain planner on the whole map (the paper's set-up)
    guide: str = "geodesic"
    guide_spacing_m: float = 3.0
    guide_corridor_m: float = 1.0
    time_limit_s: float = 60.0  # wall-clock safety limit per query (machine dependent)
    max_iterations: int = 300_000  # deterministic limit (planner loop iterations) per query; binds first
    range_m: float = 0.0  # planner step size (0 = OMPL default)
    postprocess: bool = True  # shortcut + clearance elastic band + clearance-keeping shortcut
    preferred_clearance_m: float = 0.5  # push the path up to this clearance
    clearance_weight: float = 4.0  # strength of the push (1/m), against path length
    band_spacing_m: float = 0.1  # spacing of the elastic-band points
    band_iterations: int = 80  # from the taut shortcut the band has settled by then (150: the same paths)

    @staticmethod
    def from_config(traj: dict[str, Any] | None) -> "PlannerParams":
        traj = dict(traj or {})
        p = PlannerParams()
        for k in PlannerParams.__dataclass_fields__:
            if k in traj:
                cur, v = getattr(p, k), traj[k]
                ok = isinstance(v, bool) if isinstance(cur, bool) else (
                    isinstance(v, str) if isinstance(cur, str) else isinstance(v, (int, float)) and not isinstance(v, bool))
                if not ok:
                    raise PlanningError(f"trajectories.{k} = {v!r}: expected a {type(cur).__name__}")
                setattr(p, k, type(cur)(v))
        p.validate()
        return p

    def validate(self, where: str = "trajectories") -> None:
        names = planner_names()
        if self.planner not in names:
            raise PlanningError(f"{where}.planner = {self.planner!r}: unknown OMPL planner; valid: {', '.join(names)}")
        if self.guide not in GUIDES:
            raise PlanningError(f"{where}.guide = {self.guide!r}: expected one of {', '.join(GUIDES)} "
                                "(geodesic: guided by the shortest route; none: the plain planner)")
        for k in ("time_limit_s", "band_spacing_m", "guide_spacing_m", "guide_corridor_m"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise PlanningError(f"{where}.{k} = {v!r}: must be a positive number")
        for k in ("preferred_clearance_m", "clearance_weight", "range_m"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise PlanningError(f"{where}.{k} = {v!r}: must be >= 0")
        if self.max_iterations < 1 or self.band_iterations < 0:
            raise PlanningError(f"{where}.max_iterations must be >= 1 and band_iterations >= 0")

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @property
    def label(self) -> str:
        return f"guided {self.planner}" if self.guide == "geodesic" else self.planner


@dataclass
class PlanResult:
    # ok / iteration_limit (max_iterations) / timeout (time_limit_s) / unreachable /
    # invalid_start / invalid_goal / unknown_start / unknown_goal (in or next to unknown cells)
    status: str
    path: np.ndarray  # (N, 2) final path (empty when not ok)
    raw_path: np.ndarray  # (M, 2) planner output before post-processing
    plan_time_s: float  # wall clock (non-deterministic; never put into hashed tables)
    message: str = ""
    iterations: int = 0  # planner loop iterations (termination-condition checks)


class _Budget:
    """The deterministic iteration limit and the wall-clock limit of one query (all legs)."""

    def __init__(self, max_iterations: int, time_limit_s: float):
        self.limit = int(max_iterations)
        self.t_end = time.perf_counter() + float(time_limit_s)
        self.count = 0

    def stop(self) -> bool:
        self.count += 1
        return self.count > self.limit or time.perf_counter() > self.t_end

    def reason(self) -> str:
        return "iteration_limit" if self.count > self.limit else "timeout"


class PathPlanner:
    """OMPL planning on a ClearanceMap; one instance per map, many queries.

    With ``guide = geodesic`` (default) a query follows the shortest route of the grid graph
    (the episode's, else computed): waypoints every ``guide_spacing_m`` along it, and OMPL
    (RRT-Connect) plans each leg whose straight segment is blocked, with its states confined
    to the route's corridor (``guide_corridor_m`` either side) and to the leg's box, so it
    cannot take the long way round a block or a building. With ``guide = none`` it plans
    start to goal on the whole map. Both share the post-processing and the validity rule
    (OMPL checks motions every res / 2, see the module doc).
    """

    def __init__(self, cmap: ClearanceMap, params: PlannerParams | None = None):
        from ompl import base as ob, geometric as og

        self.cmap = cmap
        self.params = params or PlannerParams()
        self.params.validate()
        self._ob, self._og = ob, og
        self._routes: OrderedDict = OrderedDict()

    def _make_planner(self, si):
        cls = getattr(self._og, self.params.planner)
        p = cls(si)
        if self.params.range_m > 0 and hasattr(p, "setRange"):
            p.setRange(self.params.range_m)
        return p

    def _solve(self, a, b, box: tuple[int, int, int, int], mask: np.ndarray, budget: _Budget):
        """OMPL from a to b with states in ``box`` (r0, r1, c0, c1) where ``mask`` (the box's
        cells) is True. Returns ((M, 2) states, "") or (None, OMPL's status)."""
        ob, og = self._ob, self._og
        plan = self.cmap.plan
        res = plan.resolution
        H = plan.height
        r0, r1, c0, c1 = box
        ox, oy = plan.origin
        space = ob.RealVectorStateSpace(2)
        bnd = ob.RealVectorBounds(2)
        bnd.setLow(0, ox + c0 * res)
        bnd.setHigh(0, ox + c1 * res - 1e-9)
        bnd.setLow(1, oy + (H - r1) * res)
        bnd.setHigh(1, oy + (H - r0) * res - 1e-9)
        space.setBounds(bnd)
        si = ob.SpaceInformation(space)
        flat = np.ascontiguousarray(mask, np.uint8).tobytes()
        hh, ww = mask.shape
        floor = math.floor
        top = H - 1 - r0

        def is_valid(s) -> bool:  # the cell of FloorPlan.world_to_pixel (the same arithmetic)
            c = floor((s[0] - ox) / res) - c0
            r = top - floor((s[1] - oy) / res)
            return 0 <= r < hh and 0 <= c < ww and flat[r * ww + c] == 1

        si.setStateValidityChecker(is_valid)
        si.setStateValidityCheckingResolution(min(0.5, self.cmap.check_step / si.getMaximumExtent()))
        si.setup()
        ss = og.SimpleSetup(si)
        st = space.allocState()
        st[0], st[1] = float(a[0]), float(a[1])
        gs = space.allocState()
        gs[0], gs[1] = float(b[0]), float(b[1])
        ss.setStartAndGoalStates(st, gs)
        ss.setPlanner(self._make_planner(si))
        if self.params.planner in _THREADED_PLANNERS:
            # these evaluate the termination condition in a second thread, where a Python
            # callable would wait for the GIL forever: a C++ timed condition instead
            ptc = ob.timedPlannerTerminationCondition(max(1e-3, budget.t_end - time.perf_counter()))
        else:
            ptc = ob.PlannerTerminationCondition(budget.stop)
        status = ss.solve(ptc)
        if not ss.haveExactSolutionPath():
            return None, str(status)
        sol = ss.getSolutionPath()
        return np.array([[sol.getState(i)[0], sol.getState(i)[1]] for i in range(sol.getStateCount())]), ""

    def route(self, start, goal) -> np.ndarray:
        """The shortest route start -> goal (cached for the last few pairs)."""
        key = (round(float(start[0]), 9), round(float(start[1]), 9), round(float(goal[0]), 9), round(float(goal[1]), 9))
        r = self._routes.get(key)
        if r is None:
            cm = self.cmap
            if cm.valid.size <= _WHOLE_GRAPH_CELLS:
                _graph(cm)  # one cached graph for every query on a map of this size
            r = shortest_route(cm, start, goal)[1]
            self._routes[key] = r
            while len(self._routes) > 8:
                self._routes.popitem(last=False)
        return r

    def _guided(self, route: np.ndarray, budget: _Budget):
        """Raw path along ``route``: straight legs where they are valid, OMPL in the corridor
        elsewhere. Returns (raw (M, 2), "") or (None, message)."""
        import cv2

        cm = self.cmap
        prm = self.params
        res = cm.resolution
        h, w = cm.shape
        seg = np.hypot(*np.diff(route, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        n = len(route)
        marks = np.searchsorted(s, np.arange(prm.guide_spacing_m, s[-1], prm.guide_spacing_m))
        way = np.unique(np.concatenate([[0], np.clip(marks, 1, n - 1), [n - 1]]))
        rr, cc = cm.plan.world_to_pixel(route[:, 0], route[:, 1])
        k = int(math.ceil(prm.guide_corridor_m / res)) + 1
        box = (max(0, int(rr.min()) - k), min(h, int(rr.max()) + k + 1), max(0, int(cc.min()) - k), min(w, int(cc.max()) + k + 1))
        corridor = None
        out = [route[0]]
        legs = len(way) - 1
        for li in range(legs):
            ia, ib = int(way[li]), int(way[li + 1])
            a, b = route[ia], route[ib]
            if cm.motion_valid(a, b):
                out.append(b)
                continue
            if corridor is None:
                src = np.ones((box[1] - box[0], box[3] - box[2]), np.uint8)
                src[rr - box[0], cc - box[2]] = 0
                dist = cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
                corridor = (dist <= prm.guide_corridor_m / res) & cm.valid[box[0]:box[1], box[2]:box[3]]
            lr, lc = rr[ia:ib + 1], cc[ia:ib + 1]
            leg = (max(box[0], int(lr.min()) - k), min(box[1], int(lr.max()) + k + 1),
                   max(box[2], int(lc.min()) - k), min(box[3], int(lc.max()) + k + 1))
            mask = corridor[leg[0] - box[0]:leg[1] - box[0], leg[2] - box[2]:leg[3] - box[2]]
            states, status = self._solve(a, b, leg, mask, budget)
            if states is None:
                return None, f"leg {li + 1} of {legs} of the guided route: {status}"
            out.extend(states[1:-1])
            out.append(b)
        return np.asarray(out, np.float64), ""

    def plan(self, start, goal, route: np.ndarray | None = None) -> PlanResult:
        """Plan start -> goal; ``route`` (optional) is the shortest route to follow (the
        episode's; computed when missing and the planner is guided). Never raises for a bad
        pair: the status says what went wrong."""
        cm = self.cmap
        prm = self.params
        empty = np.zeros((0, 2))
        sx, sy = float(start[0]), float(start[1])
        gx, gy = float(goal[0]), float(goal[1])
        for what, (x, y) in (("start", (sx, sy)), ("goal", (gx, gy))):
            if not cm.is_valid(x, y):
                status = f"unknown_{what}" if cm.unknown_reason(x, y) else f"invalid_{what}"
                return PlanResult(status, empty, empty, 0.0, cm.explain_invalid(x, y, what))
        if cm.component_at(sx, sy) != cm.component_at(gx, gy):
            msg = "start and goal lie in different connected regions of the inflated free space"
            if cm.unknown_separation((sx, sy), (gx, gy)):
                msg += "; only unknown cells (unobserved, grey in the map) separate them"
            return PlanResult("unreachable", empty, empty, 0.0, msg)
        t0 = time.perf_counter()
        budget = _Budget(prm.max_iterations, prm.time_limit_s)
        if cm.motion_valid((sx, sy), (gx, gy)):
            raw = np.array([[sx, sy], [gx, gy]])
        else:
            if prm.guide == "geodesic":
                if route is None or len(route) < 2:
                    route = self.route((sx, sy), (gx, gy))
                raw, why = self._guided(np.asarray(route, np.float64), budget)
            else:
                h, w = cm.shape
                raw, why = self._solve((sx, sy), (gx, gy), (0, h, 0, w), cm.valid, budget)
            if raw is None:
                reason = budget.reason()
                limit = (f"trajectories.max_iterations = {budget.limit}" if reason == "iteration_limit"
                         else f"trajectories.time_limit_s = {prm.time_limit_s} s")
                return PlanResult(reason, empty, empty, time.perf_counter() - t0,
                                  f"{prm.label}: stopped by {limit} after {budget.count} iterations ({why})",
                                  budget.count)
        path = self.postprocess(raw) if prm.postprocess else raw
        return PlanResult("ok", path, raw, time.perf_counter() - t0, "", budget.count)
    # -- post-processing --------------------------------------------------------------
    def postprocess(self, raw: np.ndarray) -> np.ndarray:
        """Shortcut, push toward clearance (elastic band), shortcut again keeping clearance.

        Deterministic; the result is valid (falls back to the plain shortcut otherwise).
        """
        cm = self.cmap
        prm = self.params
        # string pulling over points every 0.25 m of the raw path, not only its vertices: the
        # jumps may end mid-segment, so a zigzag of RRT-Connect comes out nearly taut
        short = shortcut(cm, densify(raw, 0.25))
        dense_short = densify(short, prm.band_spacing_m)
        if prm.preferred_clearance_m <= cm.required_clearance or prm.band_iterations == 0:
            return dense_short
        band = elastic_band(cm, short, prm.preferred_clearance_m, prm.clearance_weight,
                            prm.band_spacing_m, prm.band_iterations)
        if band is None:
            return dense_short
        keep = shortcut(cm, band, min_clearance=prm.preferred_clearance_m)
        if not cm.path_valid(keep):
            return dense_short
        return densify(keep, prm.band_spacing_m)  # keeps every vertex: the same polyline


def _merge_collinear(p: np.ndarray) -> np.ndarray:
    """The polyline without repeated points and without the inner points of collinear runs
    (points within 1e-9 m of the line of their neighbours, going on in the same direction)."""
    p = np.asarray(p, np.float64).reshape(-1, 2)
    if len(p) < 2:
        return p
    keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 0])
    p = p[keep]
    if len(p) < 3:
        return p
    out = [0]
    for i in range(1, len(p) - 1):
        a, b, c = p[out[-1]], p[i], p[i + 1]
        ab, ac = b - a, c - a
        lac = math.hypot(ac[0], ac[1])
        # b on the segment a -> c (within 1e-9 m of it, between a and c)
        if not (abs(ab[0] * ac[1] - ab[1] * ac[0]) <= 1e-9 * lac and 0.0 < ab[0] * ac[0] + ab[1] * ac[1] < lac * lac):
            out.append(i)
    out.append(len(p) - 1)
    return p[out]


def _cell_clearance_pts(cmap: ClearanceMap, x, y) -> np.ndarray:
    """``cell_clearance`` of the cells of world points (0 outside the map)."""
    ox, oy, res, h, w, _ = cmap._fast()
    c = np.floor((np.asarray(x, np.float64) - ox) / res)
    r = (h - 1) - np.floor((np.asarray(y, np.float64) - oy) / res)
    ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    cc = cmap.cell_clearance if cmap.cell_clearance is not None else np.zeros(cmap.shape)
    return np.where(ok, cc.reshape(-1)[np.where(ok, r * w + c, 0).astype(np.intp)], 0.0)


def _segment_samples(cmap: ClearanceMap, a: np.ndarray, b: np.ndarray):
    """Check points of the segments a[i] -> b[i]: each segment's own canonical set (the points
    ``motion_valid`` checks: ceil(length / (res / 2)) + 1 evenly spaced, ends included), padded
    by repeating its end so all rows have the same length. (K, M) x and y."""
    d = b - a
    ln = np.hypot(d[:, 0], d[:, 1])
    n = np.maximum(1, np.ceil(ln / cmap.check_step)).astype(np.int64)
    k = np.arange(int(n.max()) + 1)
    t = np.minimum(k[None, :], n[:, None]) / n[:, None]  # t = k / n, as motion_valid
    return a[:, 0:1] + t * d[:, 0:1], a[:, 1:2] + t * d[:, 1:2]


def _segments_valid(cmap: ClearanceMap, p: np.ndarray) -> np.ndarray:
    """(N - 1,) bool: each segment of the polyline ``p`` is valid (its canonical check points)."""
    if len(p) < 2:
        return np.zeros(0, bool)
    xs, ys = _segment_samples(cmap, p[:-1], p[1:])
    return cmap.is_valid(xs, ys).all(axis=1)


def elastic_band(cmap: ClearanceMap, points: np.ndarray, preferred: float, weight: float,
                 spacing: float, iterations: int) -> np.ndarray | None:
    """Move interior points up the clearance gradient (while clearance < ``preferred``)
    against the path-length gradient; a move that makes a point or one of its two segments
    invalid is undone, so the band stays a valid path throughout.

    Energy: length + weight * integral of (preferred - clearance)_+^2 / (2 preferred) ds.
    Returns None when the band could not be kept valid (``points`` itself invalid).
    """
    p = resample_polyline(points, spacing)
    if not _segments_valid(cmap, p).all():
        p = densify(points, spacing)  # keeps the vertices: sub-segments of a valid path
    if len(p) < 3:
        return p if cmap.path_valid(p) else None
    max_move = 0.25 * spacing
    # a segment of length L is valid when one end's cell is >= this + L from the busy cells:
    # every point within L of it lies in a cell at least required + step / 2 away (a cell's
    # points are within res * sqrt(2) of each other)
    safe_base = cmap.required_clearance + 0.5 * cmap.check_step + math.sqrt(2.0) * cmap.resolution + 1e-9
    grid = None
    if cmap.valid.size > _WHOLE_GRAPH_CELLS:  # a large map: the gradients of the band's reach only
        h, w = cmap.shape
        rr, cc = cmap.plan.world_to_pixel(p[:, 0], p[:, 1])
        k = int(math.ceil(iterations * max_move / cmap.resolution)) + 3
        grid = cmap.band_grid((max(0, int(rr.min()) - k), min(h, int(rr.max()) + k + 1),
                               max(0, int(cc.min()) - k), min(w, int(cc.max()) + k + 1)))
    for it in range(iterations):
        if it and it % 10 == 0:
            r = resample_polyline(p, spacing)
            if len(r) >= 3 and _segments_valid(cmap, r).all():
                p = r
        d = np.diff(p, axis=0)
        ln = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        u = d / ln[:, None]
        f_len = u[1:] - u[:-1]
        q = p[1:-1]
        c, gx, gy = cmap.clearance_and_gradient(q[:, 0], q[:, 1], grid)
        push = weight * spacing * np.maximum(preferred - c, 0.0) / preferred
        f = f_len + push[:, None] * np.stack([gx, gy], axis=1)
        step = 0.5 * spacing * f
        mag = np.hypot(step[:, 0], step[:, 1])
        step *= np.minimum(1.0, max_move / np.maximum(mag, 1e-12))[:, None]
        old = q.copy()
        q += step
        for _ in range(len(q) + 1):
            # segment i joins p[i] and p[i + 1] (= q[i - 1], q[i]); only those near obstacles
            # are checked: one whose end lies in a cell far enough from them is valid
            ln = np.hypot(*np.diff(p, axis=0).T)
            far = _cell_clearance_pts(cmap, p[:, 0], p[:, 1])
            safe = np.maximum(far[:-1], far[1:]) >= safe_base + ln
            bad = np.zeros(len(p) - 1, bool)
            idx = np.nonzero(~safe)[0]
            if idx.size:
                xs, ys = _segment_samples(cmap, p[idx], p[idx + 1])
                bad[idx] = ~cmap.is_valid(xs, ys).all(axis=1)
            if not bad.any():
                break
            moved = np.zeros(len(p), bool)
            moved[:-1] |= bad
            moved[1:] |= bad
            moved = moved[1:-1]
            q[moved] = old[moved]
        if not np.any(mag > 2e-4):  # every point moves less than 0.2 mm: converged
            break
    if not cmap.path_valid(p):
        return None
    return p


# ----------------------------------------------------------------------------------------
# Episodes (start / goal pairs)
# ----------------------------------------------------------------------------------------


@dataclass
class Episode:
    start: tuple[float, float]
    goal: tuple[float, float]
    start_yaw: float
    geodesic_m: float
    euclidean_m: float
    # the shortest route start -> goal (world polyline) when the sampler knows it: the
    # guided planner follows it instead of searching again
    route: np.ndarray | None = field(default=None, repr=False, compare=False)


def habitat_ratio_keep_probability(ratio: float) -> float:
    """Habitat PointNav generator: a pair with geodesic/euclidean below the threshold is kept
    with probability 20 * (ratio - 0.98)^2 (about 1 % at ratio 1.0, 29 % at 1.1)."""
    return float(min(1.0, 20.0 * (ratio - 0.98) ** 2))


def sample_pairs(cmap: ClearanceMap, rng: np.random.Generator, n: int, min_geodesic: float = 1.0,
                 max_geodesic: float = 30.0, straight_ratio: float = 1.1, goal_tries: int = 100,
                 max_starts: int | None = None) -> list[Episode]:
    """``n`` random episodes with start and goal valid, in one connected region, geodesic in
    [min_geodesic, max_geodesic], near-straight pairs mostly rejected (Habitat's rule).

    One geodesic field per start (Dijkstra stopped at ``max_geodesic``), which also gives the
    episode's shortest route; up to ``goal_tries`` goals per start. Positions are uniform
    inside valid cells; the start yaw is uniform in [-pi, pi). Deterministic given ``rng``.
    Raises PlanningError when the map cannot give ``n`` episodes after ``max_starts`` starts
    (default 50 * n + 100).
    """
    if not (0 <= min_geodesic < max_geodesic):
        raise PlanningError(f"trajectories.min_geodesic_m ({min_geodesic}) must be < max_geodesic_m ({max_geodesic})")
    rr, cc = np.nonzero(cmap.valid)
    if rr.size == 0:
        cmap.nearest_valid(0.0, 0.0)  # raises with the explanation
    res = cmap.resolution
    out: list[Episode] = []
    max_starts = 50 * n + 100 if max_starts is None else max_starts
    starts = 0
    g = _graph(cmap) if n else None
    while len(out) < n:
        if starts >= max_starts:
            raise PlanningError(
                f"could draw only {len(out)} of {n} episodes after {starts} start positions with geodesic "
                f"in [{min_geodesic}, {max_geodesic}] m; widen trajectories.min_geodesic_m/max_geodesic_m"
            )
        starts += 1
        k = int(rng.integers(rr.size))
        sx, sy = cmap.plan.pixel_to_world(rr[k], cc[k])
        sx, sy = float(sx + rng.uniform(-0.5, 0.5) * res * 0.999), float(sy + rng.uniform(-0.5, 0.5) * res * 0.999)
        d, pred = _dijkstra(g, g.node_of(int(rr[k]), int(cc[k])), max_geodesic / res, predecessors=True)
        d = d * res
        cand = np.nonzero((d >= min_geodesic) & (d <= max_geodesic))[0]
        if cand.size == 0:
            continue
        cw = g.box[3] - g.box[2]
        for _ in range(goal_tries):
            node = int(cand[int(rng.integers(cand.size))])
            gr, gc = divmod(int(g.cells[node]), cw)
            gx, gy = cmap.plan.pixel_to_world(gr, gc)
            gx = float(gx + rng.uniform(-0.5, 0.5) * res * 0.999)
            gy = float(gy + rng.uniform(-0.5, 0.5) * res * 0.999)
            geo = float(d[node])
            euc = math.hypot(gx - sx, gy - sy)
            ratio = geo / max(euc, 1e-9)
            u = float(rng.random())
            if ratio < straight_ratio and u > habitat_ratio_keep_probability(ratio):
                continue
            yaw = float(rng.uniform(-math.pi, math.pi))
            route = _route_points(cmap, g, pred, (sx, sy), node, (gx, gy))
            out.append(Episode((sx, sy), (gx, gy), yaw, geo, euc, route))
            break
    return out
