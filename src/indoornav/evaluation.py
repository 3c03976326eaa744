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
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .actions import (
    ActionSpace,
)
from .artifacts import derive_seed, versions, write_json_atomic, write_parquet_atomic, write_png_atomic
from .floorplan import FloorPlan
from .nav.metrics import GEODESIC_BINS, by_geodesic, episode_flags, soft_spl, spl, summarize  # noqa: F401
from .nav.policies import (  # noqa: F401
    BASELINES,
    ExpertPolicyAdapter,
    ForwardOnlyPolicy,
    GoalFollowerPolicy,
    Policy,
    RandomPolicy,
    ScriptedPolicy,
)
from .nav.sim import Rollout, observe, simulate  # noqa: F401
from .nav.world import Episode, EvaluationError, GreedyExpert, GridWorld, World, grid_geodesic  # noqa: F401

log = logging.getLogger(__name__)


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
    "no_turn_back": True,  # networks never undo their last turn in place (RecurrentNetPolicy)
    "compare_plain": False,  # also evaluate every network without the decoding rules ("<name>_plain")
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
# The evaluation stage
# ----------------------------------------------------------------------------------------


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
    ntb = bool(ecfg.get("no_turn_back", True))
    pols: list[Policy] = []
    for name, path in checkpoints.items():
        ck = load_checkpoint(path)
        if "inputs" not in (ck.get("model_config") or {}):
            raise CheckpointError(f"{path}: a frame-level policy of an earlier indoornav; delete it and rerun the train rule")
        if ck["model_config"].get("condition") == "behavior":
            raise EvaluationError(f"{path}: a behaviour-conditioned policy ({name}) needs the room-graph planner's commands; "
                                  f"evaluate it with the evaluate_rooms rule (evaluation.rooms.policies: {name}+rooms)")
        pols.append(RecurrentNetPolicy(ck, name, device, "goal_sensor", ca, camera, robot, margin, look, ntb))
        if ecfg.get("compare_learned_stop"):
            pols.append(RecurrentNetPolicy(ck, f"{name}_learned_stop", device, "learned", ca, camera, robot, margin, look, ntb))
        if ecfg.get("compare_plain") and (ca or ntb):
            pols.append(RecurrentNetPolicy(ck, f"{name}_plain", device, "goal_sensor", False, camera, robot, margin, look,
                                           False))
    return pols


def stage_setup(config: dict, dataset: str, stage: str) -> tuple[dict, int, dict, dict, dict, dict]:
    """What the simulator-driven stages start with: (evaluation keys, seed, the dataset's camera
    keys, robot, trajectories and learning sections); OMPL seeded for ``stage``, torch threads set."""
    from .planning import seed_ompl

    ecfg = evaluation_config(config.get("evaluation"), trajectories=config.get("trajectories"))
    seed = int(config.get("seed", 0))
    seed_ompl(derive_seed(seed, stage, dataset))
    dcfg = (config.get("datasets") or {}).get(dataset)
    if dcfg is None:
        raise EvaluationError(f"datasets.{dataset}: missing from the config (needed for the camera of the online renders)")
    lcfg = config.get("learning") or {}
    if int(lcfg.get("num_threads") or 0) > 0:
        import torch

        torch.set_num_threads(int(lcfg["num_threads"]))
    return ecfg, seed, dcfg, config.get("robot") or {}, config.get("trajectories") or {}, lcfg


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

    ecfg, seed, dcfg, robot, traj, lcfg = stage_setup(config, dataset, "evaluate")
    device = str(lcfg.get("device", "auto"))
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
        # the STOP / decoding variants are compared on the unseen areas only (half the cost)
        pols += [p for p in nets if split == "test" or not p.name.endswith(("_learned_stop", "_plain"))]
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


def single_thread_default(cfg: dict, threads: int | None = None) -> dict:
    """``cfg`` with ``learning.num_threads`` 1 unless set: one torch thread measured 3x faster
    than two on the 2-core machine (bench/train.py). With ``threads`` (the job's), an
    ``evaluation.nthreads`` of 0 (all cores) becomes that many Embree threads, so that jobs
    running side by side do not each take every core."""
    cfg = dict(cfg)
    learning = dict(cfg.get("learning") or {})
    learning["num_threads"] = learning.get("num_threads") or 1
    cfg["learning"] = learning
    if threads is not None and "evaluation" in cfg:
        ev = dict(cfg["evaluation"] or {})
        ev["nthreads"] = int(ev.get("nthreads") or 0) or max(1, int(threads))
        cfg["evaluation"] = ev
    return cfg
