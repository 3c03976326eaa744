"""Motion planning on a floor plan: clearance, geodesic distances, OMPL planning, episode sampling.

The robot is a disk of radius ``robot_radius``. A position is *valid* when the cell that
contains it has clearance >= ``robot_radius + margin`` (clearance = Euclidean distance in
metres from the cell centre to the nearest busy cell, minus half a cell, i.e. the distance
to that cell's edge; everything outside the raster counts as busy). The set of valid cells is
the *inflated* free space: obstacles thickened by the robot radius plus the margin, as the
paper thickens the walls (section 6).

Pieces other stages reuse:

* :class:`ClearanceMap` -- ``is_valid(x, y)`` (vectorised), ``motion_valid(p0, p1)``,
  ``clearance_at``, ``nearest_valid``; the closed-loop simulator detects collisions with it.
* :func:`geodesic_distance_field` -- shortest feasible distance (metres, ``inf`` where
  unreachable) from every cell to a goal on the inflated map; SPL's d0 in the evaluation.
* :func:`sample_pairs` -- random start/goal episodes as Habitat's PointNav generator draws them.
* :class:`PathPlanner` -- OMPL (RRT-Connect by default) plus the post-processing that keeps
  paths short and near the middle of free space.

Geodesic field: exact shortest paths on the 16-connected grid graph of valid cell centres
(8 neighbours plus the 8 knight moves; a diagonal or knight move needs the cells it crosses
valid), computed with vectorised Bellman-Ford row sweeps (no scipy). The 16-neighbourhood
overestimates a straight Euclidean distance by at most 2.75 % (about 1 % on average).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .floorplan import FloorPlan

log = logging.getLogger(__name__)

__all__ = [
    "PlanningError",
    "ClearanceMap",
    "geodesic_distance_field",
    "geodesic_distance",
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
]


class PlanningError(ValueError):
    """Bad input for planning (a point in an obstacle, an unknown planner, ...)."""


# ----------------------------------------------------------------------------------------
# Clearance and validity
# ----------------------------------------------------------------------------------------


@dataclass
class ClearanceMap:
    """Clearance (metres) of every cell of a floor plan and the robot-disk validity test."""

    plan: FloorPlan
    robot_radius: float
    margin: float
    clearance: np.ndarray  # (H, W) float64 metres
    valid: np.ndarray  # (H, W) bool: clearance >= robot_radius + margin
    _components: np.ndarray | None = field(default=None, repr=False)
    _grad: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    _field_cache: dict = field(default_factory=dict, repr=False)  # precomputed sweep edges

    @staticmethod
    def from_floorplan(plan: FloorPlan, robot_radius: float = 0.18, margin: float = 0.05) -> "ClearanceMap":
        import cv2

        for key, v in (("robot.radius", robot_radius), ("trajectories.margin", margin)):
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise PlanningError(f"{key} = {v!r}: must be a non-negative number of metres")
        free = np.asarray(plan.free, bool)
        padded = np.zeros((free.shape[0] + 2, free.shape[1] + 2), np.uint8)
        padded[1:-1, 1:-1] = free
        dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        clearance = np.maximum(dist.astype(np.float64) - 0.5, 0.0) * float(plan.resolution)
        clearance[~free] = 0.0
        # cv2 works in float32: allow its rounding (~1e-7 m) at the threshold
        valid = clearance >= float(robot_radius) + float(margin) - 1e-6
        return ClearanceMap(plan=plan, robot_radius=float(robot_radius), margin=float(margin),
                            clearance=clearance, valid=valid)

    # -- lookups ----------------------------------------------------------------------
    @property
    def required_clearance(self) -> float:
        return self.robot_radius + self.margin

    @property
    def resolution(self) -> float:
        return float(self.plan.resolution)

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape  # type: ignore[return-value]

    def _cells(self, x, y):
        row, col = self.plan.world_to_pixel(x, y)
        ok = self.plan.in_bounds(row, col)
        return row, col, ok

    def is_valid(self, x, y):
        """True where the robot disk centred at world (x, y) fits (vectorised)."""
        row, col, ok = self._cells(x, y)
        out = np.zeros(np.shape(row), dtype=bool)
        out[ok] = self.valid[row[ok], col[ok]]
        return out if out.ndim else bool(out)

    def clearance_at(self, x, y):
        """Clearance in metres at world points (0 outside the map; nearest cell)."""
        row, col, ok = self._cells(x, y)
        out = np.zeros(np.shape(row), dtype=np.float64)
        out[ok] = self.clearance[row[ok], col[ok]]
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

    def motion_valid(self, p0, p1) -> bool:
        """True when every point of the segment p0 -> p1 is valid (checked every resolution metres)."""
        x0, y0 = float(p0[0]), float(p0[1])
        x1, y1 = float(p1[0]), float(p1[1])
        n = max(1, int(math.ceil(math.hypot(x1 - x0, y1 - y0) / self.resolution)))
        t = np.linspace(0.0, 1.0, n + 1)
        return bool(np.all(self.is_valid(x0 + t * (x1 - x0), y0 + t * (y1 - y0))))

    def path_valid(self, points) -> bool:
        """True when every segment of the polyline ``points`` (N, 2) is valid."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(p) == 1:
            return bool(self.is_valid(p[0, 0], p[0, 1]))
        return bool(np.all(self.is_valid(*densify(p, self.resolution).T)))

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

    def explain_invalid(self, x: float, y: float, what: str = "point") -> str:
        """A message saying why (x, y) is invalid and where the nearest valid point is."""
        row, col = self.plan.world_to_pixel(x, y)
        row, col = int(row), int(col)
        if not self.plan.in_bounds(row, col):
            xmin, xmax, ymin, ymax = self.plan.extent()
            why = f"is outside the map (x in [{xmin:.2f}, {xmax:.2f}], y in [{ymin:.2f}, {ymax:.2f}] m)"
        elif not self.plan.free[row, col]:
            why = "is in an obstacle (busy cell)"
        else:
            why = (f"is too close to an obstacle (clearance {self.clearance[row, col]:.3f} m < robot radius "
                   f"{self.robot_radius} + margin {self.margin} m)")
        nx, ny, nr, nc, d = self.nearest_valid(x, y)
        return (f"{what} ({x:.3f}, {y:.3f}) m = pixel (row {row}, col {col}) {why}; the nearest valid "
                f"point is ({nx:.3f}, {ny:.3f}) m = pixel (row {nr}, col {nc}), {d:.3f} m away")


def _bilinear(plan: FloorPlan, grid: np.ndarray, x, y):
    r, c = plan.world_to_pixel_float(x, y)
    h, w = grid.shape
    r = np.clip(r, 0, h - 1)
    c = np.clip(c, 0, w - 1)
    r0 = np.clip(np.floor(r).astype(np.int64), 0, max(h - 2, 0))
    c0 = np.clip(np.floor(c).astype(np.int64), 0, max(w - 2, 0))
    r1 = np.minimum(r0 + 1, h - 1)
    c1 = np.minimum(c0 + 1, w - 1)
    fr = r - r0
    fc = c - c0
    v = (grid[r0, c0] * (1 - fr) * (1 - fc) + grid[r0, c1] * (1 - fr) * fc
         + grid[r1, c0] * fr * (1 - fc) + grid[r1, c1] * fr * fc)
    return v


# ----------------------------------------------------------------------------------------
# Geodesic distance field (16-connected grid, vectorised row sweeps)
# ----------------------------------------------------------------------------------------

# Moves from the row above (di = -1, -2) to a cell; the mirror moves come from below.
_DOWN_MOVES: tuple[tuple[int, int], ...] = ((-1, 0), (-1, -1), (-1, 1), (-1, -2), (-1, 2), (-2, -1), (-2, 1))
_BIG = 1.0e6  # larger than any distance in cells (with cost factors) on a floor plan
# Rounding of the prefix-sum trick (offsets up to W * _BIG) is ~1e-7 cells; the sweeps stop
# when a whole cycle improves no cell by more than this (cells).
_EPS = 1.0e-5
_STATS: dict[str, int] = {}


def _shift(a: np.ndarray, di: int, dj: int, fill) -> np.ndarray:
    """out[i, j] = a[i + di, j + dj] (fill outside)."""
    h, w = a.shape
    out = np.full_like(a, fill)
    i0, i1 = max(0, -di), min(h, h - di)
    j0, j1 = max(0, -dj), min(w, w - dj)
    if i0 < i1 and j0 < j1:
        out[i0:i1, j0:j1] = a[i0 + di:i1 + di, j0 + dj:j1 + dj]
    return out


def _crossed_cells(di: int, dj: int) -> list[tuple[int, int]]:
    """Offsets (relative to the target) of the cells a move from (di, dj) passes through."""
    if abs(di) == 1 and abs(dj) == 1:
        return [(di, 0), (0, dj)]
    if abs(di) == 1 and abs(dj) == 2:
        return [(di, dj // 2), (0, dj // 2)]
    if abs(di) == 2 and abs(dj) == 1:
        return [(di // 2, 0), (di // 2, dj)]
    return []


def _edge_costs(valid: np.ndarray, cost: np.ndarray, di: int, dj: int) -> np.ndarray:
    """Cost of the move from cell (i+di, j+dj) to (i, j), indexed by target (inf if blocked)."""
    ok = valid & _shift(valid, di, dj, False)
    for oi, oj in _crossed_cells(di, dj):
        ok &= _shift(valid, oi, oj, False)
    length = math.hypot(di, dj)
    e = length * 0.5 * (cost + _shift(cost, di, dj, np.inf))
    return np.where(ok, e, np.inf)


class _Sweeper:
    """Row sweeps (top-down and bottom-up) of one grid orientation, with precomputed edges.

    The distance array lives padded by 2 cells of ``inf`` on every side, so the sources of
    the moves of row i are one gather ``Dflat[(i + 2) * Wp + offsets]``.
    """

    def __init__(self, valid: np.ndarray, cost: np.ndarray):
        h, w = valid.shape
        self.h, self.w, self.wp = h, w, w + 4
        cols = 2 + np.arange(w)
        self.down = np.empty((h, len(_DOWN_MOVES), w), np.float32)
        self.up = np.empty((h, len(_DOWN_MOVES), w), np.float32)
        for k, (di, dj) in enumerate(_DOWN_MOVES):
            self.down[:, k, :] = _edge_costs(valid, cost, di, dj)
            self.up[:, k, :] = _edge_costs(valid, cost, -di, -dj)
        self.off_down = np.array([di * self.wp + dj for di, dj in _DOWN_MOVES])[:, None] + cols[None, :]
        self.off_up = np.array([-di * self.wp - dj for di, dj in _DOWN_MOVES])[:, None] + cols[None, :]
        hx = _edge_costs(valid, cost, 0, -1)
        fin = np.isfinite(hx)
        self.co = np.cumsum(np.where(fin, hx, 0.0), axis=1) + np.cumsum(~fin, axis=1) * _BIG
        self.rows_any = valid.any(axis=1)

    def sweep(self, Dp: np.ndarray, downward: bool, mod: np.ndarray, rel: np.ndarray, clock: list[int]) -> None:
        """Relax every row whose sources changed since it was last relaxed in this direction.

        ``mod[i]`` is the clock of row i's last change, ``rel[i]`` the clock of its last
        relaxation in this direction; rows with nothing new are skipped.
        """
        flat = Dp.reshape(-1)
        E, off = (self.down, self.off_down) if downward else (self.up, self.off_up)
        rows = range(self.h) if downward else range(self.h - 1, -1, -1)
        step = -1 if downward else 1
        wp, w, h, any_ = self.wp, self.w, self.h, self.rows_any
        tmp = np.empty(w)
        for i in rows:
            if not any_[i]:
                continue
            a, b = i + step, i + 2 * step
            newest = max(mod[i], mod[a] if 0 <= a < h else -1, mod[b] if 0 <= b < h else -1)
            if newest <= rel[i]:
                continue
            r = Dp[i + 2, 2:w + 2]
            old = r.copy()
            cand = (flat[off + (i + 2) * wp] + E[i]).min(axis=0)
            np.minimum(r, cand, out=r)
            _row_propagate(r, self.co[i], tmp)
            clock[0] += 1
            if np.any(r < old - _EPS):
                mod[i] = clock[0]
            rel[i] = clock[0]


def _row_propagate(r: np.ndarray, co: np.ndarray, tmp: np.ndarray) -> None:
    """Relax horizontal moves along one row (both directions) with prefix sums, in place.

    ``co`` = prefix sums of the horizontal move costs within runs of finite cost, plus run
    index * _BIG: a minimum taken across a blocked move then comes out >= _BIG / 2 and
    never beats a real distance (such values are turned into inf at the end).
    """
    np.subtract(r, co, out=tmp)
    np.minimum.accumulate(tmp, out=tmp)
    tmp += co
    np.minimum(r, tmp, out=r)
    np.add(r, co, out=tmp)
    rev = tmp[::-1]
    np.minimum.accumulate(rev, out=rev)
    tmp -= co
    np.minimum(r, tmp, out=r)


def _sweepers(valid: np.ndarray, cost: np.ndarray | None, cache: dict | None, key: Any = "sweepers"):
    if cache is not None and key in cache:
        return cache[key]
    h, w = valid.shape
    c = np.ones((h, w), np.float64) if cost is None else np.asarray(cost, np.float64)
    c = np.where(valid, c, np.inf)
    out = (_Sweeper(valid, c), _Sweeper(np.ascontiguousarray(valid.T), np.ascontiguousarray(c.T)))
    if cache is not None:
        for old in [k for k in cache if k != "sweepers" and k != key][:-1]:
            del cache[old]  # keep the plain edges and at most two weighted sets
        cache[key] = out
    return out


def _distance_field_grid(valid: np.ndarray, sources: Sequence[tuple[int, int]], resolution: float,
                         cost: np.ndarray | None = None, max_cycles: int = 10_000,
                         cache: dict | None = None, cache_key: Any = "sweepers") -> np.ndarray:
    """Exact shortest 16-connected path lengths (x resolution) from ``sources`` to every cell.

    Bellman-Ford in sweeps: rows top-down and bottom-up, then columns left-right and
    right-left (the transposed grid), each row also relaxed along itself; repeated until
    a whole cycle changes nothing (the fixed point is the exact shortest-path distance).
    """
    h, w = valid.shape
    rows, cols = _sweepers(valid, cost, cache, cache_key)
    Dp = np.full((h + 4, w + 4), np.inf)
    Dt = np.full((w + 4, h + 4), np.inf)
    for (r, c) in sources:
        if valid[r, c]:
            Dp[r + 2, c + 2] = 0.0
            Dt[c + 2, r + 2] = 0.0
    clock = [0]
    rmod, cmod = np.zeros(h, np.int64), np.zeros(w, np.int64)
    rrel = [np.full(h, -1, np.int64), np.full(h, -1, np.int64)]
    crel = [np.full(w, -1, np.int64), np.full(w, -1, np.int64)]
    for (r, c) in sources:
        rmod[r] = cmod[c] = 1
    clock[0] = 1
    inner = (slice(2, h + 2), slice(2, w + 2))
    inner_t = (slice(2, w + 2), slice(2, h + 2))
    for _cycle in range(max_cycles):
        start_clock = clock[0]
        rows.sweep(Dp, True, rmod, rrel[0], clock)
        rows.sweep(Dp, False, rmod, rrel[1], clock)
        with np.errstate(invalid="ignore"):
            dcol = (Dt[inner_t] - Dp[inner].T > _EPS).any(axis=1)
        clock[0] += 1
        cmod[dcol] = clock[0]
        Dt[inner_t] = Dp[inner].T
        cols.sweep(Dt, True, cmod, crel[0], clock)
        cols.sweep(Dt, False, cmod, crel[1], clock)
        with np.errstate(invalid="ignore"):
            drow = (Dp[inner] - Dt[inner_t].T > _EPS).any(axis=1)
        clock[0] += 1
        rmod[drow] = clock[0]
        Dp[inner] = Dt[inner_t].T
        if rmod.max() <= start_clock and cmod.max() <= start_clock:
            break
    _STATS["cycles"] = _cycle + 1
    D = Dp[2:h + 2, 2:w + 2]
    D[(D >= _BIG * 0.5) | ~valid] = np.inf
    return D * float(resolution)


def geodesic_distance_field(cmap: ClearanceMap, goal_xy, cost: np.ndarray | None = None,
                            max_distance: float | None = None, cost_key: Any = None) -> np.ndarray:
    """Shortest feasible distance (metres) from every cell to ``goal_xy`` on the inflated map.

    Returns an (H, W) float64 array, ``inf`` where unreachable (or invalid). The goal cell is
    0. ``cost`` is an optional per-cell cost factor (>= 1 recommended) that makes the field a
    weighted distance (the expert uses it to prefer clearance). ``max_distance`` crops the
    computation to the box that can hold distances up to it (exact for values <= it; values
    beyond are ``inf`` or over-estimates). The move costs of the whole map are cached on
    ``cmap`` (for ``cost=None``, or under ``cost_key`` for a weighted field), which makes
    later fields of the same map about twice as fast.
    Raises PlanningError when the goal is not a valid position.
    """
    gx, gy = float(goal_xy[0]), float(goal_xy[1])
    if not cmap.is_valid(gx, gy):
        raise PlanningError(cmap.explain_invalid(gx, gy, "goal"))
    row, col = cmap.plan.world_to_pixel(gx, gy)
    row, col = int(row), int(col)
    h, w = cmap.shape
    out = np.full((h, w), np.inf)
    r0, r1, c0, c1 = 0, h, 0, w
    if max_distance is not None and np.isfinite(max_distance):
        k = int(math.ceil(max_distance / cmap.resolution)) + 2
        box = (max(0, row - k), min(h, row + k + 1), max(0, col - k), min(w, col + k + 1))
        # a small crop is cheaper; a large one loses the cached edges of the whole map
        if (box[1] - box[0]) * (box[3] - box[2]) < 0.4 * h * w:
            r0, r1, c0, c1 = box
    sub_cost = None if cost is None else np.asarray(cost)[r0:r1, c0:c1]
    whole = (r0, r1, c0, c1) == (0, h, 0, w)
    cache = cmap._field_cache if whole and (cost is None or cost_key is not None) else None
    key = "sweepers" if cost is None else ("cost", cost_key)
    out[r0:r1, c0:c1] = _distance_field_grid(cmap.valid[r0:r1, c0:c1], [(row - r0, col - c0)],
                                             cmap.resolution, sub_cost, cache=cache, cache_key=key)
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
    return float(field_value(cmap, geodesic_distance_field(cmap, goal_xy), *start_xy))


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
             window: int = 400) -> np.ndarray:
    """Greedy string pulling: from each kept vertex jump to the farthest vertex (within
    ``window`` vertices) that it sees along a valid segment.

    With ``min_clearance`` a shortcut must also keep that clearance (or the lower clearance
    of the stretch of path it replaces), so the result never gets closer to obstacles.
    Deterministic (no randomness); all candidate segments of a vertex are checked at once.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(p)
    if n <= 2:
        return p.copy()
    res = cmap.resolution
    vclr = cmap.clearance_at(p[:, 0], p[:, 1]) if min_clearance is not None else None
    out = [0]
    i = 0
    while i < n - 1:
        js = np.arange(i + 1, min(n, i + 1 + window))
        seg = p[js] - p[i]
        m = int(math.ceil(float(np.hypot(seg[:, 0], seg[:, 1]).max()) / res)) + 1
        t = np.linspace(0.0, 1.0, m + 1)
        xs = p[i, 0] + seg[:, 0:1] * t[None, :]
        ys = p[i, 1] + seg[:, 1:2] * t[None, :]
        ok = cmap.is_valid(xs, ys).all(axis=1)
        if vclr is not None:
            need = np.minimum(min_clearance, np.minimum.accumulate(vclr[i:js[-1] + 1])[1:])
            ok &= cmap.clearance_at(xs, ys).min(axis=1) >= need - 1e-9
        ok[0] = True  # the path's own next segment
        j = int(js[np.nonzero(ok)[0][-1]])
        out.append(j)
        i = j
    return p[out]


# ----------------------------------------------------------------------------------------
# OMPL planning
# ----------------------------------------------------------------------------------------

_OMPL_SEEDED: list[int] = []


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
    time_limit_s: float = 60.0  # wall-clock safety limit per query (machine dependent)
    max_iterations: int = 300_000  # deterministic limit (planner loop iterations) per query; binds first
    range_m: float = 0.0  # planner step size (0 = OMPL default)
    postprocess: bool = True  # shortcut + clearance elastic band + clearance-keeping shortcut
    preferred_clearance_m: float = 0.5  # push the path up to this clearance
    clearance_weight: float = 4.0  # strength of the push (1/m), against path length
    band_spacing_m: float = 0.1  # spacing of the elastic-band points
    band_iterations: int = 150

    @staticmethod
    def from_config(traj: dict[str, Any] | None) -> "PlannerParams":
        traj = dict(traj or {})
        p = PlannerParams()
        keys = {
            "planner": "planner", "time_limit_s": "time_limit_s", "max_iterations": "max_iterations",
            "range_m": "range_m", "postprocess": "postprocess",
            "preferred_clearance_m": "preferred_clearance_m", "clearance_weight": "clearance_weight",
            "band_spacing_m": "band_spacing_m", "band_iterations": "band_iterations",
        }
        for k, attr in keys.items():
            if k in traj:
                cur, v = getattr(p, attr), traj[k]
                ok = isinstance(v, bool) if isinstance(cur, bool) else (
                    isinstance(v, str) if isinstance(cur, str) else isinstance(v, (int, float)) and not isinstance(v, bool))
                if not ok:
                    raise PlanningError(f"trajectories.{k} = {v!r}: expected a {type(cur).__name__}")
                setattr(p, attr, type(cur)(v))
        p.validate()
        return p

    def validate(self, where: str = "trajectories") -> None:
        names = planner_names()
        if self.planner not in names:
            raise PlanningError(f"{where}.planner = {self.planner!r}: unknown OMPL planner; valid: {', '.join(names)}")
        for k in ("time_limit_s", "band_spacing_m"):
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


@dataclass
class PlanResult:
    status: str  # ok / timeout / unreachable / invalid_start / invalid_goal
    path: np.ndarray  # (N, 2) final path (empty when not ok)
    raw_path: np.ndarray  # (M, 2) planner output before post-processing
    plan_time_s: float  # wall clock (non-deterministic; never put into hashed tables)
    message: str = ""
    iterations: int = 0  # planner loop iterations (termination-condition checks)


class PathPlanner:
    """OMPL planning on a ClearanceMap; one instance per map, many queries."""

    def __init__(self, cmap: ClearanceMap, params: PlannerParams | None = None):
        from ompl import base as ob, geometric as og

        self.cmap = cmap
        self.params = params or PlannerParams()
        self.params.validate()
        plan = cmap.plan
        xmin, xmax, ymin, ymax = plan.extent()
        space = ob.RealVectorStateSpace(2)
        b = ob.RealVectorBounds(2)
        b.setLow(0, xmin)
        b.setHigh(0, xmax - 1e-9)
        b.setLow(1, ymin)
        b.setHigh(1, ymax - 1e-9)
        space.setBounds(b)
        si = ob.SpaceInformation(space)
        flat = cmap.valid.astype(np.uint8).tobytes()
        h, w = cmap.shape
        ox, oy = plan.origin
        inv = 1.0 / plan.resolution
        floor = math.floor

        def is_valid(s) -> bool:
            c = floor((s[0] - ox) * inv)
            r = h - 1 - floor((s[1] - oy) * inv)
            return 0 <= r < h and 0 <= c < w and flat[r * w + c] == 1

        self._checker = is_valid
        si.setStateValidityChecker(is_valid)
        si.setStateValidityCheckingResolution(min(0.5, plan.resolution / si.getMaximumExtent()))
        si.setup()
        self._space, self._si = space, si
        self._ob, self._og = ob, og

    def _make_planner(self):
        cls = getattr(self._og, self.params.planner)
        p = cls(self._si)
        if self.params.range_m > 0 and hasattr(p, "setRange"):
            p.setRange(self.params.range_m)
        return p

    def plan(self, start, goal) -> PlanResult:
        ob, og = self._ob, self._og
        cm = self.cmap
        empty = np.zeros((0, 2))
        sx, sy = float(start[0]), float(start[1])
        gx, gy = float(goal[0]), float(goal[1])
        if not cm.is_valid(sx, sy):
            return PlanResult("invalid_start", empty, empty, 0.0, cm.explain_invalid(sx, sy, "start"))
        if not cm.is_valid(gx, gy):
            return PlanResult("invalid_goal", empty, empty, 0.0, cm.explain_invalid(gx, gy, "goal"))
        if cm.component_at(sx, sy) != cm.component_at(gx, gy):
            return PlanResult("unreachable", empty, empty, 0.0,
                              "start and goal lie in different connected regions of the inflated free space")
        t0 = time.perf_counter()
        counter = [0]
        if cm.motion_valid((sx, sy), (gx, gy)):
            raw = np.array([[sx, sy], [gx, gy]])
        else:
            ss = og.SimpleSetup(self._si)
            st = self._space.allocState()
            st[0], st[1] = sx, sy
            gs = self._space.allocState()
            gs[0], gs[1] = gx, gy
            ss.setStartAndGoalStates(st, gs)
            ss.setPlanner(self._make_planner())
            limit, tmax = int(self.params.max_iterations), t0 + float(self.params.time_limit_s)
            clock = time.perf_counter

            def stop() -> bool:
                counter[0] += 1
                return counter[0] > limit or clock() > tmax

            if self.params.planner in _THREADED_PLANNERS:
                # these evaluate the termination condition in a second thread, where a Python
                # callable would wait for the GIL forever: a C++ timed condition instead
                ptc = ob.timedPlannerTerminationCondition(float(self.params.time_limit_s))
            else:
                ptc = ob.PlannerTerminationCondition(stop)
            status = ss.solve(ptc)
            if not ss.haveExactSolutionPath():
                return PlanResult("timeout", empty, empty, time.perf_counter() - t0,
                                  f"{self.params.planner}: {status} after {counter[0]} iterations", counter[0])
            sol = ss.getSolutionPath()
            raw = np.array([[sol.getState(i)[0], sol.getState(i)[1]] for i in range(sol.getStateCount())])
        path = self.postprocess(raw) if self.params.postprocess else raw
        return PlanResult("ok", path, raw, time.perf_counter() - t0, "", counter[0])

    # -- post-processing --------------------------------------------------------------
    def postprocess(self, raw: np.ndarray) -> np.ndarray:
        """Shortcut, push toward clearance (elastic band), shortcut again keeping clearance.

        Deterministic; the result is valid (falls back to the plain shortcut otherwise).
        """
        cm = self.cmap
        prm = self.params
        short = shortcut(cm, raw)
        dense_short = densify(short, prm.band_spacing_m)
        if prm.preferred_clearance_m <= cm.required_clearance or prm.band_iterations == 0:
            return dense_short
        band = elastic_band(cm, short, prm.preferred_clearance_m, prm.clearance_weight,
                            prm.band_spacing_m, prm.band_iterations)
        if band is None:
            return dense_short
        keep = shortcut(cm, band, min_clearance=prm.preferred_clearance_m)
        out = densify(keep, prm.band_spacing_m)  # keeps every vertex: no corner is cut
        if not cm.path_valid(out):
            return dense_short
        return out


def elastic_band(cmap: ClearanceMap, points: np.ndarray, preferred: float, weight: float,
                 spacing: float, iterations: int) -> np.ndarray | None:
    """Move interior points up the clearance gradient (while clearance < ``preferred``)
    against the path-length gradient; a move that makes a point invalid is undone.

    Energy: length + weight * integral of (preferred - clearance)_+^2 / (2 preferred) ds.
    Returns None when the band could not be kept valid.
    """
    p = resample_polyline(points, spacing)
    if len(p) < 3:
        return p
    max_move = 0.25 * spacing
    for it in range(iterations):
        if it and it % 10 == 0:
            p = resample_polyline(p, spacing)
            if len(p) < 3:
                break
        d = np.diff(p, axis=0)
        ln = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        u = d / ln[:, None]
        f_len = u[1:] - u[:-1]
        q = p[1:-1]
        c = cmap.clearance_bilinear(q[:, 0], q[:, 1])
        gx, gy = cmap.clearance_gradient(q[:, 0], q[:, 1])
        push = weight * spacing * np.maximum(preferred - c, 0.0) / preferred
        f = f_len + push[:, None] * np.stack([gx, gy], axis=1)
        step = 0.5 * spacing * f
        mag = np.hypot(step[:, 0], step[:, 1])
        step *= np.minimum(1.0, max_move / np.maximum(mag, 1e-12))[:, None]
        new = q + step
        ok = cmap.is_valid(new[:, 0], new[:, 1])
        q[ok] = new[ok]
        if not np.any(mag > 1e-5):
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


def habitat_ratio_keep_probability(ratio: float) -> float:
    """Habitat PointNav generator: a pair with geodesic/euclidean below the threshold is kept
    with probability 20 * (ratio - 0.98)^2 (about 1 % at ratio 1.0, 29 % at 1.1)."""
    return float(min(1.0, 20.0 * (ratio - 0.98) ** 2))


def sample_pairs(cmap: ClearanceMap, rng: np.random.Generator, n: int, min_geodesic: float = 1.0,
                 max_geodesic: float = 30.0, straight_ratio: float = 1.1, goal_tries: int = 100,
                 max_starts: int | None = None) -> list[Episode]:
    """``n`` random episodes with start and goal valid, in one connected region, geodesic in
    [min_geodesic, max_geodesic], near-straight pairs mostly rejected (Habitat's rule).

    One geodesic field per start (cropped to ``max_geodesic``); up to ``goal_tries`` goals per
    start. Positions are uniform inside valid cells; the start yaw is uniform in [-pi, pi).
    Deterministic given ``rng``. Raises PlanningError when the map cannot give ``n`` episodes
    after ``max_starts`` starts (default 50 * n + 100).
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
        f = geodesic_distance_field(cmap, (sx, sy), max_distance=max_geodesic)
        cr, ccand = np.nonzero((f >= min_geodesic) & (f <= max_geodesic))
        if cr.size == 0:
            continue
        for _ in range(goal_tries):
            g = int(rng.integers(cr.size))
            gx, gy = cmap.plan.pixel_to_world(cr[g], ccand[g])
            gx = float(gx + rng.uniform(-0.5, 0.5) * res * 0.999)
            gy = float(gy + rng.uniform(-0.5, 0.5) * res * 0.999)
            geo = float(f[cr[g], ccand[g]])
            euc = math.hypot(gx - sx, gy - sy)
            ratio = geo / max(euc, 1e-9)
            u = float(rng.random())
            if ratio < straight_ratio and u > habitat_ratio_keep_probability(ratio):
                continue
            yaw = float(rng.uniform(-math.pi, math.pi))
            out.append(Episode((sx, sy), (gx, gy), yaw, geo, euc))
            break
    return out
