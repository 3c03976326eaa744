"""Map services of one area: validity and motion checks on the floor plan inflated by the robot
radius, geodesic distances (one implementation: :mod:`indoornav.planning`'s exact field, with a
self-contained grid fallback), seeded episode sampling and the one expert (:meth:`World.expert`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..actions import (
    MOVE_FORWARD,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    ActionSpace,
)
from ..floorplan import FloorPlan

log = logging.getLogger(__name__)


class EvaluationError(ValueError):
    """Bad input or configuration for evaluation; the message names the file or key."""



# ----------------------------------------------------------------------------------------
# Grid geometry (self-contained fallback for the planning module)
# ----------------------------------------------------------------------------------------

_FAR = 1.0e6  # finite "unreached" value for the relaxations (cells)


def _accumulate_pass(D: np.ndarray, free: np.ndarray, reverse: bool) -> np.ndarray:
    """Relax along rows in one direction: D[c] = min_k D[k] + |c - k| within a free run."""
    if reverse:
        return _accumulate_pass(D[:, ::-1], free[:, ::-1], False)[:, ::-1]
    W = D.shape[1]
    c = np.arange(W, dtype=np.float64)[None, :]
    seg = np.cumsum(~free, axis=1).astype(np.float64)
    big = 4.0 * _FAR
    val = np.where(free, D - c, _FAR) - seg * big
    cm = np.minimum.accumulate(val, axis=1)
    res = cm + seg * big + c
    return np.where(free, np.minimum(D, res), np.inf)


def grid_geodesic(free: np.ndarray, seeds_rc: np.ndarray, seed_values: np.ndarray | None = None) -> np.ndarray:
    """8-connected shortest path lengths (in cells) over ``free`` from seed cells; inf if unreachable.

    Exact fixpoint of the Bellman equations (steps 1 and sqrt 2), by repeated straight-run
    passes and diagonal relaxations until nothing changes.
    """
    free = np.asarray(free, bool)
    D = np.full(free.shape, np.inf)
    seeds_rc = np.asarray(seeds_rc, np.int64).reshape(-1, 2)
    vals = np.zeros(len(seeds_rc)) if seed_values is None else np.asarray(seed_values, np.float64)
    ok = free[seeds_rc[:, 0], seeds_rc[:, 1]]
    if not ok.any():
        return D
    D[seeds_rc[ok, 0], seeds_rc[ok, 1]] = vals[ok]
    s2 = math.sqrt(2.0)
    for _ in range(100000):
        prev = D.copy()
        D = _accumulate_pass(D, free, False)
        D = _accumulate_pass(D, free, True)
        D = _accumulate_pass(D.T, free.T, False).T
        D = _accumulate_pass(D.T, free.T, True).T
        # diagonals
        for dr, dc in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            src = np.full_like(D, np.inf)
            rs = slice(max(dr, 0), D.shape[0] + min(dr, 0))
            rd = slice(max(-dr, 0), D.shape[0] + min(-dr, 0))
            cs = slice(max(dc, 0), D.shape[1] + min(dc, 0))
            cd = slice(max(-dc, 0), D.shape[1] + min(-dc, 0))
            src[rs, cs] = D[rd, cd] + s2
            D = np.where(free, np.minimum(D, src), np.inf)
        D[D >= _FAR] = np.inf
        if np.array_equal(prev, D):
            break
    return D


def largest_component(valid: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of the valid cells (where episodes are drawn)."""
    import cv2

    nlab, lab = cv2.connectedComponents(np.asarray(valid, np.uint8), connectivity=8)
    if nlab <= 1:
        raise EvaluationError("the inflated floor plan has no free cell; check robot.radius and the floor plan")
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    return lab == int(np.argmax(sizes))


class GridWorld:
    """Validity, motion checks and geodesic distances on a floor plan inflated by the robot radius."""

    def __init__(self, plan: FloorPlan, radius: float):
        import cv2

        self.plan = plan
        self.radius = float(radius)
        dist = cv2.distanceTransform(plan.free.astype(np.uint8), cv2.DIST_L2, 5) * plan.resolution
        self.clearance = dist
        self.valid = plan.free & (dist > self.radius)
        self._fields: dict[tuple[float, float], np.ndarray] = {}

    def is_valid(self, x, y) -> np.ndarray:
        r, c = self.plan.world_to_pixel(x, y)
        ok = self.plan.in_bounds(r, c)
        out = np.zeros(np.shape(r), bool)
        out[ok] = self.valid[r[ok], c[ok]]
        return out

    def motion_valid(self, x0, y0, x1, y1) -> bool:
        n = max(2, int(math.ceil(math.hypot(x1 - x0, y1 - y0) / (0.5 * self.plan.resolution))) + 1)
        t = np.linspace(0.0, 1.0, n)
        return bool(self.is_valid(x0 + t * (x1 - x0), y0 + t * (y1 - y0)).all())

    def field(self, gx: float, gy: float) -> np.ndarray:
        """Geodesic distance in metres from every cell centre to the goal (inf where unreachable)."""
        key = (round(float(gx), 6), round(float(gy), 6))
        f = self._fields.get(key)
        if f is None:
            rr, cc, dist = self._around(gx, gy)
            # Seeds must be valid cells in line of sight of the goal.
            keep = self.valid[rr, cc]
            D = grid_geodesic(self.valid, np.stack([rr[keep], cc[keep]], 1), dist[keep] / self.plan.resolution)
            f = D * self.plan.resolution
            if len(self._fields) > 256:
                self._fields.clear()
            self._fields[key] = f
        return f

    def geodesic(self, x, y, gx, gy) -> float:
        """Geodesic distance from (x, y) to the goal: min over the 3x3 cells around (x, y) of
        field(cell) + |p - cell centre| (euclidean when the goal is within one cell)."""
        if math.hypot(x - gx, y - gy) <= self.plan.resolution:
            return math.hypot(x - gx, y - gy)
        f = self.field(gx, gy)
        rr, cc, dist = self._around(x, y)
        v = f[rr, cc] + dist
        return float(v.min()) if len(v) else float("inf")

    def _around(self, x: float, y: float):
        """The in-map cells of the 3x3 block around (x, y) and their centres' distances to it."""
        plan = self.plan
        r, c = plan.world_to_pixel(x, y)
        rr, cc = np.mgrid[r - 1 : r + 2, c - 1 : c + 2]
        rr, cc = rr.ravel(), cc.ravel()
        ok = plan.in_bounds(rr, cc)
        rr, cc = rr[ok], cc[ok]
        wx, wy = plan.pixel_to_world(rr, cc)
        return rr, cc, np.hypot(wx - x, wy - y)

    def sample_pairs(self, n: int, seed: int, min_geodesic: float = 1.0, max_geodesic: float = 1e9) -> list[tuple]:
        """``n`` (start_x, start_y, start_yaw, goal_x, goal_y) with geodesic distance in range."""
        rng = np.random.default_rng(seed)
        comp = largest_component(self.valid)
        cells = np.argwhere(comp)
        out = []
        tries = 0
        while len(out) < n:
            tries += 1
            if tries > 50 * n + 100:
                raise EvaluationError(
                    f"could only sample {len(out)} of {n} episodes with geodesic distance in "
                    f"[{min_geodesic}, {max_geodesic}] m; lower evaluation.min_geodesic"
                )
            g = cells[rng.integers(len(cells))]
            gx, gy = self.plan.pixel_to_world(g[0], g[1])
            f = self.field(float(gx), float(gy))
            cand = np.argwhere(comp & (f >= min_geodesic) & (f <= max_geodesic))
            if len(cand) == 0:
                continue
            s = cand[rng.integers(len(cand))]
            sx, sy = self.plan.pixel_to_world(s[0], s[1])
            yaw = float(rng.uniform(-math.pi, math.pi))
            out.append((float(sx), float(sy), yaw, float(gx), float(gy)))
        return out


class GreedyExpert:
    """Fallback expert: of the 36 headings reachable by turning, the one whose forward step is
    valid and lands closest to the goal (geodesically); turn toward it, or step forward when it
    is the current heading; STOP within ``stop_distance`` of the goal."""

    def __init__(self, world, goal, space: ActionSpace, stop_distance: float):
        self.world = world
        self.gx, self.gy = float(goal[0]), float(goal[1])
        self.space = space
        self.stop_distance = float(stop_distance)
        self.n_turn = max(1, int(round(math.pi / space.turn_angle)))

    def act(self, x, y, yaw) -> int:
        if math.hypot(x - self.gx, y - self.gy) <= self.stop_distance:
            return STOP
        best, best_k = math.inf, None
        for k in sorted(range(-self.n_turn, self.n_turn + 1), key=abs):
            h = yaw + k * self.space.turn_angle
            nx, ny = x + self.space.forward_step * math.cos(h), y + self.space.forward_step * math.sin(h)
            if not self.world.motion_valid(x, y, nx, ny):
                continue
            v = self.world.geodesic(nx, ny, self.gx, self.gy) + 1e-3 * abs(k)
            if v < best:
                best, best_k = v, k
        if best_k is None or best_k == 0:
            return MOVE_FORWARD if best_k == 0 else TURN_LEFT
        return TURN_LEFT if best_k > 0 else TURN_RIGHT


def _planning():
    try:
        from .. import planning

        planning.ClearanceMap, planning.geodesic_distance_field, planning.sample_pairs  # noqa: B018
        return planning
    except (ImportError, AttributeError):  # the planning module is optional for this stage
        return None


@dataclass
class World:
    """Map services for one area: validity and motion checks on the inflated floor plan,
    geodesic distances, episode sampling and the expert.

    Backed by :mod:`indoornav.planning` (``ClearanceMap``, ``geodesic_distance_field``,
    ``sample_pairs``) when it is importable (``backend == "planning"``), by :class:`GridWorld`
    otherwise; ``use_planning=False`` forces the grid.
    """

    plan: FloorPlan
    radius: float
    space: ActionSpace
    success_distance: float = 0.2
    area: str = ""
    margin: float = 0.05
    use_planning: bool = True
    expert_options: dict = field(default_factory=dict)
    trajectories: dict = field(default_factory=dict)  # the trajectory stage's planner keys
    backend: str = field(init=False, default="grid")

    def __post_init__(self):
        pl = _planning() if self.use_planning else None
        self._fields: dict[tuple[float, float], np.ndarray] = {}
        if pl is not None:
            self.backend = "planning"
            self._pl = pl
            self.cmap = pl.ClearanceMap.from_floorplan(self.plan, self.radius, self.margin)
            self.valid = self.cmap.valid
        else:
            self._pl = None
            self.cmap = GridWorld(self.plan, self.radius + self.margin)
            self.valid = self.cmap.valid

    def motion_valid(self, x0, y0, x1, y1) -> bool:
        if self._pl is not None:
            return bool(self.cmap.motion_valid((x0, y0), (x1, y1)))
        return self.cmap.motion_valid(x0, y0, x1, y1)

    def is_valid(self, x, y):
        return self.cmap.is_valid(x, y)

    def field(self, gx: float, gy: float) -> np.ndarray:
        """Geodesic distance (metres) from every cell to the goal, cached per goal."""
        key = (round(float(gx), 6), round(float(gy), 6))
        f = self._fields.get(key)
        if f is None:
            f = self._pl.geodesic_distance_field(self.cmap, (gx, gy)) if self._pl is not None else self.cmap.field(gx, gy)
            if len(self._fields) >= 64:
                self._fields.clear()
            self._fields[key] = f
        return f

    def geodesic(self, x, y, gx, gy) -> float:
        """Geodesic distance from (x, y) to the goal: euclidean within one cell of the goal, else
        min over the 3x3 cells around (x, y) of field(cell) + |p - cell centre|."""
        plan = self.plan
        d = math.hypot(x - gx, y - gy)
        # In line of sight on the inflated map the straight segment is the shortest path.
        if d <= 1.5 * plan.resolution or (d <= 3.0 and self.motion_valid(x, y, gx, gy)):
            return d
        f = self.field(gx, gy)
        r, c = plan.world_to_pixel(x, y)
        rr, cc = np.mgrid[int(r) - 1 : int(r) + 2, int(c) - 1 : int(c) + 2]
        rr, cc = rr.ravel(), cc.ravel()
        ok = plan.in_bounds(rr, cc)
        rr, cc = rr[ok], cc[ok]
        if not len(rr):
            return math.inf
        wx, wy = plan.pixel_to_world(rr, cc)
        return float(max(d, (f[rr, cc] + np.hypot(wx - x, wy - y)).min()))

    def sample_episodes(self, n: int, seed: int, min_geodesic: float = 1.0, max_geodesic: float = 30.0,
                        straight_ratio: float = 1.1) -> list["Episode"]:
        """Episodes as the trajectory stage draws its pairs (``planning.sample_pairs``), seeded."""
        if self._pl is not None:
            eps = self._pl.sample_pairs(self.cmap, np.random.default_rng(seed), n, min_geodesic, max_geodesic,
                                        straight_ratio=straight_ratio)
            pairs = [(e.start[0], e.start[1], e.start_yaw, e.goal[0], e.goal[1]) for e in eps]
        else:
            pairs = self.cmap.sample_pairs(n, seed, min_geodesic, max_geodesic)
        return [
            Episode(i, float(sx), float(sy), float(syaw), float(gx), float(gy), self.geodesic(sx, sy, gx, gy))
            for i, (sx, sy, syaw, gx, gy) in enumerate(pairs)
        ]

    def planner(self):
        """The trajectory stage's OMPL planner on this map (built once)."""
        if getattr(self, "_planner", None) is None:
            from ompl import util as ou

            from ..planning import PathPlanner, PlannerParams

            ou.setLogLevel(ou.LOG_ERROR)

            self._planner = PathPlanner(self.cmap, PlannerParams.from_config(self.trajectories))
        return self._planner

    def expert(self, goal, start=None) -> Any:
        """The one expert (:class:`indoornav.nav.expert.PathExpert`) for ``goal``: it plans with
        the trajectory stage's planner from ``start`` (or from the first pose it is asked
        about), follows the plan, and replans from any state off it.

        Without the planning module (``use_planning=False``) a greedy geodesic expert."""
        if self._pl is None:
            # The fallback stops a little inside the success radius, so its STOP always counts.
            return GreedyExpert(self, goal, self.space, stop_distance=0.75 * self.success_distance)
        from ..trajectories import plan_attempts
        from .expert import PathExpert

        gx, gy = float(goal[0]), float(goal[1])
        traj = self.trajectories or {}
        ratio = float(traj.get("replan_ratio", 1.3))
        attempts = int(traj.get("max_attempts", 3))

        def replan(x, y):
            best = plan_attempts(self.planner(), (x, y), (gx, gy), self.geodesic(x, y, gx, gy), ratio, attempts)[0]
            return None if best is None else best.path

        lookahead = float(self.expert_options.get("lookahead", traj.get("lookahead_m", 0.6)))
        ex = PathExpert(self.cmap, (gx, gy), self.space, self.success_distance, lookahead, replan=replan)
        if start is not None:
            path = replan(float(start[0]), float(start[1]))
            if path is not None:
                ex.set_path(path)
        return ex


@dataclass
class Episode:
    episode_id: int
    start_x: float
    start_y: float
    start_yaw: float
    goal_x: float
    goal_y: float
    geodesic: float  # d0, metres
