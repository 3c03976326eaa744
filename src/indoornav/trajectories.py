"""Expert trajectories: batch mode per shard, single-path mode, the expert rollout and policy.

One shard (``shard_007``) of one area draws its start/goal pairs with
``derive_seed(seed, area, shard)``, plans each with OMPL (see :mod:`indoornav.planning`),
rolls the expert out with Habitat's discrete actions and writes, atomically:

* ``{shard}.parquet`` -- one row per expert step of the successful paths: path_id, step, x,
  y, yaw, row, col, action (taken at this pose; the last step is STOP), room, room_name,
  behavior, goal_x, goal_y;
* ``{shard}.paths.parquet`` -- one row per pair, failures included with their status (ok /
  too_long / iteration_limit / timeout / unreachable / invalid_start / invalid_goal /
  unknown_start / unknown_goal / rollout_failed, see :func:`plan_and_roll`) and a message
  saying why for every pair that is not ok;
* ``{shard}.dense.parquet`` -- the continuous planned path: path_id, idx, x, y, yaw, s;
* ``{shard}.timings.parquet`` -- path_id, plan_time_s: wall clock, the one file of this stage
  that is *not* deterministic (never hash it).

The first three are byte-identical for the same config and seed (timeouts aside: a query
that hits ``time_limit_s`` depends on the machine; ``max_iterations`` is the deterministic
limit and binds first with the defaults).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .actions import BEHAVIORS, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, ActionSpace, apply_action, wrap_angle
from .classes import room_type
from .floorplan import FloorPlan
from .artifacts import derive_seed, sha256_file, versions, write_parquet_atomic
from .planning import (
    ClearanceMap,
    Episode,
    PathPlanner,
    PlannerParams,
    PlanningError,
    densify,
    path_length,
    sample_pairs,
    seed_ompl,
    shortest_route,
)

log = logging.getLogger(__name__)

SHARD_PREFIX = "shard_"


# ----------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------


@dataclass
class TrajectoryParams:
    """Config keys under ``trajectories`` (besides the planner's, see PlannerParams)."""

    paths_per_area: int = 40  # start/goal pairs per area, split over the shards
    n_shards: int = 2  # Snakemake jobs (shards) per area
    margin: float = 0.05  # metres added to the robot radius when inflating obstacles
    min_geodesic_m: float = 2.0  # episode geodesic distance range
    max_geodesic_m: float = 30.0
    straight_ratio: float = 1.1  # geodesic/euclidean below this: mostly rejected (Habitat)
    replan_ratio: float = 1.3  # replan when planned length / geodesic exceeds this
    max_attempts: int = 3  # planner runs per pair (shortest kept)
    lookahead_m: float = 0.6  # carrot distance of the path follower
    door_radius_m: float = 0.5  # cross_doorway within this of a door pixel or a room change
    turn_in_place_min_steps: int = 4  # a run of this many turns is labelled turn_in_place
    dense_spacing_m: float = 0.05  # spacing of the dense continuous path
    preview_paths: int = 6  # paths drawn on preview.png
    planner: PlannerParams = field(default_factory=PlannerParams)

    @staticmethod
    def from_config(traj: dict[str, Any] | None) -> "TrajectoryParams":
        traj = dict(traj or {})
        known = set(TrajectoryParams.__dataclass_fields__) - {"planner"} | set(PlannerParams.__dataclass_fields__)
        unknown = sorted(set(traj) - known)
        if unknown:
            raise PlanningError(f"trajectories: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(sorted(known))}")
        p = TrajectoryParams(planner=PlannerParams.from_config(traj))
        for k in ("paths_per_area", "n_shards", "margin", "min_geodesic_m", "max_geodesic_m", "straight_ratio",
                  "replan_ratio", "max_attempts", "lookahead_m", "door_radius_m", "turn_in_place_min_steps",
                  "dense_spacing_m", "preview_paths"):
            if k in traj:
                try:
                    setattr(p, k, type(getattr(p, k))(traj[k]))
                except (TypeError, ValueError):
                    raise PlanningError(f"trajectories.{k} = {traj[k]!r}: expected a {type(getattr(p, k)).__name__}")
        p.validate()
        return p

    def validate(self) -> None:
        if self.paths_per_area < 0 or self.n_shards < 1:
            raise PlanningError("trajectories.paths_per_area must be >= 0 and trajectories.n_shards >= 1")
        if self.max_attempts < 1:
            raise PlanningError(f"trajectories.max_attempts = {self.max_attempts}: must be >= 1")
        for k in ("lookahead_m", "dense_spacing_m", "door_radius_m"):
            if not getattr(self, k) > 0:
                raise PlanningError(f"trajectories.{k} = {getattr(self, k)}: must be > 0")
        if not self.min_geodesic_m < self.max_geodesic_m:
            raise PlanningError("trajectories.min_geodesic_m must be below trajectories.max_geodesic_m")

    def as_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "planner"}
        d["planner"] = self.planner.as_dict()
        return d


def shard_index(shard: str) -> int:
    if not shard.startswith(SHARD_PREFIX) or not shard[len(SHARD_PREFIX):].isdigit():
        raise PlanningError(f"shard name {shard!r}: expected 'shard_<number>', e.g. 'shard_000'")
    return int(shard[len(SHARD_PREFIX):])


def shard_names(n: int) -> list[str]:
    return [f"{SHARD_PREFIX}{i:03d}" for i in range(n)]


def shard_path_ids(shard: str, params: TrajectoryParams) -> range:
    """The area-wide path ids of one shard (paths_per_area split evenly over the shards)."""
    k = shard_index(shard)
    if k >= params.n_shards:
        raise PlanningError(f"{shard}: index {k} >= trajectories.n_shards = {params.n_shards}")
    per = math.ceil(params.paths_per_area / params.n_shards) if params.paths_per_area else 0
    return range(min(k * per, params.paths_per_area), min((k + 1) * per, params.paths_per_area))


# ----------------------------------------------------------------------------------------
# Expert rollout along a planned path
# ----------------------------------------------------------------------------------------


@dataclass
class Rollout:
    poses: np.ndarray  # (N, 3) x, y, yaw at which each action is taken
    actions: np.ndarray  # (N,) int8, last is STOP when status == ok
    status: str  # ok / rollout_failed

    @property
    def length_m(self) -> float:
        return path_length(self.poses[:, :2])


def rollout_path(cmap: ClearanceMap, path: np.ndarray, start_yaw: float, space: ActionSpace,
                 success_distance: float = 0.2, lookahead: float = 0.6, max_steps: int | None = None) -> Rollout:
    """Roll the one expert (:class:`indoornav.nav.expert.PathExpert`) out along ``path`` (N, 2)
    from its first point.

    The expert turns in place toward the first leg, then takes FORWARD or one turn per step
    toward a carrot ``lookahead`` ahead on the plan (seen with spare clearance), choosing
    among the headings reachable by whole turns the one nearest the carrot whose FORWARD is
    valid (every pose is valid, no left-right dithering). STOP within ``success_distance`` of
    the goal (the path's last point). DAgger's labels and the evaluation's expert are the same
    controller, so relabelling these poses gives these actions.
    """
    from .nav.expert import PathExpert

    path = np.asarray(path, np.float64).reshape(-1, 2)
    goal = path[-1]
    expert = PathExpert(cmap, goal, space, success_distance, lookahead, path=path)
    if max_steps is None:
        max_steps = int(4 * expert.total / space.forward_step + 4 * math.ceil(2 * math.pi / space.turn_angle)) + 50
    x, y, yaw = float(path[0, 0]), float(path[0, 1]), float(wrap_angle(start_yaw))
    poses, actions = [], []
    status = "rollout_failed"
    for _ in range(max_steps):
        poses.append((x, y, yaw))
        action = expert.act(x, y, yaw)
        actions.append(action)
        if action == STOP:
            status = "ok"
            break
        nx, ny, nyaw = apply_action(x, y, yaw, action, space)
        if action == MOVE_FORWARD and not cmap.motion_valid((x, y), (nx, ny)):
            break  # cannot happen: the expert only steps forward where the motion is valid
        x, y, yaw = nx, ny, nyaw
    return Rollout(np.asarray(poses, np.float64).reshape(-1, 3), np.asarray(actions, np.int8), status)


def dense_path_table(path: np.ndarray, spacing: float) -> dict[str, np.ndarray]:
    """The continuous path with points every <= ``spacing`` metres (all planned vertices
    kept, so it is exactly the validated polyline), its tangent yaw and arc length."""
    p = densify(path, spacing)
    d = np.diff(p, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
    yaw = np.concatenate([yaw, yaw[-1:]]) if len(yaw) else np.zeros(len(p))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))]) if len(d) else np.zeros(len(p))
    return {"x": p[:, 0], "y": p[:, 1], "yaw": yaw, "s": s}


# ----------------------------------------------------------------------------------------
# Rooms and behaviours
# ----------------------------------------------------------------------------------------


class RoomLookup:
    """Room id / name / type at world points of one floor plan."""

    def __init__(self, plan: FloorPlan):
        self.plan = plan
        self.names = {int(k): str(v) for k, v in plan.room_names.items()}

    def room_ids(self, x, y) -> np.ndarray:
        if self.plan.rooms is None:
            return np.zeros(np.shape(x), np.int64)
        return np.asarray(self.plan.room_at(x, y), np.int64)

    def name(self, rid: int) -> str:
        if rid == 0:
            return ""
        return self.names.get(int(rid), f"room_{int(rid)}")

    def type(self, rid: int) -> str:
        n = self.name(rid)
        return room_type(n) if n else ""


def label_behaviors(rooms: RoomLookup, poses: np.ndarray, actions: np.ndarray, room_ids: np.ndarray,
                    door_radius: float = 0.5, turn_run: int = 4) -> list[str]:
    """One behaviour per step (see indoornav.actions.BEHAVIORS), by priority:

    stop (the STOP step) > turn_in_place (the turns before the first FORWARD, and any run of
    >= ``turn_run`` consecutive turns) > cross_doorway (within ``door_radius`` of a point where
    the path passes from one room to another) > follow_hallway (room type hallway) >
    traverse_room.

    Passing from room to room is what crossing a doorway means: closeness to door pixels alone
    is not (a door leaf swung open reaches 1 m into the room, and a path along a hallway passes
    doors it does not take). Steps outside every room (room 0: in the doorway itself, in the
    wall's thickness) take the room before them, so the passage is where the room id changes
    between two rooms. From one hallway into the next (S3DIS splits long corridors into
    hallway_1, hallway_2, ... joined by open ends) is following the hallway, not a doorway.
    """
    rid = _carry_rooms(np.asarray(room_ids, np.int64))
    hallway = np.array([rooms.type(int(r)) == "hallway" for r in rid], bool)
    return compose_behaviors(actions, _near_changes(poses, rid, door_radius, hallway), hallway, turn_run)


def _carry_rooms(rid: np.ndarray) -> np.ndarray:
    """Room ids with 0 (no room) replaced by the last room before (or the first after)."""
    rid = rid.copy()
    known = np.flatnonzero(rid > 0)
    if not len(known):
        return rid
    idx = np.maximum.accumulate(np.where(rid > 0, np.arange(len(rid)), -1))
    rid = np.where(idx >= 0, rid[np.maximum(idx, 0)], rid[known[0]])
    return rid


def _near_changes(poses: np.ndarray, rid: np.ndarray, radius: float, hallway: np.ndarray) -> np.ndarray:
    """Steps within ``radius`` of the midpoint of a step where the room changes (not from one
    hallway into another)."""
    n = len(rid)
    near = np.zeros(n, bool)
    change = np.nonzero((rid[1:] != rid[:-1]) & ~(hallway[1:] & hallway[:-1]))[0]
    if change.size:
        mid = 0.5 * (poses[change, :2] + poses[change + 1, :2])
        d = np.hypot(poses[:, 0][:, None] - mid[None, :, 0], poses[:, 1][:, None] - mid[None, :, 1]).min(axis=1)
        near = d <= radius
    return near


def compose_behaviors(actions: np.ndarray, near_door: np.ndarray, hallway: np.ndarray, turn_run: int = 4) -> list[str]:
    """The priority rule of :func:`label_behaviors` on per-step masks."""
    n = len(actions)
    out = ["traverse_room"] * n
    if n == 0:
        return out
    for i in np.nonzero(hallway)[0]:
        out[i] = "follow_hallway"
    for i in np.nonzero(near_door)[0]:
        out[i] = "cross_doorway"
    turning = np.isin(actions, (TURN_LEFT, TURN_RIGHT))
    i = 0
    first_fwd = True
    while i < n:
        if turning[i]:
            j = i
            while j < n and turning[j]:
                j += 1
            if first_fwd or (j - i) >= turn_run:
                for k in range(i, j):
                    out[k] = "turn_in_place"
            i = j
        else:
            if actions[i] == MOVE_FORWARD:
                first_fwd = False
            i += 1
    if actions[-1] == STOP:
        out[-1] = "stop"
    assert all(b in BEHAVIORS for b in out)
    return out


def ground_truth_behaviors(area, poses: np.ndarray, actions: np.ndarray, door_radius: float = 0.5,
                           turn_run: int = 4) -> list[str]:
    """The behaviours of a path by the synthetic generator's own geometry (the label check):
    the room of a step is the true room rectangle holding it (none in the walls' thickness:
    the room before is kept), cross_doorway within ``door_radius`` of where the path crosses
    the line of a true door within its width, follow_hallway in a true hallway."""
    x, y = poses[:, 0], poses[:, 1]
    rid = np.zeros(len(x), np.int64)
    types = {0: ""}
    for k, ((x0, y0, x1, y1), name) in enumerate(area.floor_rects, start=1):
        m = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (rid == 0)
        rid[m] = k
        types[k] = room_type(name)
    rid = _carry_rooms(rid)
    hallway = np.array([types[int(r)] == "hallway" for r in rid], bool)
    cross = []
    for d in area.doors:
        cx, cy = d.center
        hw = 0.5 * d.width
        # the wall line of the door: y = cy for axis "x", x = cx for axis "y"
        a, b = (y - cy, x - cx) if d.axis == "x" else (x - cx, y - cy)
        side = np.where(a >= 0, 1, -1)  # a pose on the line counts on the far side
        for i in np.nonzero(side[1:] * side[:-1] < 0)[0]:
            t = a[i] / (a[i] - a[i + 1])
            along = b[i] + t * (b[i + 1] - b[i])
            if abs(along) <= hw:
                cross.append((x[i] + t * (x[i + 1] - x[i]), y[i] + t * (y[i + 1] - y[i])))
    near = np.zeros(len(x), bool)
    if cross:
        c = np.asarray(cross)
        near = np.hypot(x[:, None] - c[None, :, 0], y[:, None] - c[None, :, 1]).min(axis=1) <= door_radius
    return compose_behaviors(actions, near, hallway, turn_run)


# ----------------------------------------------------------------------------------------
# One path end to end
# ----------------------------------------------------------------------------------------


@dataclass
class PathRecord:
    path_id: int
    episode: Episode
    status: str
    plan_time_s: float
    path: np.ndarray  # planned continuous path (N, 2), empty if none
    rollout: Rollout | None
    message: str = ""


def plan_attempts(planner: PathPlanner, start, goal, geodesic: float, replan_ratio: float, max_attempts: int,
                  route=None):
    """The planning policy of the batch mode, and of the expert replanning from any state: up to
    ``max_attempts`` runs (``iteration_limit`` and ``timeout`` retried, other failures final), the
    shortest kept, stopping once length / geodesic <= ``replan_ratio``.
    Returns (best PlanResult or None, last failure or None, planning seconds, attempts)."""
    best = fail = None
    total_time = 0.0
    attempts = 0
    for _ in range(max_attempts):
        attempts += 1
        res = planner.plan(start, goal, route=route)
        total_time += res.plan_time_s
        if res.status != "ok":
            fail = res
            if res.status not in ("timeout", "iteration_limit"):
                break
            continue
        if best is None or path_length(res.path) < path_length(best.path):
            best = res
        if not (np.isfinite(geodesic) and geodesic > 0) or path_length(best.path) / geodesic <= replan_ratio:
            break
    return best, fail, total_time, attempts


def plan_and_roll(planner: PathPlanner, episode: Episode, path_id: int, params: TrajectoryParams,
                  space: ActionSpace, success_distance: float) -> PathRecord:
    """Plan (up to max_attempts, shortest kept, replanning while length/geodesic > replan_ratio)
    and roll the expert out. Failures come back with their status and a message saying why,
    never raise:

    * a planner failure keeps the planner's status (``iteration_limit``: stopped by the
      deterministic ``max_iterations``; ``timeout``: by the wall-clock ``time_limit_s``; both
      retried; ``unreachable``, ``invalid_start`` / ``invalid_goal``, ``unknown_start`` /
      ``unknown_goal``: not retried);
    * ``too_long``: the shortest path of all attempts is still longer than ``replan_ratio`` x
      the geodesic (the message gives the ratio); it is rolled out but is no demonstration;
    * ``rollout_failed``: the expert did not reach the goal along the path.
    """
    geo = episode.geodesic_m
    best, fail, total_time, attempts = plan_attempts(planner, episode.start, episode.goal, geo, params.replan_ratio,
                                                     params.max_attempts, getattr(episode, "route", None))
    if best is None:
        assert fail is not None
        msg = fail.message if attempts == 1 else f"{fail.message} (all {attempts} attempts failed)"
        return PathRecord(path_id, episode, fail.status, total_time, np.zeros((0, 2)), None, msg)
    ro = rollout_path(planner.cmap, best.path, episode.start_yaw, space, success_distance, params.lookahead_m)
    length = path_length(best.path)
    status, message = "ok", ""
    if ro.status != "ok":
        status = ro.status
        end = ro.poses[-1, :2] if len(ro.poses) else best.path[0]
        message = (f"the expert did not reach the goal along the planned path: {len(ro.actions)} actions, "
                   f"stopped {math.hypot(end[0] - episode.goal[0], end[1] - episode.goal[1]):.2f} m from the goal")
    elif np.isfinite(geo) and geo > 0 and length / geo > params.replan_ratio:
        status = "too_long"
        message = (f"planned length {length:.2f} m = {length / geo:.3f} x the geodesic {geo:.2f} m, above "
                   f"trajectories.replan_ratio = {params.replan_ratio} after {attempts} attempt(s)")
    return PathRecord(path_id, episode, status, total_time, best.path, ro, message)


STEP_COLUMNS = ("path_id", "step", "x", "y", "yaw", "row", "col", "action", "room", "room_name", "behavior",
                "goal_x", "goal_y")
PATH_COLUMNS = ("path_id", "start_x", "start_y", "start_yaw", "goal_x", "goal_y", "geodesic_m", "euclidean_m",
                "length_m", "rollout_length_m", "n_steps", "status", "rooms", "median_clearance_m",
                "min_clearance_m", "message")


def records_to_tables(records: list[PathRecord], cmap: ClearanceMap, params: TrajectoryParams):
    """Steps, paths and dense tables (pyarrow) of a list of PathRecords; deterministic."""
    import pyarrow as pa

    plan = cmap.plan
    rooms = RoomLookup(plan)
    steps: dict[str, list] = {c: [] for c in STEP_COLUMNS}
    paths: dict[str, list] = {c: [] for c in PATH_COLUMNS}
    dense: dict[str, list] = {c: [] for c in ("path_id", "idx", "x", "y", "yaw", "s")}
    for rec in records:
        ep = rec.episode
        ro = rec.rollout
        visited: list[str] = []
        med = mn = float("nan")
        n_steps = 0
        ro_len = float("nan")
        if ro is not None and len(ro.actions):
            n_steps = len(ro.actions)
            ro_len = ro.length_m
        if ro is not None and len(ro.actions) and rec.status == "ok":
            # only successful demonstrations go into the steps table (failures: paths table)
            p = ro.poses
            rid = rooms.room_ids(p[:, 0], p[:, 1])
            beh = label_behaviors(rooms, p, ro.actions, rid, params.door_radius_m, params.turn_in_place_min_steps)
            row, col = plan.world_to_pixel(p[:, 0], p[:, 1])
            n = len(p)
            steps["path_id"].append(np.full(n, rec.path_id, np.int32))
            steps["step"].append(np.arange(n, dtype=np.int32))
            steps["x"].append(p[:, 0])
            steps["y"].append(p[:, 1])
            steps["yaw"].append(p[:, 2])
            steps["row"].append(row.astype(np.int32))
            steps["col"].append(col.astype(np.int32))
            steps["action"].append(ro.actions.astype(np.int8))
            steps["room"].append(rid.astype(np.int32))
            steps["room_name"].append(np.array([rooms.name(int(r)) for r in rid], dtype=object))
            steps["behavior"].append(np.array(beh, dtype=object))
            steps["goal_x"].append(np.full(n, ep.goal[0]))
            steps["goal_y"].append(np.full(n, ep.goal[1]))
            for r in rid:
                nm = rooms.name(int(r))
                if nm and (not visited or visited[-1] != nm):
                    visited.append(nm)
        if len(rec.path):
            dp = dense_path_table(rec.path, params.dense_spacing_m)
            m = len(dp["x"])
            dense["path_id"].append(np.full(m, rec.path_id, np.int32))
            dense["idx"].append(np.arange(m, dtype=np.int32))
            for c in ("x", "y", "yaw", "s"):
                dense[c].append(dp[c])
            # exact continuous clearance, sampled every half check step (res / 4 up to 5 cm cells)
            fine = densify(rec.path, 0.5 * cmap.check_step)
            clr = cmap.clearance_exact(fine[:, 0], fine[:, 1])
            med, mn = float(np.median(clr)), float(clr.min())
        paths["path_id"].append(rec.path_id)
        paths["start_x"].append(ep.start[0])
        paths["start_y"].append(ep.start[1])
        paths["start_yaw"].append(ep.start_yaw)
        paths["goal_x"].append(ep.goal[0])
        paths["goal_y"].append(ep.goal[1])
        paths["geodesic_m"].append(ep.geodesic_m)
        paths["euclidean_m"].append(ep.euclidean_m)
        paths["length_m"].append(path_length(rec.path) if len(rec.path) else float("nan"))
        paths["rollout_length_m"].append(ro_len)
        paths["n_steps"].append(n_steps)
        paths["status"].append(rec.status)
        paths["rooms"].append(visited)
        paths["median_clearance_m"].append(med)
        paths["min_clearance_m"].append(mn)
        paths["message"].append(rec.message)

    def cat(chunks, dtype):
        return np.concatenate(chunks) if chunks else np.zeros(0, dtype)

    step_types = {"path_id": pa.int32(), "step": pa.int32(), "x": pa.float64(), "y": pa.float64(),
                  "yaw": pa.float64(), "row": pa.int32(), "col": pa.int32(), "action": pa.int8(),
                  "room": pa.int32(), "room_name": pa.string(), "behavior": pa.string(),
                  "goal_x": pa.float64(), "goal_y": pa.float64()}
    t_steps = pa.table({c: pa.array(cat(steps[c], object if t == pa.string() else None)
                                    if steps[c] else [], type=t) for c, t in step_types.items()})
    path_types = {"path_id": pa.int32(), "start_x": pa.float64(), "start_y": pa.float64(),
                  "start_yaw": pa.float64(), "goal_x": pa.float64(), "goal_y": pa.float64(),
                  "geodesic_m": pa.float64(), "euclidean_m": pa.float64(), "length_m": pa.float64(),
                  "rollout_length_m": pa.float64(), "n_steps": pa.int32(), "status": pa.string(),
                  "rooms": pa.list_(pa.string()), "median_clearance_m": pa.float64(),
                  "min_clearance_m": pa.float64(), "message": pa.string()}
    t_paths = pa.table({c: pa.array(paths[c], type=t) for c, t in path_types.items()})
    dense_types = {"path_id": pa.int32(), "idx": pa.int32(), "x": pa.float64(), "y": pa.float64(),
                   "yaw": pa.float64(), "s": pa.float64()}
    t_dense = pa.table({c: pa.array(cat(dense[c], None) if dense[c] else [], type=t) for c, t in dense_types.items()})
    return t_steps, t_paths, t_dense


# ----------------------------------------------------------------------------------------
# Batch mode: one shard
# ----------------------------------------------------------------------------------------


def _robot(robot: dict[str, Any] | None) -> float:
    robot = dict(robot or {})
    r = robot.get("radius", 0.18)
    if not (isinstance(r, (int, float)) and r > 0):
        raise PlanningError(f"robot.radius = {r!r}: must be a positive number of metres")
    return float(r)


def _actions(actions: dict[str, Any] | None) -> tuple[ActionSpace, float]:
    a = dict(actions or {})
    space = ActionSpace(float(a.get("forward_step", 0.25)), float(a.get("turn_angle_deg", 10.0)))
    sd = float(a.get("success_distance", 0.2))
    if not (space.forward_step > 0 and space.turn_angle_deg > 0 and sd > 0):
        raise PlanningError("actions.forward_step, actions.turn_angle_deg and actions.success_distance must be > 0")
    return space, sd


def floorplan_hash(plan_dir: str | os.PathLike) -> str:
    return sha256_file(Path(plan_dir) / "floorplan.png")


def generate_shard(plan_dir: str | os.PathLike, out_steps: str | os.PathLike, area: str, shard: str, seed: int,
                   trajectories: dict[str, Any] | None = None, robot: dict[str, Any] | None = None,
                   actions: dict[str, Any] | None = None) -> dict[str, Any]:
    """Batch mode for one shard: sample pairs, plan, roll out, write the four shard files.

    ``out_steps`` is ``.../{shard}.parquet``; the others go beside it
    (``{shard}.paths.parquet``, ``{shard}.dense.parquet``, ``{shard}.timings.parquet``).
    Returns a small summary (counts per status, timings) for the log.
    """
    import time

    import pyarrow as pa

    t0 = time.perf_counter()
    params = TrajectoryParams.from_config(trajectories)
    radius = _robot(robot)
    space, success = _actions(actions)
    ids = shard_path_ids(shard, params)
    shard_seed = derive_seed(seed, area, shard)
    seed_ompl(derive_seed(seed, area, shard, "ompl"))
    plan = FloorPlan.load(plan_dir)
    cmap = ClearanceMap.from_floorplan(plan, radius, params.margin)
    rng = np.random.default_rng(shard_seed)
    episodes = sample_pairs(cmap, rng, len(ids), params.min_geodesic_m, params.max_geodesic_m,
                            params.straight_ratio) if len(ids) else []
    t_sample = time.perf_counter() - t0
    planner = PathPlanner(cmap, params.planner)
    records = []
    for pid, ep in zip(ids, episodes):
        rec = plan_and_roll(planner, ep, pid, params, space, success)
        log.info("%s %s path %d: %s, geodesic %.2f m, planned %.2f m, %d steps, plan %.3f s", area, shard, pid,
                 rec.status, ep.geodesic_m, path_length(rec.path), 0 if rec.rollout is None else len(rec.rollout.actions),
                 rec.plan_time_s)
        records.append(rec)
    t_steps, t_paths, t_dense = records_to_tables(records, cmap, params)
    meta = {
        "stage": "trajectories",
        "area": area,
        "shard": shard,
        "seed": int(seed),
        "shard_seed": int(shard_seed),
        "floorplan_sha256": floorplan_hash(plan_dir),
        "floorplan_source_sha256": plan.meta.get("source_sha256"),
        "robot": {"radius": radius, **{k: v for k, v in dict(robot or {}).items() if k != "radius"}},
        "actions": {"forward_step": space.forward_step, "turn_angle_deg": space.turn_angle_deg,
                    "success_distance": success},
        "trajectories": params.as_dict(),
        "versions": versions(),
    }
    out_steps = Path(out_steps)
    base = out_steps.with_name(out_steps.name[: -len(".parquet")] if out_steps.name.endswith(".parquet") else out_steps.name)
    write_parquet_atomic(t_steps, out_steps, metadata={**meta, "table": "steps"})
    write_parquet_atomic(t_paths, f"{base}.paths.parquet", metadata={**meta, "table": "paths"})
    write_parquet_atomic(t_dense, f"{base}.dense.parquet", metadata={**meta, "table": "dense"})
    timings = pa.table({"path_id": pa.array([r.path_id for r in records], pa.int32()),
                        "plan_time_s": pa.array([r.plan_time_s for r in records], pa.float64())})
    write_parquet_atomic(timings, f"{base}.timings.parquet",
                         metadata={"stage": "trajectories", "area": area, "shard": shard,
                                   "note": "wall-clock timings: not deterministic"})
    statuses: dict[str, int] = {}
    for r in records:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    summary = {"area": area, "shard": shard, "paths": len(records), "status": statuses,
               "sample_s": t_sample, "total_s": time.perf_counter() - t0,
               "plan_s": float(sum(r.plan_time_s for r in records))}
    log.info("summary %s", summary)
    return summary


def write_preview(plan_dir: str | os.PathLike, dense_files, out_png: str | os.PathLike, n_paths: int = 6) -> None:
    """preview.png: the floor plan with the first ``n_paths`` ok paths of the shards drawn."""
    import pyarrow.parquet as pq

    from .floorplan import save_preview

    plan = FloorPlan.load(plan_dir)
    paths = []
    for f in sorted(str(p) for p in dense_files):
        t = pq.read_table(f).to_pandas()
        for _, g in t.groupby("path_id", sort=True):
            if len(paths) >= n_paths:
                break
            paths.append(g[["x", "y"]].to_numpy())
    save_preview(plan, out_png, paths=paths)


# ----------------------------------------------------------------------------------------
# Single-path mode
# ----------------------------------------------------------------------------------------


def resolve_point(spec: str, cmap: ClearanceMap, pixels: bool = False, what: str = "start") -> tuple[float, float]:
    """'x,y' metres, 'row,col' with ``pixels``, or a room name ('office_3': its most open point)."""
    plan = cmap.plan
    parts = [p.strip() for p in spec.split(",")]
    if len(parts) == 2:
        try:
            a, b = float(parts[0]), float(parts[1])
        except ValueError:
            a = b = None
        if a is not None:
            if pixels:
                x, y = plan.pixel_to_world(a, b)
                x, y = float(x), float(y)
            else:
                x, y = a, b
            if not cmap.is_valid(x, y):
                raise PlanningError(cmap.explain_invalid(x, y, f"--{what}"))
            return x, y
    names = {v: k for k, v in plan.room_names.items()}
    if spec not in names:
        raise PlanningError(
            f"--{what} {spec!r}: neither 'x,y' (metres), 'row,col' (with --pixels) nor a room of this area; "
            f"rooms: {', '.join(sorted(names, key=lambda n: (len(n), n))) or '(none: the floor plan has no room names)'}"
        )
    if plan.rooms is None:
        raise PlanningError(f"--{what} {spec!r}: the floor plan has no rooms.png")
    mask = (plan.rooms == names[spec]) & cmap.valid
    if not mask.any():
        raise PlanningError(f"--{what} {spec!r}: the room has no position where the robot fits")
    clr = np.where(mask, cmap.clearance, -1.0)
    r, c = np.unravel_index(int(np.argmax(clr)), clr.shape)
    x, y = plan.pixel_to_world(r, c)
    return float(x), float(y)


def plan_single(plan_dir: str | os.PathLike, start: str, goal: str, out_prefix: str | os.PathLike,
                pixels: bool = False, seed: int = 42, area: str = "", trajectories: dict[str, Any] | None = None,
                robot: dict[str, Any] | None = None, actions: dict[str, Any] | None = None,
                start_yaw: float | None = None) -> dict[str, Any]:
    """Single-path mode: plan one path, roll it out, write ``{out}.parquet`` (steps),
    ``{out}.paths.parquet``, ``{out}.dense.parquet`` and ``{out}.png`` (start blue, goal green)."""
    from .floorplan import render_preview
    from .artifacts import write_png_atomic

    params = TrajectoryParams.from_config(trajectories)
    radius = _robot(robot)
    space, success = _actions(actions)
    seed_ompl(derive_seed(seed, area, "single", start, goal))
    plan = FloorPlan.load(plan_dir)
    cmap = ClearanceMap.from_floorplan(plan, radius, params.margin)
    s = resolve_point(start, cmap, pixels, "start")
    g = resolve_point(goal, cmap, pixels, "goal")
    # one shortest-route search (a box round the two points on a large map), not a whole field
    geo, route = shortest_route(cmap, s, g)
    if start_yaw is None:
        start_yaw = float(np.random.default_rng(derive_seed(seed, area, "single-yaw")).uniform(-math.pi, math.pi))
    ep = Episode(s, g, float(start_yaw), geo, math.hypot(g[0] - s[0], g[1] - s[1]), route if len(route) else None)
    planner = PathPlanner(cmap, params.planner)
    rec = plan_and_roll(planner, ep, 0, params, space, success)
    t_steps, t_paths, t_dense = records_to_tables([rec], cmap, params)
    meta = {"stage": "trajectories-single", "area": area, "seed": int(seed), "start": start, "goal": goal,
            "floorplan_sha256": floorplan_hash(plan_dir), "robot": {"radius": radius},
            "trajectories": params.as_dict(), "versions": versions()}
    out = str(out_prefix)
    write_parquet_atomic(t_steps, f"{out}.parquet", metadata={**meta, "table": "steps"})
    write_parquet_atomic(t_paths, f"{out}.paths.parquet", metadata={**meta, "table": "paths"})
    write_parquet_atomic(t_dense, f"{out}.dense.parquet", metadata={**meta, "table": "dense"})
    drawn = [rec.path] if len(rec.path) else [np.array([s, g])]
    # a large map is drawn at its own scale (a 2048 x 2048 map at scale 2 is a 50 MB picture)
    write_png_atomic(f"{out}.png", render_preview(plan, scale=2 if max(plan.shape) <= 1024 else 1, paths=drawn))

    def num(v: float) -> float | None:  # JSON has no inf / nan: null instead
        return float(v) if np.isfinite(v) else None

    info = {"status": rec.status, "start": list(s), "goal": list(g), "geodesic_m": num(geo),
            "length_m": num(path_length(rec.path)) if len(rec.path) else None,
            "n_steps": 0 if rec.rollout is None else len(rec.rollout.actions), "plan_time_s": num(rec.plan_time_s),
            "message": rec.message, "files": [f"{out}.parquet", f"{out}.paths.parquet", f"{out}.dense.parquet", f"{out}.png"]}
    info["behaviors"] = behavior_segments(t_steps.column("behavior").to_pylist(), t_steps.column("room_name").to_pylist())
    if plan.rooms is not None and plan.room_names:
        info["rooms"] = room_route(plan_dir, plan, radius, s, g)
        if goal in set(plan.room_names.values()):  # "--goal conferenceRoom_1": the room-goal episode too
            info["room_goal"] = room_goal(plan_dir, plan, radius, params.margin, space, success, s, goal)
    return info


def room_goal(plan_dir, plan: FloorPlan, radius: float, margin: float, space: ActionSpace, success: float, start_xy,
              goal_room: str) -> dict[str, Any]:
    """The room-goal episode of ``indoornav plan --goal <room>``: the route on the room graph,
    the room's point and geodesic, the behaviour sequence (:func:`indoornav.nav.roomnav.room_goal_instructions`)."""
    from .nav.roomnav import RoomTask, room_goal_instructions
    from .nav.world import World
    from .roomgraph import graph_of

    graph = graph_of(plan_dir, plan, radius)
    world = World(plan, radius, space, success, margin=margin)
    return room_goal_instructions(RoomTask(world, graph), float(start_xy[0]), float(start_xy[1]), goal_room)


def behavior_segments(behaviors: list[str], rooms: list[str]) -> list[dict[str, Any]]:
    """Runs of one behaviour in one room: [{"behavior", "room", "steps"}], in order."""
    out: list[dict[str, Any]] = []
    for b, r in zip(behaviors, rooms):
        if out and out[-1]["behavior"] == b and out[-1]["room"] == r:
            out[-1]["steps"] += 1
        else:
            out.append({"behavior": b, "room": r, "steps": 1})
    return out


def room_route(plan_dir, plan: FloorPlan, radius: float, start_xy, goal_xy) -> dict[str, Any]:
    """The room-level instruction of a start and goal: their rooms, the fewest-doors route on the
    room graph (``room_graph.json`` beside the plan, else built) and its number of doors."""
    from .roomgraph import graph_of, room_path

    graph = graph_of(plan_dir, plan, radius)
    names = {int(k): str(v) for k, v in plan.room_names.items()}
    a = names.get(int(plan.room_at(np.array([start_xy[0]]), np.array([start_xy[1]]))[0]), "")
    b = names.get(int(plan.room_at(np.array([goal_xy[0]]), np.array([goal_xy[1]]))[0]), "")
    out: dict[str, Any] = {"start_room": a, "goal_room": b, "route": None, "doors": None}
    route = room_path(graph, a, b)
    if route is not None:
        out["route"], out["doors"] = route, len(route) - 1
    return out


# ----------------------------------------------------------------------------------------
# A floor plan straight from a synthetic area's ground truth (tests, benchmarks)
# ----------------------------------------------------------------------------------------


def synthetic_floorplan(name: str = "Area_1", seed: int = 42, resolution: float = 0.05,
                        robot_height: float = 1.0) -> FloorPlan:
    """The exact floor plan of a synthetic area (no point sampling): free space, rooms, doors."""
    from .classes import room_ids
    from .floorplan import FloorPlanParams, grid_for_bounds
    from .scenes.synthetic import generate_area, ground_truth_free

    a = generate_area(name, seed)
    xmin, xmax, ymin, ymax = a.bounds()
    origin, (h, w) = grid_for_bounds(xmin, xmax, ymin, ymax, FloorPlanParams(resolution=resolution))
    free = ground_truth_free(a, origin, (h, w), resolution, robot_height)
    ids = room_ids(a.room_names())
    cx = origin[0] + (np.arange(w) + 0.5) * resolution
    cy = origin[1] + (h - np.arange(h) - 0.5) * resolution
    rooms = np.zeros((h, w), np.uint16)
    for (x0, y0, x1, y1), rn in a.floor_rects:
        m = ((cy > y0) & (cy < y1))[:, None] & ((cx > x0) & (cx < x1))[None, :]
        rooms[m] = ids[rn]
    rooms[~free] = 0
    doors = np.zeros((h, w), bool)
    for d in a.doors:
        x, y = d.center
        hw = d.width / 2
        if d.axis == "x":
            m = ((cy > y - 0.15) & (cy < y + 0.15))[:, None] & ((cx > x - hw) & (cx < x + hw))[None, :]
        else:
            m = ((cy > y - hw) & (cy < y + hw))[:, None] & ((cx > x - 0.15) & (cx < x + 0.15))[None, :]
        doors |= m
    return FloorPlan(free=free, resolution=resolution, origin=origin, rooms=rooms, doors=doors,
                     room_names={v: k for k, v in ids.items()}, meta={"source": f"synthetic:{name}:{seed}"})


def corridor_door_room_plan(resolution: float = 0.05) -> FloorPlan:
    """A small hand-built floor plan (tests, examples): two offices above a hallway.

    8 x 6 m, walls 0.15 m. hallway_1: x in [0.5, 7.5], y in [0.5, 2.0]; office_1:
    x in [0.5, 3.5], office_2: x in [4.5, 7.5], both y in [2.15, 5.5], with a wall block
    between them; 1 m doors in the wall y in [2.0, 2.15] at x in [1.5, 2.5] (office_1) and
    x in [5.5, 6.5] (office_2). A closed storage_1 (x in [3.65, 4.35], y in [2.3, 5.35]) is
    unreachable from the rest.
    """
    from .classes import room_ids

    w, h = int(round(8.0 / resolution)), int(round(6.0 / resolution))
    cx = (np.arange(w) + 0.5) * resolution
    cy = (h - np.arange(h) - 0.5) * resolution
    X, Y = np.meshgrid(cx, cy)

    def box(x0, x1, y0, y1):
        return (X > x0) & (X < x1) & (Y > y0) & (Y < y1)

    hall = box(0.5, 7.5, 0.5, 2.0)
    off1 = box(0.5, 3.5, 2.15, 5.5)
    off2 = box(4.5, 7.5, 2.15, 5.5)
    store = box(3.65, 4.35, 2.3, 5.35)
    door1 = box(1.5, 2.5, 2.0, 2.15)
    door2 = box(5.5, 6.5, 2.0, 2.15)
    free = hall | off1 | off2 | store | door1 | door2
    ids = room_ids(["hallway_1", "office_1", "office_2", "storage_1"])
    rooms = np.zeros((h, w), np.uint16)
    rooms[hall] = ids["hallway_1"]
    rooms[off1] = ids["office_1"]
    rooms[off2] = ids["office_2"]
    rooms[store] = ids["storage_1"]
    return FloorPlan(free=free, resolution=resolution, origin=(0.0, 0.0), rooms=rooms, doors=door1 | door2,
                     room_names={v: k for k, v in ids.items()}, meta={"source": "corridor_door_room_plan"})
