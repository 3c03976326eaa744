"""The map a robot builds online from depth and pose, a grid planner on it, egocentric crops.

:class:`EgoMap` is an allocentric grid (``cell`` metres, default 0.1 m) on a canvas around the
episode's start and goal (the robot knows both: PointNav's GPS+compass; it does not know the
building). Each depth frame is back-projected with the camera intrinsics and the pose:
points between ``obstacle_min_z`` above the floor and the robot's height mark their cell
*occupied*, floor points mark theirs *explored* (free). A FORWARD that did not move the robot
(a collision, known from the unchanged GPS reading) marks the cell just ahead as *bumped*.
Unknown cells count as free for planning (optimistic, as in CMP and Active Neural SLAM).

When the goal cannot be reached on the map with the full inflation (a door half closed by an
open leaf, a gap narrowed by noisy wall points, a bump marked in a doorway), the planner
relaxes: it plans again with the inflation one cell smaller, down to one cell, and at last
without the bumps. Only when even that map has no route does it head for the point goal.

:meth:`EgoMap.cost_to_go` is the geodesic distance (metres) to the goal over the map with
occupied cells inflated by the robot radius (8-connected Dijkstra, SciPy's csgraph).
:meth:`EgoMap.features` gives the policy's egocentric input: for each scale (0.1 m and 0.4 m
cells by default) a ``size`` x ``size`` crop centred on the robot, rotated so that its heading
points up, with channels occupied, explored, goal and relative cost-to-go.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

N_MAP_CHANNELS = 4  # occupied, explored, goal, relative cost-to-go
MAP_CHANNELS = ("occupied", "explored", "goal", "cost_to_go")


@dataclass(frozen=True)
class MapSpec:
    cell: float = 0.1  # metres per cell of the allocentric map
    scales: tuple[int, ...] = (1, 4)  # crop cell = cell * scale
    size: int = 32  # crop side (cells)
    margin: float = 14.0  # canvas margin round the start and goal (metres): room for the detours a wall makes
    obstacle_min_z: float = 0.1  # points this high above the floor are obstacles...
    robot_height: float = 1.0  # ...up to the robot's height
    radius: float = 0.23  # inflation for planning (robot radius + margin)
    max_depth: float = 10.0
    plan_pool: int = 2  # the planner grid pools plan_pool x plan_pool map cells (traversable if any is; walls inflated by the radius stay closed)
    replan_every: int = 16  # steps between cost-to-go updates while the map changes (sooner when the route is blocked)
    inflation_cost: float = 10.0  # > 0: cells within the radius but beyond one cell of an obstacle cost 1 + this per metre (soft inflation)

    @staticmethod
    def from_config(mcfg: dict, robot: dict | None = None, margin: float = 0.05) -> "MapSpec":
        robot = robot or {}
        m = dict(mcfg.get("map") or {})
        return MapSpec(
            cell=float(m.get("cell_m", 0.1)),
            scales=tuple(int(s) for s in m.get("scales", (1, 4))),
            size=int(m.get("size", 32)),
            margin=float(m.get("canvas_margin_m", 14.0)),
            obstacle_min_z=float(m.get("obstacle_min_z", 0.1)),
            robot_height=float(robot.get("height", 1.0)),
            radius=float(robot.get("radius", 0.18)) + float(margin),
            max_depth=float(mcfg.get("max_depth", 10.0)),
            replan_every=int(m.get("replan_every", 16)),
            plan_pool=int(m.get("plan_pool", 2)),
            inflation_cost=float(m.get("inflation_cost", 10.0)),
        )


class GridGraph:
    """8-connected grid graph of fixed shape; per query only the edge weights change."""

    def __init__(self, shape: tuple[int, int], cell: float):
        from scipy.sparse import csr_matrix

        H, W = shape
        idx = np.arange(H * W).reshape(H, W)
        src, dst, w = [], [], []
        for dr, dc, c in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2))):
            c0, c1 = (0, W - dc) if dc >= 0 else (-dc, W)
            a = idx[0 : H - dr, c0:c1].ravel()
            b = idx[dr:H, c0 + dc : c1 + dc].ravel()
            src += [a, b]
            dst += [b, a]
            w += [np.full(len(a), c * cell)] * 2
        self.src = np.concatenate(src)
        self.dst = np.concatenate(dst)
        self.w = np.concatenate(w)
        m = csr_matrix((np.arange(1, len(self.w) + 1, dtype=np.float64), (self.src, self.dst)), shape=(H * W, H * W))
        self._order = m.data.astype(np.int64) - 1  # csr position -> edge
        self._indptr, self._indices = m.indptr, m.indices
        self._rows = np.repeat(np.arange(H * W), np.diff(m.indptr))
        self.shape = (H, W)

    def distances(self, free: np.ndarray, source: int, node_cost: np.ndarray | None = None) -> np.ndarray:
        """Shortest distances from ``source`` over ``free`` cells; ``node_cost``: a factor per
        cell (an edge costs its length times the mean factor of its two ends)."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        f = free.ravel()
        e = self._order
        ok = f[self.src[e]] & f[self.dst[e]]
        keep = ok
        H, W = self.shape
        rows = self._rows
        counts = np.bincount(rows[keep], minlength=H * W)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        data = self.w[e]
        if node_cost is not None:
            nc = node_cost.ravel()
            data = data * (0.5 * (nc[self.src[e]] + nc[self.dst[e]]))
        g = csr_matrix((data[keep], self._indices[keep], indptr), shape=(H * W, H * W))
        d = dijkstra(g, directed=True, indices=int(source))
        return d.reshape(H, W)


class EgoMap:
    """Occupancy / explored grid of one episode, built from depth frames and poses."""

    def __init__(self, spec: MapSpec, start_xy, goal_xy, camera, floor_z: float = 0.0, graph_cache: dict | None = None,
                 extent=None):
        self.spec = spec
        c = spec.cell
        q = max(spec.scales)
        pts = np.array([start_xy, goal_xy] + ([] if extent is None else [tuple(p) for p in extent]), np.float64).reshape(-1, 2)
        lo = pts.min(axis=0) - spec.margin  # the canvas: start, goal and ``extent`` (the doors of a room route)
        hi = pts.max(axis=0) + spec.margin
        W = int(math.ceil((hi[0] - lo[0]) / c / q)) * q
        H = int(math.ceil((hi[1] - lo[1]) / c / q)) * q
        self.x0, self.y1 = float(lo[0]), float(lo[1] + H * c)  # top-left corner: row 0 is the top (max y)
        self.shape = (H, W)
        self.occupied = np.zeros((H, W), bool)
        self.bumps = np.zeros((H, W), bool)  # cells ahead of blocked FORWARDs
        self.level = 0  # relaxation of the current plan (0: full inflation with bumps)
        self.explored = np.zeros((H, W), bool)
        self.goal = (float(goal_xy[0]), float(goal_xy[1]))
        self.camera = camera
        self.floor_z = float(floor_z)
        W_img, H_img = int(camera.width), int(camera.height)
        u, v = np.meshgrid(np.arange(W_img), np.arange(H_img))
        self._a = ((u - camera.cx) / camera.fx).ravel()  # right
        self._b = ((v - camera.cy) / camera.fy).ravel()  # down
        self._cost: np.ndarray | None = None
        self._cost_step = -10**9
        self._dirty = True
        self.steps = 0
        self._version = 0
        self._trav: np.ndarray | None = None
        self._trav_version = -1
        cache = graph_cache if graph_cache is not None else {}
        p = spec.plan_pool
        if H % p or W % p:
            raise ValueError(f"map.plan_pool = {p} must divide the map's scales ({spec.scales})")
        key = (H // p, W // p, c * p)
        if key not in cache:
            if len(cache) > 8:
                cache.clear()
            cache[key] = GridGraph((H // p, W // p), c * p)
        self._graph = cache[key]
        gr, gc = self.cell_of(*self.goal)
        self._goal_rc = (int(np.clip(gr, 0, H - 1)), int(np.clip(gc, 0, W - 1)))

    def set_goal(self, goal_xy) -> None:
        """A new goal (a room-graph planner's next target): the next plan aims at it."""
        g = (float(goal_xy[0]), float(goal_xy[1]))
        if math.hypot(g[0] - self.goal[0], g[1] - self.goal[1]) < 1e-6:  # the same goal (up to rounding)
            return
        H, W = self.shape
        self.goal = g
        gr, gc = self.cell_of(*g)
        self._goal_rc = (int(np.clip(gr, 0, H - 1)), int(np.clip(gc, 0, W - 1)))
        self._cost = None
        self._trav = None
        self._dirty = True

    # -- geometry ----------------------------------------------------------------------
    def cell_of(self, x, y):
        c = self.spec.cell
        col = np.floor((np.asarray(x, np.float64) - self.x0) / c).astype(np.int64)
        row = np.floor((self.y1 - np.asarray(y, np.float64)) / c).astype(np.int64)
        return row, col

    def _mark(self, grid: np.ndarray, x, y) -> bool:
        r, c = self.cell_of(x, y)
        H, W = self.shape
        ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        r, c = r[ok], c[ok]
        new = bool((~grid[r, c]).any()) if len(r) else False
        grid[r, c] = True
        if new and grid is not self.explored:
            self._version += 1
        return new

    # -- updates -----------------------------------------------------------------------
    def integrate(self, depth_mm: np.ndarray, pose) -> None:
        """Add one depth frame (uint16 mm, 0 = no hit) seen from ``pose`` (x, y, yaw)."""
        x, y, yaw = (float(v) for v in pose)
        z = np.asarray(depth_mm, np.float64).ravel() / 1000.0
        hit = (z > 0) & (z <= self.spec.max_depth)
        z, a, b = z[hit], self._a[hit], self._b[hit]
        h = float(self.camera.height_m) - b * z  # height above the floor
        fwd = (math.cos(yaw), math.sin(yaw))
        right = (math.sin(yaw), -math.cos(yaw))
        px = x + z * fwd[0] + a * z * right[0]
        py = y + z * fwd[1] + a * z * right[1]
        obst = (h >= self.spec.obstacle_min_z) & (h <= self.spec.robot_height)
        floor = h < self.spec.obstacle_min_z
        if self._mark(self.occupied, px[obst], py[obst]):
            self._dirty = True
        self._mark(self.explored, px[floor], py[floor])
        self._mark(self.explored, np.array([x]), np.array([y]))
        self.steps += 1

    def collision(self, pose, step: float) -> None:
        """A FORWARD from ``pose`` was blocked: something lies just ahead. The cell one step
        plus half the radius ahead is marked (one cell, not a line across: a bump on a door
        frame must not close the doorway on the map)."""
        x, y, yaw = (float(v) for v in pose)
        d = step + self.spec.radius * 0.5
        px = np.array([x + d * math.cos(yaw)])
        py = np.array([y + d * math.sin(yaw)])
        if self._mark(self.bumps, px, py):
            self._dirty = True
            self._cost_step = -10**9  # replan at once: the way ahead is blocked

    # -- planning ----------------------------------------------------------------------
    def levels(self) -> list[tuple[int, bool]]:
        """The relaxations tried in turn: (inflation in cells, with bumps)."""
        k = int(math.ceil(self.spec.radius / self.spec.cell))
        return [(j, True) for j in range(k, 0, -1)] + [(1, False)]

    def traversable(self, level: int | None = None) -> np.ndarray:
        """Cells the robot may plan through at a relaxation level (default: the current plan's)."""
        level = self.level if level is None else int(level)
        key = (self._version, level)
        if self._trav is not None and self._trav_version == key:
            return self._trav
        import cv2

        k, with_bumps = self.levels()[level]
        ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
        obst = self.occupied | self.bumps if with_bumps else self.occupied
        infl = cv2.dilate(obst.astype(np.uint8), ker) > 0
        free = ~infl
        gr, gc = self._goal_rc
        free[max(0, gr - 1) : gr + 2, max(0, gc - 1) : gc + 2] = True
        self._trav, self._trav_version = free, key
        return free

    def cost_to_go(self, xy=None, force: bool = False) -> np.ndarray:
        """Geodesic distance (m) to the goal on the inflated map (unknown = free), cached.

        Recomputed when new obstacles block the cached route ahead of ``xy`` (the descent of
        the cached field over the next ``4 m``), after a collision, or every ``replan_every``
        steps while the map has changed."""
        need = self._cost is None or force
        if not need and xy is not None:
            r, c = (int(v) for v in self.cell_of(float(xy[0]), float(xy[1])))
            H, W = self.shape
            # the robot stands where the inflated map says it cannot: plan again from here
            need = 0 <= r < H and 0 <= c < W and not np.isfinite(self._cost[r, c]) and self._cost_step != self.steps
        if not need and self._dirty:
            need = self.steps - self._cost_step >= self.spec.replan_every
            if not need and xy is not None:
                need = self._route_blocked(float(xy[0]), float(xy[1]))
        if need:
            H, W = self.shape
            rc = None
            if xy is not None:
                r, c = (int(v) for v in self.cell_of(float(xy[0]), float(xy[1])))
                rc = (r, c) if 0 <= r < H and 0 <= c < W else None
            for level in range(len(self.levels())):
                cost = self._plan(level, rc)
                if rc is None or np.isfinite(cost[rc]):
                    break
            self._cost, self.level = cost, level
            self._cost_step = self.steps
            self._dirty = False
            self.replans = getattr(self, "replans", 0) + 1
        return self._cost

    def plan_free(self, level: int | None = None) -> np.ndarray:
        """The cells the planner may pass: ``traversable(level)``, or with soft inflation
        (``inflation_cost`` > 0, full inflation) those one cell clear of an obstacle."""
        level = self.level if level is None else int(level)
        if self.spec.inflation_cost > 0 and level == 0:
            key = ("soft", self._version, self._goal_rc)
            if getattr(self, "_soft_key", None) != key:
                import cv2

                k = int(math.ceil(self.spec.radius / self.spec.cell))
                big = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
                one = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
                # what the robot has seen: one cell; where it has bumped: the whole radius
                blocked = (cv2.dilate(self.occupied.astype(np.uint8), one) > 0) | (cv2.dilate(self.bumps.astype(np.uint8), big) > 0)
                free = ~blocked
                gr, gc = self._goal_rc
                free[max(0, gr - 1) : gr + 2, max(0, gc - 1) : gc + 2] = True
                self._soft, self._soft_key = free, key
            return self._soft
        return self.traversable(level)

    def _plan(self, level: int, rc) -> np.ndarray:
        p = self.spec.plan_pool
        free = self.plan_free(level)
        cost = None
        if self.spec.inflation_cost > 0 and level == 0:
            # within the robot's radius of an obstacle (but not touching it): passable at a price,
            # so a narrow doorway the map has drawn a little too narrow stays the way through
            cost = np.where(self.traversable(0), 1.0, 1.0 + self.spec.inflation_cost)
        H, W = self.shape
        if rc is not None:  # the robot's own cell is free, whatever the inflation says
            r, c = rc
            free = free.copy()
            free[max(0, r - 1) : r + 2, max(0, c - 1) : c + 2] = True
        fine = free
        if p > 1:
            free = free.reshape(H // p, p, W // p, p).any(axis=(1, 3))
        if cost is not None and p > 1:
            cost = cost.reshape(H // p, p, W // p, p).min(axis=(1, 3))
        gr, gc = self._goal_rc
        gr, gc = gr // p, gc // p
        free[gr, gc] = True
        d = self._graph.distances(free, gr * (W // p) + gc, cost)
        return _refine(d, p, self.spec.cell, fine) if p > 1 else d

    def descent(self, x: float, y: float, n: int) -> list[tuple[int, int]]:
        """Up to ``n`` cells of steepest descent of the cached cost-to-go from (x, y)."""
        cost = self._cost
        H, W = self.shape
        r, c = (int(v) for v in self.cell_of(x, y))
        out = []
        if cost is None or not (0 <= r < H and 0 <= c < W):
            return out
        if not np.isfinite(cost[r, c]):  # inside an inflated obstacle: start from the best cell nearby
            r0, r1, c0, c1 = max(0, r - 3), min(H, r + 4), max(0, c - 3), min(W, c + 4)
            win = cost[r0:r1, c0:c1]
            if not np.isfinite(win).any():
                return out
            rr, cc = np.mgrid[r0:r1, c0:c1]
            j = int(np.argmin(win + np.hypot(rr - r, cc - c) * self.spec.cell))
            r, c = int(rr.ravel()[j]), int(cc.ravel()[j])
            out.append((r, c))
        for _ in range(n):
            best, br, bc = cost[r, c], r, c
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < H and 0 <= cc < W and cost[rr, cc] < best:
                        best, br, bc = cost[rr, cc], rr, cc
            if (br, bc) == (r, c):
                break
            r, c = br, bc
            out.append((r, c))
        return out

    def _route_blocked(self, x: float, y: float) -> bool:
        cells = self.descent(x, y, int(round(4.0 / self.spec.cell)))
        if not cells:
            return True
        free = self.plan_free()
        rc = np.array(cells)
        return bool((~free[rc[:, 0], rc[:, 1]]).any())

    def value_at(self, x: float, y: float) -> float:
        """Cost-to-go at a point: min over its 3x3 cells of cost + distance to the cell."""
        cost = self.cost_to_go((x, y))
        r, c = self.cell_of(x, y)
        H, W = self.shape
        best = math.inf
        cs = self.spec.cell
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = int(r) + dr, int(c) + dc
                if 0 <= rr < H and 0 <= cc < W and np.isfinite(cost[rr, cc]):
                    cx = self.x0 + (cc + 0.5) * cs
                    cy = self.y1 - (rr + 0.5) * cs
                    best = min(best, float(cost[rr, cc]) + math.hypot(cx - x, cy - y))
        return best

    def subgoal(self, pose, lookahead: float = 0.6, horizon: float = 2.0) -> tuple[float, float]:
        """The short-term goal: (distance, bearing relative to the heading) of the farthest point
        of the cost-to-go's descent within ``horizon`` that the robot sees along a straight,
        traversable segment (a string-pulled carrot, like the expert's), at least the point
        ``lookahead`` along it; the point goal when there is no descent."""
        x, y, yaw = (float(v) for v in pose)
        self.cost_to_go((x, y))
        cs = self.spec.cell
        cells = self.descent(x, y, int(math.ceil(max(horizon, lookahead) / cs)))
        if cells:
            rc = np.asarray(cells, np.float64)
            px = self.x0 + (rc[:, 1] + 0.5) * cs
            py = self.y1 - (rc[:, 0] + 0.5) * cs
            k_min = min(len(cells) - 1, int(math.ceil(lookahead / cs)) - 1)
            free = self.traversable()
            H, W = self.shape
            t = np.linspace(0.0, 1.0, 24)[None, :]
            sx = x + t * (px[:, None] - x)
            sy = y + t * (py[:, None] - y)
            r, c = self.cell_of(sx, sy)
            ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
            seen = np.where(ok, free[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)], False)
            r0, c0 = self.cell_of(x, y)
            if 0 <= r0 < H and 0 <= c0 < W and not free[r0, c0]:
                seen[:, :3] = True  # standing in an inflated cell: judge the way out beyond it
            vis = np.flatnonzero(seen.all(axis=1))
            j = int(vis.max()) if len(vis) and vis.max() >= k_min else k_min
            tx, ty = float(px[j]), float(py[j])
        else:
            tx, ty = self.goal
        ang = math.atan2(ty - y, tx - x) - yaw
        return math.hypot(tx - x, ty - y), math.atan2(math.sin(ang), math.cos(ang))

    # -- policy input ------------------------------------------------------------------
    def features(self, pose) -> np.ndarray:
        """(len(scales) * 4, size, size) uint8 egocentric crops (heading up)."""
        import cv2

        x, y, yaw = (float(v) for v in pose)
        sp = self.spec
        cost = self.cost_to_go((x, y))
        here = self.value_at(x, y)
        span = 0.5 * sp.size * sp.cell * max(sp.scales)
        # only the window the largest crop can reach (aligned to the coarsest pooling, so the
        # pooled cells are the same as on the whole map): the crops equal those of the whole map
        q = max(sp.scales)
        reach = int(math.ceil(span * math.sqrt(2.0) / sp.cell)) + 2 * q
        r, c = (int(v) for v in self.cell_of(x, y))
        H, W = self.shape
        r0, c0 = max(0, (r - reach) // q * q), max(0, (c - reach) // q * q)
        r1, c1 = min(H, -(-(r + reach + 1) // q) * q), min(W, -(-(c + reach + 1) // q) * q)
        if r1 <= r0 or c1 <= c0:  # the robot is far off the canvas: nothing of the map in view
            r0, c0, r1, c1 = 0, 0, q, q
        cost = cost[r0:r1, c0:c1]
        if np.isfinite(here):
            rel = np.clip((cost - here) / span, -1.0, 1.0)
            rel = np.where(np.isfinite(cost), rel, 1.0)
        else:
            rel = np.ones(cost.shape)
        goal = np.zeros(cost.shape, np.float32)
        out = []
        occ = self.occupied[r0:r1, c0:c1] | self.bumps[r0:r1, c0:c1]
        base = np.stack([occ.astype(np.float32), self.explored[r0:r1, c0:c1].astype(np.float32), goal,
                         ((rel + 1.0) * 0.5).astype(np.float32)], axis=-1)
        for s in sp.scales:
            cell = sp.cell * s
            # crop pixel (u, v) -> world: pos + (u - m) * cell * right + (m - v) * cell * fwd;
            # world -> map pixel (cell centres at integers): col = (x - x0)/c - 0.5, row = (y1 - y)/c - 0.5
            c = sp.cell
            fx, fy = math.cos(yaw), math.sin(yaw)
            rx, ry = math.sin(yaw), -math.cos(yaw)
            m = 0.5 * (sp.size - 1)
            k = cell / c
            M = np.array([
                [k * rx, -k * fx, (x - self.x0) / c - 0.5 - k * rx * m + k * fx * m - c0],
                [-k * ry, k * fy, (self.y1 - y) / c - 0.5 + k * ry * m - k * fy * m - r0],
            ], np.float64)
            flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            if s == 1:
                src = base
            else:
                src = _pool(base, s)
                # pooled map: coordinates in pooled cells
                M = np.concatenate([M[:, :2] / s, (M[:, 2:] + 0.5) / s - 0.5], axis=1)
            crop = cv2.warpAffine(src, M, (sp.size, sp.size), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                  borderValue=(0.0, 0.0, 0.0, 1.0))
            crop = crop.reshape(sp.size, sp.size, N_MAP_CHANNELS)
            # goal: a disc at the goal's crop position, clamped to the border when outside
            dx, dy = self.goal[0] - x, self.goal[1] - y
            gu = m + (dx * rx + dy * ry) / cell
            gv = m - (dx * fx + dy * fy) / cell
            e = max(abs(gu - m), abs(gv - m))
            if e > m - 1:
                gu = m + (gu - m) * (m - 1) / e
                gv = m + (gv - m) * (m - 1) / e
            g = np.zeros((sp.size, sp.size), np.uint8)
            cv2.circle(g, (int(round(gu)), int(round(gv))), 1, 1, -1)
            crop[..., 2] = g
            out.append(crop)
        f = np.concatenate(out, axis=-1).transpose(2, 0, 1)
        return np.clip(np.round(f * 255.0), 0, 255).astype(np.uint8)


def _refine(coarse: np.ndarray, p: int, cell: float, fine_free: np.ndarray) -> np.ndarray:
    """A fine field from a coarse one: each fine cell takes min over the 3 x 3 coarse cells
    around its own of (their value + distance between the centres); inf where not free."""
    h, w = coarse.shape
    pad = np.pad(coarse, 1, constant_values=np.inf)
    out = np.full((h * p, w * p), np.inf)
    for a in range(p):
        for b in range(p):
            fy = (a + 0.5) / p - 0.5  # fine centre offset from the coarse centre, in coarse cells
            fx = (b + 0.5) / p - 0.5
            best = np.full((h, w), np.inf)
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    dist = math.hypot(dr - fy, dc - fx) * p * cell
                    np.minimum(best, pad[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] + dist, out=best)
            out[a::p, b::p] = best
    out[~fine_free] = np.inf
    return out


def _pool(a: np.ndarray, s: int) -> np.ndarray:
    """Pool (H, W, C) by s: max for occupied, explored and goal, min for the cost channel."""
    H, W, C = a.shape
    rows = a.reshape(H // s, s, W, C)  # reduce the rows first: contiguous blocks, 4x faster than axis=(1, 3)
    out = rows.max(axis=1).reshape(H // s, W // s, s, C).max(axis=2)
    out[..., 3] = rows[..., 3].min(axis=1).reshape(H // s, W // s, s).min(axis=2)
    return out


def camera_from_dataset(dcfg: dict, robot: dict | None):
    from ..rendering import CameraSpec

    return CameraSpec(int(dcfg.get("width", 64)), int(dcfg.get("height", 64)), float(dcfg.get("fov_deg", 90.0)),
                      float((robot or {}).get("camera_height", 0.8)))
