"""Closed-loop evaluation of navigation policies (Habitat PointNav metrics) and DAgger rollouts.

The simulator's state is the pose (x, y, yaw); actions move it with
:func:`indoornav.actions.apply_action`. A MOVE_FORWARD whose motion is not valid on the
floor plan inflated by the robot radius leaves the robot in place and counts a collision.
Observations are rendered online for the current pose. An episode ends when the policy
calls STOP or after ``max_steps`` actions.

Metrics (Habitat's definitions): success = STOP called with the geodesic distance to the goal
at most ``success_distance``; SPL = S * d0 / max(d0, L) with d0 the geodesic start-goal
distance and L the length travelled; SoftSPL = max(0, 1 - dT / d0) * d0 / max(d0, L) with dT
the final geodesic distance to the goal.

Map services (validity, motion checks, geodesic distances, episode pairs, the expert) go
through :class:`World`, which uses :mod:`indoornav.planning` / :mod:`indoornav.trajectories`
when they provide them and a self-contained grid implementation otherwise.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .actions import (
    ACTIONS,
    MOVE_FORWARD,
    N_ACTIONS,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    ActionSpace,
    apply_action,
    wrap_angle,
)
from .floorplan import FloorPlan
from .artifacts import derive_seed, versions, write_json_atomic, write_parquet_atomic, write_png_atomic

log = logging.getLogger(__name__)


class EvaluationError(ValueError):
    """Bad input or configuration for evaluation; the message names the file or key."""


EVAL_DEFAULTS: dict[str, Any] = {
    "episodes_per_area": 30,
    "max_steps": 500,
    "min_geodesic_m": None,  # None: trajectories.min_geodesic_m (episodes drawn like the expert's pairs)
    "max_geodesic_m": None,  # None: trajectories.max_geodesic_m
    "straight_ratio": None,  # None: trajectories.straight_ratio
    "baselines": ["expert", "mapping_agent", "goal_follower", "forward_only", "random"],
    "nthreads": 0,
    "figure_scale": 2,
    "collision_aware": True,  # networks mask FORWARD at headings where it was just blocked (NetworkPolicy)
    "compare_plain": False,  # also evaluate every network without collision-aware decoding ("<name>_plain")
    "compare_learned_stop": True,  # also evaluate recurrent networks with their own STOP ("<name>_learned_stop")
    "train_floors": None,  # training areas evaluated beside the test areas (None: the first of learning.train_areas)
}


def evaluation_config(cfg: dict | None, where: str = "evaluation", trajectories: dict | None = None) -> dict[str, Any]:
    out = dict(EVAL_DEFAULTS)
    out.update(cfg or {})
    traj = trajectories or {}
    for key, dflt in (("min_geodesic_m", 2.0), ("max_geodesic_m", 30.0), ("straight_ratio", 1.1)):
        if out[key] is None:
            out[key] = float(traj.get(key, dflt))
        out[key] = float(out[key])
    for key in ("episodes_per_area", "max_steps"):
        if int(out[key]) < 1:
            raise EvaluationError(f"{where}.{key} = {out[key]!r}: must be a positive int")
        out[key] = int(out[key])
    if not 0 <= out["min_geodesic_m"] < out["max_geodesic_m"]:
        raise EvaluationError(f"{where}.min_geodesic_m/max_geodesic_m: need 0 <= min < max (metres)")
    bad = [b for b in out["baselines"] if b not in BASELINES and b != "mapping_agent"]
    if bad:
        raise EvaluationError(f"{where}.baselines: unknown {bad}; known: {sorted(BASELINES)}")
    return out


# ----------------------------------------------------------------------------------------
# Metrics
# ----------------------------------------------------------------------------------------


def spl(success, d0, length) -> np.ndarray:
    """SPL = S * d0 / max(d0, L) (Anderson et al. 2018)."""
    s = np.asarray(success, np.float64)
    d0 = np.asarray(d0, np.float64)
    L = np.asarray(length, np.float64)
    return s * d0 / np.maximum(np.maximum(d0, L), 1e-12)


def soft_spl(d0, d_final, length) -> np.ndarray:
    """SoftSPL = max(0, 1 - dT / d0) * d0 / max(d0, L) (Habitat)."""
    d0 = np.asarray(d0, np.float64)
    dT = np.asarray(d_final, np.float64)
    L = np.asarray(length, np.float64)
    progress = np.maximum(0.0, 1.0 - dT / np.maximum(d0, 1e-12))
    return progress * d0 / np.maximum(np.maximum(d0, L), 1e-12)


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
        import cv2

        rng = np.random.default_rng(seed)
        nlab, lab = cv2.connectedComponents(self.valid.astype(np.uint8), connectivity=8)
        if nlab <= 1:
            raise EvaluationError("the inflated floor plan has no free cell; check robot.radius and the floor plan")
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        comp = lab == int(np.argmax(sizes))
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
        from . import planning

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

            from .planning import PathPlanner, PlannerParams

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
        from .nav.expert import PathExpert, plan_path

        gx, gy = float(goal[0]), float(goal[1])
        traj = self.trajectories or {}
        ratio = float(traj.get("replan_ratio", 1.3))
        attempts = int(traj.get("max_attempts", 3))

        def replan(x, y):
            return plan_path(self.planner(), (x, y), (gx, gy), self.geodesic(x, y, gx, gy), ratio, attempts)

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


# ----------------------------------------------------------------------------------------
# Policies
# ----------------------------------------------------------------------------------------


class Policy:
    """Batched closed-loop policy. ``act`` gets the indices of active episodes and their state."""

    name = "policy"
    needs_obs = False
    modalities: tuple[str, ...] = ()

    def reset(self, world: World, episodes: Sequence[Episode], seed: int) -> None:
        self.world = world
        self.episodes = list(episodes)

    def act(self, idx: np.ndarray, poses: np.ndarray, prev_action: np.ndarray, obs: dict | None) -> np.ndarray:
        raise NotImplementedError


class ExpertPolicyAdapter(Policy):
    name = "expert"

    def reset(self, world, episodes, seed):
        super().reset(world, episodes, seed)
        self.experts = [world.expert((e.goal_x, e.goal_y), (e.start_x, e.start_y)) for e in self.episodes]

    def act(self, idx, poses, prev_action, obs):
        return np.array([self.experts[i].act(float(p[0]), float(p[1]), float(p[2])) for i, p in zip(idx, poses)], np.int64)


class RandomPolicy(Policy):
    """Uniform over the four actions (STOP included), seeded per area."""

    name = "random"

    def reset(self, world, episodes, seed):
        super().reset(world, episodes, seed)
        self.rng = np.random.default_rng(derive_seed(seed, "random_policy"))

    def act(self, idx, poses, prev_action, obs):
        return self.rng.integers(0, N_ACTIONS, size=len(idx)).astype(np.int64)


class ForwardOnlyPolicy(Policy):
    """Always MOVE_FORWARD (never calls STOP; Habitat's blind baseline)."""

    name = "forward_only"

    def act(self, idx, poses, prev_action, obs):
        return np.full(len(idx), MOVE_FORWARD, np.int64)


class GoalFollowerPolicy(Policy):
    """Blind: turn toward the point goal, go forward, STOP within the success distance (no map)."""

    name = "goal_follower"

    def act(self, idx, poses, prev_action, obs):
        out = np.empty(len(idx), np.int64)
        half = 0.5 * self.world.space.turn_angle
        for k, (i, p) in enumerate(zip(idx, poses)):
            e = self.episodes[i]
            d = math.hypot(e.goal_x - p[0], e.goal_y - p[1])
            err = float(wrap_angle(math.atan2(e.goal_y - p[1], e.goal_x - p[0]) - p[2]))
            if d <= 0.75 * self.world.success_distance:
                out[k] = STOP
            elif abs(err) > half:
                out[k] = TURN_LEFT if err > 0 else TURN_RIGHT
            else:
                out[k] = MOVE_FORWARD
        return out


class ScriptedPolicy(Policy):
    """Plays fixed action lists (one per episode); STOP after the list ends. For tests."""

    name = "scripted"

    def __init__(self, scripts: Sequence[Sequence[int]]):
        self.scripts = [list(s) for s in scripts]

    def reset(self, world, episodes, seed):
        super().reset(world, episodes, seed)
        self.t = np.zeros(len(self.episodes), np.int64)

    def act(self, idx, poses, prev_action, obs):
        out = []
        for i in idx:
            s = self.scripts[i]
            out.append(s[self.t[i]] if self.t[i] < len(s) else STOP)
            self.t[i] += 1
        return np.array(out, np.int64)


BASELINES: dict[str, Callable[[], Policy]] = {
    "expert": ExpertPolicyAdapter,
    "random": RandomPolicy,
    "forward_only": ForwardOnlyPolicy,
    "goal_follower": GoalFollowerPolicy,
}


# ----------------------------------------------------------------------------------------
# Simulator
# ----------------------------------------------------------------------------------------


def observe(renderer, poses: np.ndarray, modalities: Sequence[str]) -> dict[str, np.ndarray]:
    """Render the poses and encode like the stored frames (depth uint16 mm, rgb uint8)."""
    from .learning import depth_to_mm

    if not len(poses):
        return {}
    mods = tuple(m for m in modalities if m in ("rgb", "depth"))
    out = renderer.render(np.asarray(poses, np.float64), modalities=mods)
    res = {}
    if "depth" in out:
        res["depth"] = depth_to_mm(out["depth"])
    if "rgb" in out:
        res["rgb"] = np.asarray(out["rgb"], np.uint8)
    return res


@dataclass
class Rollout:
    """Result of simulating a set of episodes with one policy."""

    records: list[dict]
    paths: list[np.ndarray]  # per episode (T+1, 3) poses
    actions: list[np.ndarray]  # per episode (T,) executed actions
    samples: dict | None = None  # DAgger: visited states with expert labels and observations


def simulate(
    world: World,
    episodes: Sequence[Episode],
    policy: Policy,
    seed: int,
    renderer=None,
    max_steps: int = 500,
    label_expert: bool = False,
    beta: float = 0.0,
    record_modalities: Sequence[str] = (),
) -> Rollout:
    """Run all episodes in lock-step (one batched render + policy call per step).

    ``label_expert``: also query the expert at every visited state and return the samples
    (pose, goal, previous action, expert action, observations) for DAgger; with ``beta`` > 0
    the expert's action is executed instead of the policy's with probability ``beta``.
    """
    n = len(episodes)
    space = world.space
    policy.reset(world, episodes, seed)
    experts = [world.expert((e.goal_x, e.goal_y), (e.start_x, e.start_y)) for e in episodes] if label_expert else None
    mix_rng = np.random.default_rng(derive_seed(seed, "dagger_mix"))
    poses = np.array([[e.start_x, e.start_y, e.start_yaw] for e in episodes], np.float64).reshape(n, 3)
    prev = np.full(n, -1, np.int64)
    done = np.zeros(n, bool)
    stop_called = np.zeros(n, bool)
    steps = np.zeros(n, np.int64)
    coll = np.zeros(n, np.int64)
    length = np.zeros(n)
    paths = [[poses[i].copy()] for i in range(n)]
    acts: list[list[int]] = [[] for _ in range(n)]
    mods = tuple(dict.fromkeys(tuple(policy.modalities) + tuple(record_modalities)))
    need_obs = (policy.needs_obs or bool(record_modalities)) and bool(mods)
    if need_obs and renderer is None:
        raise EvaluationError(f"policy {policy.name!r} needs observations ({mods}) but no renderer was given")
    samples: dict[str, list] = {k: [] for k in ("episode", "step", "x", "y", "yaw", "goal_x", "goal_y", "prev_action", "action",
                                                "ties")}
    obs_store: dict[str, list] = {m: [] for m in record_modalities}
    inputs_store: dict[str, list] = {}
    recording = bool(getattr(policy, "record", False))
    for t in range(max_steps):
        idx = np.flatnonzero(~done)
        if not len(idx):
            break
        obs = observe(renderer, poses[idx], mods) if need_obs else None
        a = np.asarray(policy.act(idx, poses[idx], prev[idx], obs), np.int64)
        if label_expert:
            labels = [_label(experts[i], poses[i]) for i in idx]
            ea = np.array([lab[0] for lab in labels], np.int64)
            for k, i in enumerate(idx):
                samples["ties"].append(labels[k][1])
                samples["episode"].append(int(i))
                samples["step"].append(t)
                samples["x"].append(poses[i, 0])
                samples["y"].append(poses[i, 1])
                samples["yaw"].append(poses[i, 2])
                samples["goal_x"].append(episodes[i].goal_x)
                samples["goal_y"].append(episodes[i].goal_y)
                samples["prev_action"].append(int(prev[i]))
                samples["action"].append(int(ea[k]))
            for m in record_modalities:
                obs_store[m].append(obs[m])
            if recording and policy.last_inputs:
                for m, v in policy.last_inputs.items():
                    inputs_store.setdefault(m, []).append(v)
            if beta > 0:
                use = mix_rng.random(len(idx)) < beta
                a = np.where(use, ea, a)
        for k, i in enumerate(idx):
            ai = int(a[k])
            if ai < 0 or ai >= N_ACTIONS:
                raise EvaluationError(f"policy {policy.name!r} returned action {ai}; expected Habitat ids {dict(enumerate(ACTIONS))}")
            steps[i] += 1
            acts[i].append(ai)
            prev[i] = ai
            if ai == STOP:
                done[i] = True
                stop_called[i] = True
                continue
            x, y, yaw = poses[i]
            nx, ny, nyaw = apply_action(float(x), float(y), float(yaw), ai, space)
            if ai == MOVE_FORWARD:
                if world.motion_valid(float(x), float(y), nx, ny):
                    length[i] += math.hypot(nx - x, ny - y)
                    poses[i] = (nx, ny, nyaw)
                else:
                    coll[i] += 1
            else:
                poses[i] = (nx, ny, nyaw)
            paths[i].append(poses[i].copy())
    records = []
    for i, e in enumerate(episodes):
        x, y, _ = poses[i]
        d_geo = world.geodesic(float(x), float(y), e.goal_x, e.goal_y)
        d_euc = math.hypot(x - e.goal_x, y - e.goal_y)
        succ = bool(stop_called[i] and d_geo <= world.success_distance)
        records.append(
            {
                "episode_id": int(e.episode_id),
                "start_x": e.start_x,
                "start_y": e.start_y,
                "start_yaw": e.start_yaw,
                "goal_x": e.goal_x,
                "goal_y": e.goal_y,
                "geodesic_start": float(e.geodesic),
                "success": succ,
                "spl": float(spl(succ, e.geodesic, length[i])),
                "soft_spl": float(soft_spl(e.geodesic, d_geo, length[i])),
                "path_length": float(length[i]),
                "final_geodesic": float(d_geo),
                "final_euclidean": float(d_euc),
                "collisions": int(coll[i]),
                "steps": int(steps[i]),
                "stop_called": bool(stop_called[i]),
            }
        )
    out_samples = None
    if label_expert:
        out_samples = {k: np.asarray(v) for k, v in samples.items()}
        for m in record_modalities:
            out_samples[m] = np.concatenate(obs_store[m]) if obs_store[m] else None
        for m, v in inputs_store.items():
            out_samples[m] = np.concatenate(v)
    return Rollout(records, [np.array(p) for p in paths], [np.array(a, np.int64) for a in acts], out_samples)


def _label(expert, pose) -> tuple[int, np.ndarray]:
    """(action, tie mask) of an expert at a pose (the mask holds only the action when the
    expert has no notion of ties)."""
    x, y, yaw = (float(v) for v in pose)
    if hasattr(expert, "label"):
        return expert.label(x, y, yaw)
    a = int(expert.act(x, y, yaw))
    m = np.zeros(N_ACTIONS, bool)
    m[a] = True
    return a, m


def episode_flags(world: World, path: np.ndarray, ep: Episode, door_radius: float = 0.5) -> dict:
    """Behaviour segments of an (expert) path: whether it crosses a doorway (passes within
    ``door_radius`` of a door pixel, or changes room: the trajectory stage's rule) and how many
    rooms it visits."""
    import cv2

    plan = world.plan
    r, c = plan.world_to_pixel(path[:, 0], path[:, 1])
    ok = plan.in_bounds(r, c)
    near_door = False
    if plan.doors is not None and plan.doors.any() and ok.any():
        key = id(plan.doors)
        dist = world._door_dist.get(key) if hasattr(world, "_door_dist") else None
        if dist is None:
            dist = cv2.distanceTransform((~plan.doors).astype(np.uint8), cv2.DIST_L2, 5) * plan.resolution
            world._door_dist = {key: dist}
        near_door = bool((dist[r[ok], c[ok]] <= door_radius).any())
    rooms: list[int] = []
    if plan.rooms is not None and ok.any():
        rv = plan.rooms[r[ok], c[ok]]
        rooms = sorted(set(int(v) for v in rv if v > 0))
    sr = int(plan.room_at(ep.start_x, ep.start_y)) if plan.rooms is not None else 0
    gr = int(plan.room_at(ep.goal_x, ep.goal_y)) if plan.rooms is not None else 0
    return {
        "expert_crosses_doorway": bool(near_door or len(rooms) > 1),
        "expert_rooms_visited": len(rooms),
        "start_room": sr,
        "goal_room": gr,
        "same_room": bool(sr == gr and sr > 0),
    }


# ----------------------------------------------------------------------------------------
# The evaluation stage
# ----------------------------------------------------------------------------------------


def summarize(df) -> dict:
    """Mean metrics per policy (and success per behaviour segment)."""
    out = {}
    for pol, g in df.groupby("policy", sort=True):
        s = {
            "episodes": int(len(g)),
            "success": float(g["success"].mean()),
            "spl": float(g["spl"].mean()),
            "soft_spl": float(g["soft_spl"].mean()),
            "final_geodesic": float(g["final_geodesic"].replace(np.inf, np.nan).mean()),
            "final_euclidean": float(g["final_euclidean"].mean()),
            "collisions": float(g["collisions"].mean()),
            "steps": float(g["steps"].mean()),
            "path_length": float(g["path_length"].mean()),
        }
        seg = {}
        for key, label in (("expert_crosses_doorway", "crosses_doorway"), ("same_room", "same_room")):
            if key in g:
                for val in (True, False):
                    sub = g[g[key] == val]
                    name = label if val else f"not_{label}"
                    seg[name] = {"episodes": int(len(sub)), "success": float(sub["success"].mean()) if len(sub) else None}
        s["by_segment"] = seg
        s["by_geodesic"] = by_geodesic(g)
        out[str(pol)] = s
    return out


GEODESIC_BINS = ((1.0, 3.0), (3.0, 6.0), (6.0, 12.0), (12.0, 30.0))  # CMP's hardness bins (metres)


def by_geodesic(g) -> dict:
    """Success, SPL and SoftSPL per start-goal geodesic bin (1-3, 3-6, 6-12, 12-30 m); episodes
    beyond the last bin count in it, those below the first in the first."""
    d = g["geodesic_start"].to_numpy(np.float64)
    out = {}
    for k, (lo, hi) in enumerate(GEODESIC_BINS):
        sel = (d >= (lo if k else -np.inf)) & (d < (hi if k < len(GEODESIC_BINS) - 1 else np.inf))
        sub = g[sel]
        name = f"{lo:g}-{hi:g}"
        out[name] = {"episodes": int(len(sub)),
                     "success": float(sub["success"].mean()) if len(sub) else None,
                     "spl": float(sub["spl"].mean()) if len(sub) else None,
                     "soft_spl": float(sub["soft_spl"].mean()) if len(sub) else None}
    return out


def draw_episodes(world: World, rollout: Rollout, scale: int = 2) -> np.ndarray:
    """Evaluated episodes on the floor plan: successful paths green, failures red, goals marked."""
    import cv2

    from .floorplan import render_preview

    img = render_preview(world.plan, scale=scale)
    for rec, p in zip(rollout.records, rollout.paths):
        col = (30, 170, 40) if rec["success"] else (210, 30, 30)
        r, c = world.plan.world_to_pixel_float(p[:, 0], p[:, 1])
        pts = np.stack([(c + 0.5) * scale, (r + 0.5) * scale], 1).round().astype(np.int32)
        if len(pts) > 1:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, col, 1, cv2.LINE_AA)
        cv2.circle(img, tuple(int(v) for v in pts[0]), 2 * scale, (40, 60, 220), -1)
        gr, gc = world.plan.world_to_pixel_float(rec["goal_x"], rec["goal_y"])
        g = (int(round((float(gc) + 0.5) * scale)), int(round((float(gr) + 0.5) * scale)))
        cv2.drawMarker(img, g, col, cv2.MARKER_CROSS, 4 * scale, 1)
    return img


def evaluate_area(
    world: World,
    policies: Sequence[Policy],
    seed: int,
    renderer=None,
    n_episodes: int = 50,
    max_steps: int = 500,
    min_geodesic: float = 1.0,
    max_geodesic: float = 30.0,
    straight_ratio: float = 1.1,
) -> tuple["pd.DataFrame", dict[str, Rollout]]:  # noqa: F821
    """Every policy on the same episodes of one area (seeded by ``derive_seed(seed, 'eval', area)``)."""
    import pandas as pd

    ep_seed = derive_seed(seed, "eval", world.area)
    episodes = world.sample_episodes(n_episodes, ep_seed, min_geodesic, max_geodesic, straight_ratio)
    rollouts: dict[str, Rollout] = {}
    rows = []
    flags = None
    # The expert first: its paths define the behaviour segments of each episode.
    order = sorted(policies, key=lambda p: p.name != "expert")
    expert_for_flags = ExpertPolicyAdapter()
    ro_expert = None
    import time

    for pol in order:
        t0 = time.perf_counter()
        ro = simulate(world, episodes, pol, derive_seed(seed, "eval", world.area, pol.name), renderer, max_steps)
        rollouts[pol.name] = ro
        log.info("%s %s: success %.3f SPL %.3f over %d episodes (%.1f s)", world.area, pol.name,
                 np.mean([r["success"] for r in ro.records]), np.mean([r["spl"] for r in ro.records]),
                 len(ro.records), time.perf_counter() - t0)
        if pol.name == "expert":
            ro_expert = ro
    if ro_expert is None:
        ro_expert = simulate(world, episodes, expert_for_flags, ep_seed, None, max_steps)
    flags = [episode_flags(world, p, e) for p, e in zip(ro_expert.paths, episodes)]
    for pol in order:
        for rec, fl in zip(rollouts[pol.name].records, flags):
            rows.append({"area": world.area, "policy": pol.name, **rec, **fl})
    return pd.DataFrame(rows), rollouts


def load_world(floorplan_dir, config: dict, area: str = "") -> World:
    """The World of one area from its floor plan and the config's robot / actions / trajectories keys."""
    plan = FloorPlan.load(floorplan_dir)
    robot = config.get("robot") or {}
    acts = config.get("actions") or {}
    traj = config.get("trajectories") or {}
    space = ActionSpace(float(acts.get("forward_step", 0.25)), float(acts.get("turn_angle_deg", 10.0)))
    opts = {"lookahead": float(traj["lookahead_m"])} if "lookahead_m" in traj else {}
    return World(plan, float(robot.get("radius", 0.18)), space, float(acts.get("success_distance", 0.2)), area=area,
                 margin=float(traj.get("margin", 0.05)), expert_options=opts, trajectories=dict(traj))


def make_renderer(mesh_ply, mesh_labels, plan: FloorPlan, dataset_cfg: dict, robot_cfg: dict, nthreads: int = 0):
    """The mesh renderer of :mod:`indoornav.rendering` for one area and dataset."""
    from .mesh import load_mesh
    from .rendering import CameraSpec, Renderer

    cam = CameraSpec(
        int(dataset_cfg.get("width", 64)),
        int(dataset_cfg.get("height", 64)),
        float(dataset_cfg.get("fov_deg", 90.0)),
        float(robot_cfg.get("camera_height", 0.8)),
    )
    mesh = load_mesh(mesh_ply, mesh_labels)
    return Renderer(mesh, cam, nthreads=nthreads, floor_z=plan.meta.get("floor_z"))


def network_policies(checkpoints: dict, ecfg: dict, config: dict, dataset_cfg: dict, device: str = "auto") -> list[Policy]:
    """The closed-loop policies of trained recurrent checkpoints (:mod:`indoornav.nav`) with STOP
    by the goal sensor, and ``<name>_learned_stop`` with the network's own STOP when
    ``evaluation.compare_learned_stop``."""
    from .learning import CheckpointError, load_checkpoint
    from .nav.mapping import camera_from_dataset
    from .nav.policies import RecurrentNetPolicy

    robot = config.get("robot") or {}
    traj = config.get("trajectories") or {}
    margin = float(traj.get("margin", 0.05))
    look = float(traj.get("lookahead_m", 0.6))
    camera = camera_from_dataset(dataset_cfg, robot)
    ca = bool(ecfg["collision_aware"])
    pols: list[Policy] = []
    for name, path in checkpoints.items():
        ck = load_checkpoint(path)
        if "inputs" not in (ck.get("model_config") or {}):
            raise CheckpointError(f"{path}: a frame-level policy of an earlier indoornav; delete it and rerun the train rule")
        pols.append(RecurrentNetPolicy(ck, name, device, "goal_sensor", ca, camera, robot, margin, look))
        if ecfg.get("compare_learned_stop"):
            pols.append(RecurrentNetPolicy(ck, f"{name}_learned_stop", device, "learned", ca, camera, robot, margin, look))
        if ecfg.get("compare_plain") and ca:
            pols.append(RecurrentNetPolicy(ck, f"{name}_plain", device, "goal_sensor", False, camera, robot, margin, look))
    return pols


def evaluate_stage(
    checkpoints: dict[str, str | os.PathLike],
    areas: dict[str, dict[str, str]],
    out_dir: str | os.PathLike,
    config: dict,
    dataset: str,
    renderer_factory: Callable | None = None,
    train_areas: dict[str, dict[str, str]] | None = None,
) -> dict:
    """The ``evaluate`` rule.

    ``checkpoints``: {policy name: checkpoint.pt}; ``areas``: the unseen test areas and
    ``train_areas`` the training floors evaluated beside them (fitting vs generalising), each
    {area: {"floorplan": dir, "mesh": mesh.ply, "labels": mesh_labels.parquet}}. Writes
    ``{area}.parquet`` (one row per episode per policy), ``{area}.png`` and ``summary.json``
    (per area, per split test / train, per geodesic bin) into ``out_dir``.
    """
    import pandas as pd

    from .nav.mapping import camera_from_dataset
    from .nav.policies import MappingAgent
    from .planning import seed_ompl

    ecfg = evaluation_config(config.get("evaluation"), trajectories=config.get("trajectories"))
    seed = int(config.get("seed", 0))
    seed_ompl(derive_seed(seed, "evaluate", dataset))
    dcfg = (config.get("datasets") or {}).get(dataset)
    if dcfg is None:
        raise EvaluationError(f"datasets.{dataset}: missing from the config (needed for the camera of the online renders)")
    robot = config.get("robot") or {}
    traj = config.get("trajectories") or {}
    lcfg = config.get("learning") or {}
    device = str(lcfg.get("device", "auto"))
    if int(lcfg.get("num_threads") or 0) > 0:
        import torch

        torch.set_num_threads(int(lcfg["num_threads"]))
    out_dir = Path(out_dir)
    nets = network_policies(checkpoints, ecfg, config, dcfg, device)
    camera = camera_from_dataset(dcfg, robot)
    frames = {"test": [], "train": []}
    summary: dict[str, Any] = {"dataset": dataset, "seed": seed, "areas": {}, "versions": versions(), "config": ecfg}
    splits = [("test", a, f) for a, f in sorted(areas.items())] + [("train", a, f) for a, f in sorted((train_areas or {}).items())]
    for split, area, files in splits:
        world = load_world(files["floorplan"], config, area)
        if renderer_factory is not None:
            renderer = renderer_factory(world.plan, dcfg, robot, files)
        else:
            renderer = make_renderer(files["mesh"], files["labels"], world.plan, dcfg, robot, int(ecfg["nthreads"]))
        pols: list[Policy] = []
        for b in ecfg["baselines"]:
            if b == "mapping_agent":
                pols.append(MappingAgent(camera, robot, float(traj.get("margin", 0.05)), float(traj.get("lookahead_m", 0.6))))
            else:
                pols.append(BASELINES[b]())
        pols += nets
        df, rollouts = evaluate_area(
            world, pols, seed, renderer, ecfg["episodes_per_area"], ecfg["max_steps"],
            ecfg["min_geodesic_m"], ecfg["max_geodesic_m"], ecfg["straight_ratio"],
        )
        df.insert(1, "split", split)
        write_parquet_atomic(df, out_dir / f"{area}.parquet", metadata={"seed": seed, "area": area, "split": split,
                                                                        "versions": versions()})
        main = nets[-1].name if nets else pols[0].name
        best = max((p.name for p in nets), key=lambda n: (df[df.policy == n]["success"].mean(), n), default=main)
        write_png_atomic(out_dir / f"{area}.png", draw_episodes(world, rollouts[best], int(ecfg["figure_scale"])))
        summary["areas"][area] = summarize(df)
        summary.setdefault("splits", {})[area] = split
        summary.setdefault("figures", {})[area] = best
        frames[split].append(df)
    for split, dfs in frames.items():
        if dfs:
            summary[split] = summarize(pd.concat(dfs, ignore_index=True))
    summary["all"] = summary["test"]
    write_json_atomic(out_dir / "summary.json", summary)
    return summary


# ----------------------------------------------------------------------------------------
# A floor-plan ray caster (tests, and buildings with a 2D map only)
# ----------------------------------------------------------------------------------------


class PlanRaycastRenderer:
    """Depth (and grey RGB) views of a floor plan extruded to walls of ``wall_height``.

    Same camera convention as :class:`indoornav.rendering.Renderer` (pinhole, z-depth in metres,
    0 = no hit): busy cells are walls from the floor to the ceiling, the floor is z = 0 and the
    camera sits ``camera.height_m`` above it.
    """

    def __init__(self, plan: FloorPlan, camera, wall_height: float = 2.6, max_range: float = 12.0):
        self.plan = plan
        self.camera = camera
        self.wall_height = float(wall_height)
        self.max_range = float(max_range)
        W, H = camera.width, camera.height
        self._a = (np.arange(W) - camera.cx) / camera.fx  # right
        self._b = (np.arange(H) - camera.cy) / camera.fy  # down
        step = 0.5 * plan.resolution
        self._t = np.arange(step, self.max_range, step)

    def render(self, poses, modalities=("depth",)):
        poses = np.asarray(poses, np.float64).reshape(-1, 3)
        n = len(poses)
        ang = poses[:, 2:3] - np.arctan(self._a)[None, :]  # (n, W): right of the axis = clockwise
        ca, sa = np.cos(ang), np.sin(ang)
        xs = poses[:, 0, None, None] + ca[:, :, None] * self._t[None, None, :]
        ys = poses[:, 1, None, None] + sa[:, :, None] * self._t[None, None, :]
        r, c = self.plan.world_to_pixel(xs, ys)
        inb = self.plan.in_bounds(r, c)
        busy = np.ones(r.shape, bool)
        busy[inb] = ~self.plan.free[r[inb], c[inb]]
        first = np.where(busy.any(axis=2), busy.argmax(axis=2), -1)
        t_wall = np.where(first >= 0, self._t[np.maximum(first, 0)], np.inf)  # (n, W) horizontal range
        z_wall = t_wall / np.sqrt(1.0 + self._a[None, :] ** 2)
        h = float(self.camera.height_m)
        b = self._b[None, :, None]
        with np.errstate(divide="ignore"):
            z_floor = np.where(b > 0, h / np.where(b > 0, b, 1.0), np.inf)
            z_ceil = np.where(b < 0, (self.wall_height - h) / np.where(b < 0, -b, 1.0), np.inf)
        z = np.minimum(np.minimum(z_wall[:, None, :], z_floor), z_ceil)  # (n, H, W)
        z = np.where(np.isfinite(z), z, 0.0).astype(np.float32)
        out = {}
        if "depth" in modalities:
            out["depth"] = z
        if "rgb" in modalities:
            g = np.clip(255.0 - 20.0 * z, 30, 255).astype(np.uint8)
            out["rgb"] = np.repeat(g[..., None], 3, axis=3)
        return out


def two_room_plan(resolution: float = 0.05, width: float = 8.0, height: float = 6.0, door: tuple[float, float] = (2.4, 3.6)) -> FloorPlan:
    """A hand-built map for tests and demos: two rooms (office_1 west, office_2 east) split by a
    0.2 m wall at x = width / 2 with a doorway at y in ``door``; 0.2 m outer walls."""
    W, H = int(round(width / resolution)), int(round(height / resolution))
    plan = FloorPlan(free=np.ones((H, W), bool), resolution=resolution, origin=(0.0, 0.0))
    xs, ys = plan.pixel_to_world(*np.mgrid[0:H, 0:W])
    outer = (xs < 0.2) | (xs > width - 0.2) | (ys < 0.2) | (ys > height - 0.2)
    in_wall = np.abs(xs - width / 2) < 0.1
    opening = (ys > door[0]) & (ys < door[1])
    plan.free = ~outer & ~(in_wall & ~opening)
    plan.doors = in_wall & opening & ~outer
    plan.rooms = np.where(plan.free, np.where(xs < width / 2, 1, 2), 0).astype(np.uint16)
    plan.room_names = {1: "office_1", 2: "office_2"}
    plan.meta = {"floor_z": 0.0}
    return plan


def area_inputs(areas) -> dict[str, dict[str, str]]:
    """The files the simulator reads per area (floor plan folder, mesh), by the workflow's layout."""
    return {
        a: {
            "floorplan": f"results/floorplans/{a}",
            "mesh": f"results/scenes/{a}/mesh.ply",
            "labels": f"results/scenes/{a}/mesh_labels.parquet",
        }
        for a in areas
    }


def single_thread_default(cfg: dict) -> dict:
    """``cfg`` with ``learning.num_threads`` 1 unless set: one torch thread measured 3x faster
    than two on the 2-core machine (bench/train.py)."""
    cfg = dict(cfg)
    learning = dict(cfg.get("learning") or {})
    learning["num_threads"] = learning.get("num_threads") or 1
    cfg["learning"] = learning
    return cfg
