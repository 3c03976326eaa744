"""The train and DAgger stages of the recurrent policies.

Behaviour cloning (:func:`train_stage`) replays the rendered demonstrations of the training
areas in order, path by path: each frame's depth goes into the episode's :class:`EgoMap`
(for ``map_gru``) exactly as it would online, and the one expert relabels every pose along
the path's own plan (``{shard}.dense.parquet``), giving the tie set of each step and the
*expert agreement* (the stored action is among the relabelled ties), logged and kept in the
checkpoint's metadata.

What the labels aim at is the model's ``target``. ``goal``: the point goal, the expert along
the path's plan. ``subgoal`` (``map_gru``'s default): the short-term goal of the planner on the
robot's own map at that step (:func:`subgoal_labels`), so the network learns to steer to the
next waypoint and the route is chosen from what the robot has seen, not from the building the
expert knows (Active Neural SLAM's split of planner and local policy).

DAgger (:func:`dagger_stage`, Ross et al. 2011) then rolls the policy out in the training
areas on fresh seeded episodes, executing the expert's action instead with probability
``beta ** (round + 1)`` (a decaying mixture), labels every visited state with the one expert
(for ``goal``, replanning with RRT-Connect where the state is off the plan; for ``subgoal``,
aimed at the short-term goal the policy's map gave there), adds the episodes to the training
set and fine-tunes.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..actions import N_ACTIONS, STOP, ActionSpace
from ..artifacts import derive_seed
from .sequences import IGNORE, SequenceBuilder, Sequences, train_sequences

log = logging.getLogger(__name__)

MODEL_DEFAULTS: dict[str, Any] = {
    "type": "cnn_gru",  # cnn_gru (depth) or map_gru (egocentric map)
    "target": None,  # what the labels aim at: goal (the point goal) or subgoal (the map planner's short-term goal); None: by type
    "condition": None,  # behavior: the room-graph planner's behaviour command is an input, the goal its local target
    "use_depth": False,  # map_gru: also encode the depth frame
    "use_prev_action": True,  # feed the previous action (imitation learns to copy it: see config/README)
    "encoder_channels": [32, 64, 64],
    "map_encoder_channels": [32, 64, 64],
    "hidden": 128,
    "aux_weight": 0.2,
    "max_depth": 10.0,
    "goal_scale": 5.0,
    "map": {"cell_m": 0.1, "scales": [1, 4], "size": 32, "canvas_margin_m": 14.0, "obstacle_min_z": 0.1,
            "replan_every": 16, "inflation_cost": 10.0},
}

LEARNING_DEFAULTS: dict[str, Any] = {
    "val_fraction": 0.1,
    "epochs": 12,
    "batch_episodes": 16,
    "bptt": 32,
    "lr": 1e-3,
    "weight_decay": 1e-5,
    "device": "auto",
    "num_threads": 0,
    "action_weight_cap": 1.0,  # inverse-frequency action weights capped at this (1: every step alike)
}


def model_config(cfg: dict | None, where: str = "models.<name>") -> dict[str, Any]:
    from ..learning import LearningError

    cfg = dict(cfg or {})
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in MODEL_DEFAULTS.items()}
    m = cfg.pop("map", None) or {}
    cfg.pop("modalities", None)  # the inputs follow from the type
    out.update(cfg)
    out["map"].update(m)
    if out["type"] not in ("cnn_gru", "map_gru"):
        raise LearningError(f"{where}.type = {out['type']!r}: expected cnn_gru or map_gru")
    if out["target"] is None:
        out["target"] = "subgoal" if out["type"] == "map_gru" else "goal"
    if out["target"] not in ("goal", "subgoal"):
        raise LearningError(f"{where}.target = {out['target']!r}: expected goal or subgoal")
    if out["target"] == "subgoal" and out["type"] != "map_gru":
        raise LearningError(f"{where}.target = subgoal needs type map_gru (only it has a map planner); use target: goal")
    out["inputs"] = ["depth"] if out["type"] == "cnn_gru" else (["egomap", "depth"] if out["use_depth"] else ["egomap"])
    if out["condition"] not in (None, "behavior"):
        raise LearningError(f"{where}.condition = {out['condition']!r}: expected behavior or null")
    if out["condition"] == "behavior":
        out["inputs"].append("command")
    out["modalities"] = ["depth"]
    for key in ("hidden",):
        if int(out[key]) < 1:
            raise LearningError(f"{where}.{key} = {out[key]!r}: must be a positive int")
    if len(out["map"]["scales"]) < 1 or int(out["map"]["size"]) < 8:
        raise LearningError(f"{where}.map: need at least one scale and size >= 8")
    return out


def learning_config(cfg: dict | None) -> dict[str, Any]:
    out = dict(LEARNING_DEFAULTS)
    out.update({k: v for k, v in (cfg or {}).items() if k != "dagger"})
    for k in ("epochs", "batch_episodes", "bptt"):
        out[k] = int(out[k])
    return out


def robot_space(config: dict) -> tuple[ActionSpace, float]:
    acts = config.get("actions") or {}
    return (ActionSpace(float(acts.get("forward_step", 0.25)), float(acts.get("turn_angle_deg", 10.0))),
            float(acts.get("success_distance", 0.2)))


# ----------------------------------------------------------------------------------------
# Demonstrations: replay the rendered dataset
# ----------------------------------------------------------------------------------------


def _dense_paths(files: Sequence[str | os.PathLike]) -> dict[tuple[str, int], np.ndarray]:
    import pandas as pd

    out = {}
    for f in files:
        f = Path(f)
        shard = f.name.split(".")[0]
        df = pd.read_parquet(f)
        for pid, g in df.groupby("path_id", sort=True):
            g = g.sort_values("idx")
            out[(shard, int(pid))] = g[["x", "y"]].to_numpy(np.float64)
    return out


def demonstrations(frames: Sequence[str | os.PathLike], plans: dict[str, dict], config: dict, mcfg: dict,
                   camera) -> tuple[Sequences, dict]:
    """The rendered demonstrations of the training areas as sequences, relabelled by the expert.

    ``plans``: {area: {"floorplan": dir, "dense": [shard dense parquet files]}}. Returns the
    sequences and statistics (frames, expert agreement exact and with ties, gaps).
    """
    from ..floorplan import FloorPlan
    from ..learning import load_frames
    from ..planning import ClearanceMap
    from .expert import PathExpert
    from .mapping import MapSpec

    space, success = robot_space(config)
    robot = config.get("robot") or {}
    traj = config.get("trajectories") or {}
    margin = float(traj.get("margin", 0.05))
    lookahead = float(traj.get("lookahead_m", 0.6))
    data = load_frames(frames, ["depth"])
    cmaps, dense = {}, {}
    for area, files in plans.items():
        cmaps[area] = ClearanceMap.from_floorplan(FloorPlan.load(files["floorplan"]), float(robot.get("radius", 0.18)), margin)
        dense[area] = _dense_paths(files["dense"])
    spec = MapSpec.from_config(mcfg, robot, margin) if "egomap" in mcfg["inputs"] else None
    tasks = _room_tasks(plans, config) if "command" in mcfg["inputs"] else None
    b = SequenceBuilder()
    n = same = tied = gaps = 0
    keys = data.path_key
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    ends = np.r_[starts[1:], len(keys)]
    for s, e in zip(starts, ends):
        key = str(keys[s])
        area, shard, pid = key.split("/")
        if area not in cmaps:
            continue
        path = dense[area].get((shard, int(pid)))
        if path is None:
            raise FileNotFoundError(f"{key}: no dense path in the trajectories of {area} (rerun the trajectories stage)")
        step = data.step[s:e]
        gaps += int((np.diff(step) != 1).sum())
        pose = data.pose[s:e]
        gx, gy = float(path[-1, 0]), float(path[-1, 1])
        expert = PathExpert(cmaps[area], (gx, gy), space, success, lookahead, path=path)
        local = _local_targets(tasks[area], pose, data.behavior[s:e], (gx, gy)) if tasks is not None else None
        for j in range(e - s):
            i = s + j
            a, ties = expert.label(*pose[j])
            act = int(data.action[i])
            n += 1
            same += int(a == act)
            tied += int(ties[act])
            ties = ties.copy()
            ties[act] = True  # the stored action is the demonstration's own choice
            step_arr = {"goal": data.goal[i], "prev_action": int(data.prev_action[i]), "action": act, "ties": ties,
                        "behavior": int(data.behavior[i]), "pose": pose[j], "depth": data.depth[i]}
            if local is not None:
                step_arr["goal"], step_arr["command"] = local[0][j], int(local[1][j])
            b.add(key, key, area, **step_arr)
    if n == 0:
        raise ValueError(f"no demonstration frames of the training areas {sorted(plans)} in {list(map(str, frames))}")
    stats = {"frames": n, "episodes": len(b.eps), "expert_agreement": same / n, "expert_agreement_ties": tied / n,
             "step_gaps": gaps}
    log.info("demonstrations: %s", stats)
    if gaps:
        log.warning("%d gaps in the demonstration steps (keyframes skip steps): the recurrent policy sees them as "
                    "consecutive; render with keyframes every_k: 1 for sequence models", gaps)
    seqs = b.build()
    if spec is not None:
        add_maps(seqs, spec, camera, space.forward_step, lookahead, space.turn_angle)
        stats["plan_action_agreement_goal"] = float(seqs.ties[np.arange(len(seqs)), seqs.plan_action].mean())
        if mcfg.get("target") == "subgoal":
            for e in range(seqs.n_episodes):
                sl = seqs.episode(e)
                act, ties = subgoal_labels(cmaps[str(seqs.area[e])], seqs.pose[sl], seqs.subgoal[sl],
                                           seqs.action[sl] == STOP, space, lookahead)
                seqs.action[sl], seqs.ties[sl] = act, ties
            stats["plan_action_agreement"] = float(seqs.ties[np.arange(len(seqs)), seqs.plan_action].mean())
            log.info("subgoal labels: the map planner's action is among them at %.3f of the steps (%.3f for the "
                     "point-goal labels)", stats["plan_action_agreement"], stats["plan_action_agreement_goal"])
    if "depth" not in mcfg["inputs"]:
        seqs.depth = None
    return seqs, stats


def _room_tasks(plans: dict[str, dict], config: dict) -> dict:
    """The :class:`~indoornav.nav.roomnav.RoomTask` of each training area (its room graph from
    ``room_graph.json`` beside the floor plan, else built)."""
    from ..evaluation import load_world
    from ..roomgraph import graph_of
    from .roomnav import RoomTask

    out = {}
    radius = float((config.get("robot") or {}).get("radius", 0.18))
    for area, files in plans.items():
        world = load_world(files["floorplan"], config, area)
        out[area] = RoomTask(world, graph_of(files["floorplan"], world.plan, radius))
    return out


def _local_targets(task, poses: np.ndarray, behaviors: np.ndarray, goal) -> tuple[np.ndarray, np.ndarray]:
    """Per step of a demonstration: the (rho, phi) of the room-graph planner's local target and
    the behaviour command (:mod:`indoornav.nav.roomnav`).

    The rooms are the room labels along the path (a step outside every room keeps the room
    before); the target of a step in room R is the entry point of the next room of the path
    across the door nearest where the path passes into it, the path's goal in its last room.
    The command is the step's behaviour label (a turn in place: what the robot does in that
    room), as the expert executed it."""
    from ..actions import BEHAVIORS
    from ..trajectories import _carry_rooms
    from .policies import point_goal
    from .roomnav import COMMAND_ID, command_of_label

    n = len(poses)
    ids = {v: k for k, v in task.names.items()}
    rid = np.array([ids.get(task.room_at(float(x), float(y)), 0) for x, y in poses[:, :2]], np.int64)
    rid = _carry_rooms(rid)
    names = [task.names.get(int(r), "") for r in rid]
    tx = np.full(n, float(goal[0]))
    ty = np.full(n, float(goal[1]))
    change = np.flatnonzero(rid[1:] != rid[:-1]) + 1  # first step in the next room
    seg_start = np.r_[0, change]
    for k, j0 in enumerate(seg_start):
        j1 = change[k] if k < len(change) else n
        if j1 >= n:
            break
        a, b = names[j0], names[j1]
        if a and b and task.portals.get((a, b)):
            x, y, _ = task.entry_point(a, b, (float(poses[j1, 0]), float(poses[j1, 1])))
        else:  # the room graph has no edge there: the first pose in the next room
            x, y = float(poses[j1, 0]), float(poses[j1, 1])
        tx[j0:j1], ty[j0:j1] = x, y
    rho, phi = point_goal(poses[:, 0], poses[:, 1], poses[:, 2], tx, ty)
    cmd = np.array([COMMAND_ID[command_of_label(BEHAVIORS[int(bh)] if 0 <= int(bh) < len(BEHAVIORS) else "",
                                                task.types.get(nm) == "hallway")] for bh, nm in zip(behaviors, names)],
                   np.int64)
    return np.stack([rho, phi], 1), cmd


def subgoal_labels(cmap, poses: np.ndarray, subgoals: np.ndarray, stop: np.ndarray, space: ActionSpace,
                   lookahead: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """The one expert aimed at the map planner's short-term goal: (actions, tie masks).

    ``subgoals`` are the (distance, bearing) of the short-term goal of the robot's own map at
    each pose (:meth:`EgoMap.subgoal`); the expert (:class:`PathExpert`, on the true map of the
    area) follows the straight plan to that point, so it steers round what the robot's map has
    not seen yet but leaves the choice of route to the planner, which sees only what the robot
    saw. ``stop``: steps where the point-goal expert calls STOP (within the success distance),
    kept as STOP. This is the division of labour of Active Neural SLAM (a planner on the
    built map, a learned local policy to its short-term goal)."""
    from .expert import PathExpert

    n = len(poses)
    act = np.full(n, STOP, np.int64)
    ties = np.zeros((n, N_ACTIONS), bool)
    ties[:, STOP] = True
    for j in range(n):
        if stop[j]:
            continue
        x, y, yaw = (float(v) for v in poses[j])
        rho, phi = (float(v) for v in subgoals[j])
        sx, sy = x + rho * math.cos(yaw + phi), y + rho * math.sin(yaw + phi)
        ex = PathExpert(cmap, (sx, sy), space, 0.0, lookahead, path=np.array([[x, y], [sx, sy]]))
        act[j], ties[j] = ex.label(x, y, yaw)
    return act, ties


def add_maps(seqs: Sequences, spec, camera, forward_step: float = 0.25, lookahead: float = 0.6,
             turn: float = math.radians(10.0)) -> Sequences:
    """Fill ``seqs.egomap`` by replaying each episode's depth frames and poses into a fresh
    :class:`EgoMap`, exactly as the policy builds it online (goal from the last pose + point goal)."""
    from .mapping import EgoMap
    from .policies import CollisionMemory, map_step

    graphs: dict = {}
    feats, sub, pa = [], [], []
    for e in range(seqs.n_episodes):
        sl = seqs.episode(e)
        pose, prev = seqs.pose[sl], seqs.prev_action[sl]
        g = seqs.goal[sl]
        # the goal of each step (it moves for a behaviour-conditioned policy: the local targets)
        goals = np.stack([pose[:, 0] + g[:, 0] * np.cos(pose[:, 2] + g[:, 1]),
                          pose[:, 1] + g[:, 0] * np.sin(pose[:, 2] + g[:, 1])], 1)
        x, y = pose[0, :2]
        moves = bool((np.hypot(*(goals - goals[0]).T) > 1e-6).any())
        m = EgoMap(spec, (x, y), goals[0], camera, graph_cache=graphs, extent=goals if moves else None)
        memory = CollisionMemory(1, turn)
        for j in range(len(pose)):
            m.set_goal(goals[j])
            bumped = memory.observe(0, pose[j], int(prev[j]))
            f, sg, a = map_step(m, memory, 0, bumped, seqs.depth[sl][j], pose[j], forward_step, lookahead, turn)
            memory.remember(0, pose[j])
            feats.append(f)
            sub.append(sg)
            pa.append(a)
    seqs.egomap = np.stack(feats) if feats else None
    seqs.subgoal = np.asarray(sub, np.float64).reshape(-1, 2)
    seqs.plan_action = np.asarray(pa, np.int64)
    return seqs


def train_stage(frames, plans: dict[str, dict], checkpoint_path, model_cfg: dict, learning_cfg: dict, config: dict,
                camera, seed: int, dataset: str = "", model_name: str = "", stop_after_epoch: int | None = None) -> dict:
    """The ``train`` rule: behaviour cloning of a recurrent policy on the demonstrations."""
    from ..learning import LearningError, finish_outputs

    mcfg = model_config(model_cfg, f"models.{model_name or '<name>'}")
    lcfg = learning_config(learning_cfg)
    test = set((config.get("learning") or {}).get("test_areas") or [])
    leak = sorted(set(plans) & test)
    if leak:
        raise LearningError(f"training areas include test areas {leak} (learning.test_areas)")
    seqs, stats = demonstrations(frames, plans, config, mcfg, camera)
    leak = sorted(set(seqs.area) & test)
    if leak:
        raise LearningError(f"training frames include test areas {leak} (learning.test_areas)")
    meta = {"dataset": dataset, "model": model_name, "areas": sorted(set(seqs.area)), "variant": "bc", **stats}
    ck = train_sequences(seqs, Path(checkpoint_path).parent, mcfg, lcfg, seed, tag="bc", extra_meta=meta,
                         stop_after_epoch=stop_after_epoch)
    if stop_after_epoch is not None and ck["epoch"] < lcfg["epochs"] - 1:
        return ck
    finish_outputs(ck, Path(checkpoint_path).parent, checkpoint_path)
    return ck


# ----------------------------------------------------------------------------------------
# DAgger
# ----------------------------------------------------------------------------------------


def _subgoal_labeler(pol, world, episodes, lookahead: float):
    """DAgger's labeller for ``target: subgoal``: the one expert aimed at the short-term goal the
    policy's own map gave at this step (``pol.last_inputs``), STOP within the success distance
    of the point goal; the mixture executes this expert's action too, so a rollout never mixes
    two routes (the point-goal expert's, which knows the building, and the planner's)."""
    from .policies import point_goal

    def label(idx, poses):
        gx = np.array([episodes[i].goal_x for i in idx])
        gy = np.array([episodes[i].goal_y for i in idx])
        rho, _ = point_goal(poses[:, 0], poses[:, 1], poses[:, 2], gx, gy)
        stop = rho <= world.success_distance - 1e-3
        return subgoal_labels(world.cmap, poses, pol.last_inputs["subgoal"], stop, world.space, lookahead)

    return label


def samples_to_sequences(samples: dict, area: str, tag: str) -> Sequences:
    from .policies import point_goal

    b = SequenceBuilder()
    rho, phi = point_goal(samples["x"], samples["y"], samples["yaw"], samples["goal_x"], samples["goal_y"])
    for k in range(len(rho)):
        ep = int(samples["episode"][k])
        key = f"{area}/{tag}/{ep:05d}"
        st = {"goal": (rho[k], phi[k]), "prev_action": int(samples["prev_action"][k]), "action": int(samples["action"][k]),
              "ties": samples["ties"][k], "behavior": IGNORE,
              "pose": (samples["x"][k], samples["y"][k], samples["yaw"][k])}
        for m in ("depth", "egomap", "subgoal", "plan_action"):
            if samples.get(m) is not None:
                st[m] = samples[m][k]
        b.add(key, key, area, **st)
    return b.build()


def dagger_stage(frames, plans: dict[str, dict], bc_checkpoint, out_checkpoint, areas: dict[str, dict[str, str]],
                 config: dict, dataset: str, model_name: str = "", renderer_factory: Callable | None = None) -> dict:
    """DAgger rounds from a behaviour-cloning checkpoint, in the training areas only."""
    from ..evaluation import load_world, make_renderer, simulate
    from ..learning import LearningError, finish_outputs, load_checkpoint
    from ..planning import seed_ompl
    from .mapping import camera_from_dataset
    from .policies import RecurrentNetPolicy

    mc = (config.get("models") or {}).get(model_name) or {}
    if mc.get("condition") == "behavior":
        raise LearningError(f"models.{model_name}: DAgger of a behaviour-conditioned policy is not built (its labels need "
                            "the room-graph planner in the loop); it is trained by behaviour cloning only")
    seed = int(config.get("seed", 0))
    lall = config.get("learning") or {}
    lcfg = learning_config(lall)
    dag = {"rounds": 2, "episodes_per_round": 40, "beta": 0.5, "epochs": 4, "max_steps": 300, "min_geodesic_m": 1.0}
    dag.update(lall.get("dagger") or {})
    test = set(lall.get("test_areas") or [])
    leak = sorted(set(areas) & test)
    if leak:
        raise LearningError(f"DAgger areas include test areas {leak} (learning.test_areas); use learning.train_areas only")
    bc = load_checkpoint(bc_checkpoint)
    mcfg = model_config(bc["model_config"])
    mcfg.update({k: bc["model_config"][k] for k in ("depth_hw", "map_channels", "map_size") if k in bc["model_config"]})
    dcfg = (config.get("datasets") or {}).get(dataset)
    if dcfg is None:
        raise LearningError(f"datasets.{dataset}: missing from the config (needed for the camera of the DAgger renders)")
    robot = config.get("robot") or {}
    margin = float((config.get("trajectories") or {}).get("margin", 0.05))
    camera = camera_from_dataset(dcfg, robot)
    lookahead = float((config.get("trajectories") or {}).get("lookahead_m", 0.6))
    seed_ompl(derive_seed(seed, "dagger", model_name))
    out_checkpoint = Path(out_checkpoint)
    out_dir = out_checkpoint.parent
    data, stats = demonstrations(frames, plans, config, mcfg, camera)
    history = [dict(r, stage="bc") for r in bc["metrics"]]
    worlds, renderers = {}, {}
    for area, files in sorted(areas.items()):
        worlds[area] = load_world(files["floorplan"], config, area)
        renderers[area] = (renderer_factory(worlds[area].plan, dcfg, robot, files) if renderer_factory is not None
                           else make_renderer(files["mesh"], files["labels"], worlds[area].plan, dcfg, robot, 1))
    per_area = max(1, int(math.ceil(int(dag["episodes_per_round"]) / max(1, len(areas)))))
    ck, state = bc, bc["model_state"]
    rounds = []
    for rnd in range(int(dag["rounds"])):
        beta = float(dag["beta"]) ** (rnd + 1)
        parts, succ = [], []
        for area in sorted(areas):
            w = worlds[area]
            eps = w.sample_episodes(per_area, derive_seed(seed, "dagger", area, rnd), float(dag["min_geodesic_m"]),
                                    float((config.get("trajectories") or {}).get("max_geodesic_m", 30.0)))
            pol = RecurrentNetPolicy(ck, "dagger", str(lcfg["device"]), camera=camera, robot=robot, margin=margin,
                                     lookahead=float((config.get("trajectories") or {}).get("lookahead_m", 0.6)))
            pol.record = True
            labeler = _subgoal_labeler(pol, w, eps, lookahead) if mcfg.get("target") == "subgoal" else None
            ro = simulate(w, eps, pol, derive_seed(seed, "dagger", area, rnd, "mix"), renderers[area], int(dag["max_steps"]),
                          label_expert=True, beta=beta, record_modalities=("depth",), labeler=labeler)
            s = ro.samples
            if "depth" not in mcfg["inputs"]:
                s["depth"] = None
            parts.append(samples_to_sequences(s, area, f"dagger{rnd}"))
            succ += [r["success"] for r in ro.records]
        new = Sequences.concatenate(parts)
        data = Sequences.concatenate([data, new])
        info = {"round": rnd, "beta": beta, "new_states": len(new), "total_states": len(data),
                "rollout_success": float(np.mean(succ)) if succ else None}
        log.info("DAgger round %d: %s", rnd, info)
        scratch = bool(dag.get("from_scratch", False))  # Ross et al.: a new policy on the aggregate
        ck = train_sequences(data, out_dir / f"round_{rnd}", mcfg, lcfg, seed,
                             epochs=int(lcfg["epochs"] if scratch else dag["epochs"]), init_state=None if scratch else state,
                             tag=f"dagger{rnd}", extra_meta={"dataset": dataset, "model": model_name})
        state = ck["model_state"]
        e0 = len(history)
        history += [dict(r, epoch=e0 + i, stage=f"dagger{rnd}") for i, r in enumerate(ck["metrics"])]
        info["val_acc"] = ck["metrics"][-1]["val_acc"] if ck["metrics"] else None
        rounds.append(info)
    final = dict(ck)
    final["metrics"] = history
    final["meta"] = {"dataset": dataset, "model": model_name, "variant": "dagger", "rounds": rounds,
                     "bc_dataset_hash": bc["dataset_hash"], "areas": sorted(areas), **stats}
    finish_outputs(final, out_dir, out_checkpoint)
    return final


def plan_inputs(areas: Sequence[str], dense_files: Sequence[str | os.PathLike]) -> dict[str, dict]:
    """{area: {"floorplan": dir, "dense": [files]}} by the workflow's layout
    (``results/trajectories/{area}/{shard}.dense.parquet``)."""
    out = {a: {"floorplan": f"results/floorplans/{a}", "dense": []} for a in areas}
    for f in dense_files:
        a = Path(f).parent.name
        if a in out:
            out[a]["dense"].append(str(f))
    return out
