"""The room-goal evaluation (the ``evaluate_rooms`` rule): every listed policy on the same
seeded room-goal episodes of each area (:mod:`indoornav.nav.roomnav`), with

* the room-goal measures per policy and per room-graph distance (1, 2, 3+ doors);
* for the agents under the room-graph planner, the **segments**: each door of the route the
  agent was sent through, by kind (``exit``: room to hallway, ``enter``: hallway to room,
  ``hallway``: hallway to hallway, ``room``: room to room), and whether it got through;
* the **confusion** between the behaviour the planner commanded at each step and the one the
  trajectory stage's labeller (:func:`indoornav.trajectories.label_behaviors`) gives the step
  the agent executed.

Policy names (``evaluation.rooms.policies``): ``expert`` and ``mapping_agent`` (sent to the goal
room's point), ``<model>`` (a trained point-goal model, sent to the room's point), and any of
these with ``+rooms``: driven by the room-graph planner. A behaviour-conditioned model
(``condition: behavior``) only makes sense with ``+rooms``.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..artifacts import derive_seed, versions, write_json_atomic, write_parquet_atomic, write_png_atomic
from .policies import ExpertPolicyAdapter, MappingAgent, Policy
from .roomnav import COMMAND_ID, COMMANDS, PointGoalAgent, RoomGraphAgent, RoomTask, command_of_label, room_records, segment_kind, summarize_rooms
from .sim import simulate
from .world import EvaluationError

log = logging.getLogger(__name__)

ROOMS_DEFAULTS: dict[str, Any] = {
    "enabled": True,
    "episodes_per_area": 30,
    "policies": ["expert", "mapping_agent+rooms", "map_gru", "behavior_gru+rooms"],
}
BUILTIN = ("expert", "mapping_agent")
SEGMENT_KINDS = ("exit", "enter", "hallway", "room")


def rooms_config(cfg: dict | None, models: dict | None = None, where: str = "evaluation.rooms") -> dict[str, Any]:
    out = dict(ROOMS_DEFAULTS)
    out.update({k: v for k, v in (cfg or {}).items() if v is not None})
    if int(out["episodes_per_area"]) < 1:
        raise EvaluationError(f"{where}.episodes_per_area = {out['episodes_per_area']!r}: must be a positive int")
    out["episodes_per_area"] = int(out["episodes_per_area"])
    models = models or {}
    for p in out["policies"]:
        base = str(p).removesuffix("+rooms")
        if base not in BUILTIN and base not in models:
            raise EvaluationError(f"{where}.policies: {p!r} is neither {' nor '.join(BUILTIN)} nor a model of `models` "
                                  f"({', '.join(sorted(models)) or 'none'}); add '+rooms' for the room-graph planner")
        mc = models.get(base) or {}
        if mc.get("condition") == "behavior" and not str(p).endswith("+rooms"):
            raise EvaluationError(f"{where}.policies: {p!r} is behaviour-conditioned; it needs the room-graph planner: "
                                  f"list it as '{base}+rooms'")
    return out


def room_models(rcfg: dict) -> list[str]:
    """The trained models the listed policies need (their BC checkpoints)."""
    return sorted({str(p).removesuffix("+rooms") for p in rcfg["policies"]} - set(BUILTIN))


def segment_rows(task: RoomTask, agent: RoomGraphAgent) -> list[dict]:
    """One row per door of each episode's route: its kind and whether the agent got through."""
    rows = []
    for i, (e, st) in enumerate(zip(agent.room_episodes, agent.state)):
        route = st["route"]
        for k, (a, b) in enumerate(zip(route[:-1], route[1:])):
            rows.append({"episode_id": int(e.episode_id), "segment": k, "from": a, "to": b,
                         "kind": segment_kind(task.types, a, b), "passed": bool(st["k"] >= k + 1)})
    return rows


def command_confusion(task: RoomTask, agent: RoomGraphAgent, rollout) -> np.ndarray:
    """(commanded, executed) counts over all steps: rows the planner's command, columns the
    behaviour the trajectory labeller gives the executed step (as a command)."""
    from ..trajectories import RoomLookup, label_behaviors

    lookup = RoomLookup(task.plan)
    conf = np.zeros((len(COMMANDS), len(COMMANDS)), np.int64)
    for i, (path, acts) in enumerate(zip(rollout.paths, rollout.actions)):
        cmds = agent.commands[i]
        n = min(len(acts), len(cmds))
        if n == 0:
            continue
        poses = np.asarray(path[:n], np.float64)
        rid = lookup.room_ids(poses[:, 0], poses[:, 1])
        labels = label_behaviors(lookup, poses, np.asarray(acts[:n]), rid)
        hall = [lookup.type(int(r)) == "hallway" for r in rid]
        for c, lab, h in zip(cmds[:n], labels, hall):
            conf[COMMAND_ID[c], COMMAND_ID[command_of_label(lab, h)]] += 1
    return conf


def _policy(spec: str, nets: dict[str, Callable[[], Policy]], camera, robot, margin: float, look: float) -> Policy:
    base = spec.removesuffix("+rooms")
    if base == "expert":
        return ExpertPolicyAdapter()
    if base == "mapping_agent":
        return MappingAgent(camera, robot, margin, look)
    return nets[base]()


def evaluate_rooms_area(world, task: RoomTask, specs, make_policy, seed: int, renderer, n_episodes: int,
                        max_steps: int, max_geodesic: float = float("inf")):
    """Every policy on the same room-goal episodes of one area: (episode rows, segment rows,
    confusion per policy, rollouts)."""
    import pandas as pd

    episodes = task.sample_episodes(n_episodes, derive_seed(seed, "rooms", world.area), max_geodesic=max_geodesic)
    rows, segs, conf, rollouts = [], [], {}, {}
    for spec in specs:
        inner = make_policy(spec)
        pol = RoomGraphAgent(inner, lambda w: task, name=spec) if spec.endswith("+rooms") else PointGoalAgent(inner, name=spec)
        t0 = time.perf_counter()
        ro = simulate(world, episodes, pol, derive_seed(seed, "rooms", world.area, spec), renderer, max_steps)
        recs = room_records(task, episodes, ro)
        rollouts[spec] = (ro, recs)
        rows += [{"area": world.area, "policy": spec, **r} for r in recs]
        if isinstance(pol, RoomGraphAgent):
            segs += [{"area": world.area, "policy": spec, **r} for r in segment_rows(task, pol)]
            conf[spec] = command_confusion(task, pol, ro)
        log.info("%s %s: room-goal success %.3f SPL %.3f over %d episodes (%.1f s)", world.area, spec,
                 np.mean([r["success"] for r in recs]), np.mean([r["spl"] for r in recs]), len(recs),
                 time.perf_counter() - t0)
    return pd.DataFrame(rows), pd.DataFrame(segs), conf, rollouts


def summarize_segments(seg) -> dict:
    out = {}
    if seg is None or not len(seg):
        return out
    for pol, g in seg.groupby("policy", sort=True):
        s = {"segments": int(len(g)), "passed": float(g["passed"].mean()), "by_kind": {}}
        for k in SEGMENT_KINDS:
            sub = g[g["kind"] == k]
            s["by_kind"][k] = {"segments": int(len(sub)), "passed": float(sub["passed"].mean()) if len(sub) else None}
        out[str(pol)] = s
    return out


def _confusion_json(conf: np.ndarray) -> dict:
    tot = conf.sum(axis=1, keepdims=True)
    agree = float(np.trace(conf) / max(1, conf.sum()))
    return {"commands": list(COMMANDS), "counts": conf.tolist(), "agreement": agree,
            "row_fraction": np.round(conf / np.maximum(tot, 1), 4).tolist()}


def evaluate_rooms_stage(checkpoints: dict[str, str | os.PathLike], areas: dict[str, dict[str, str]],
                         out_dir: str | os.PathLike, config: dict, dataset: str,
                         renderer_factory: Callable | None = None,
                         train_areas: dict[str, dict[str, str]] | None = None) -> dict:
    """The ``evaluate_rooms`` rule: ``{area}.parquet`` (one row per episode and policy),
    ``{area}.segments.parquet``, ``{area}.png`` and ``summary.json`` in ``out_dir``."""
    import pandas as pd

    from ..evaluation import load_world, make_renderer, stage_setup
    from ..learning import CheckpointError, load_checkpoint
    from ..roomgraph import graph_of
    from .mapping import camera_from_dataset
    from .policies import RecurrentNetPolicy

    rcfg = rooms_config((config.get("evaluation") or {}).get("rooms"), config.get("models"))
    ecfg, seed, dcfg, robot, traj, lcfg = stage_setup(config, dataset, "evaluate_rooms")
    margin, look = float(traj.get("margin", 0.05)), float(traj.get("lookahead_m", 0.6))
    camera = camera_from_dataset(dcfg, robot)
    missing = [m for m in room_models(rcfg) if m not in checkpoints]
    if missing:
        raise EvaluationError(f"evaluation.rooms.policies: no checkpoint given for {missing}")
    cks = {}
    for name in room_models(rcfg):
        ck = load_checkpoint(checkpoints[name])
        if "inputs" not in (ck.get("model_config") or {}):
            raise CheckpointError(f"{checkpoints[name]}: a frame-level policy of an earlier indoornav; delete it and rerun the train rule")
        cks[name] = ck
    nets = {name: (lambda ck=ck, name=name: RecurrentNetPolicy(ck, name, str(lcfg.get("device", "auto")), "goal_sensor",
                                                               bool(ecfg["collision_aware"]), camera, robot, margin, look,
                                                               bool(ecfg["no_turn_back"])))
            for name, ck in cks.items()}
    out_dir = Path(out_dir)
    summary: dict[str, Any] = {"dataset": dataset, "seed": seed, "config": rcfg, "versions": versions(), "areas": {}}
    frames: dict[str, list] = {"test": [], "train": []}
    segframes: dict[str, list] = {"test": [], "train": []}
    confs: dict[str, dict[str, np.ndarray]] = {"test": {}, "train": {}}
    splits = [("test", a, f) for a, f in sorted(areas.items())] + [("train", a, f) for a, f in sorted((train_areas or {}).items())]
    for split, area, files in splits:
        world = load_world(files["floorplan"], config, area)
        task = RoomTask(world, graph_of(files["floorplan"], world.plan, float(robot.get("radius", 0.18))))
        if renderer_factory is not None:
            renderer = renderer_factory(world.plan, dcfg, robot, files)
        else:
            renderer = make_renderer(files["mesh"], files["labels"], world.plan, dcfg, robot, int(ecfg["nthreads"]))
        df, seg, conf, rollouts = evaluate_rooms_area(
            world, task, list(rcfg["policies"]), lambda s: _policy(s, nets, camera, robot, margin, look), seed, renderer,
            rcfg["episodes_per_area"], ecfg["max_steps"], ecfg["max_geodesic_m"])
        df.insert(1, "split", split)
        meta = {"seed": seed, "area": area, "split": split, "versions": versions()}
        write_parquet_atomic(df, out_dir / f"{area}.parquet", metadata=meta)
        if len(seg):
            seg.insert(1, "split", split)
        write_parquet_atomic(seg if len(seg) else pd.DataFrame({"policy": pd.Series([], dtype=str)}),
                             out_dir / f"{area}.segments.parquet", metadata=meta)
        learned = [p for p in rcfg["policies"] if p.removesuffix("+rooms") not in BUILTIN]
        best = max(learned or list(rcfg["policies"]), key=lambda n: (df[df.policy == n]["success"].mean(), n))
        write_png_atomic(out_dir / f"{area}.png", _draw(world, task, rollouts[best], int(ecfg["figure_scale"])))
        summary["areas"][area] = {"split": split, "policies": summarize_rooms(df), "segments": summarize_segments(seg),
                                  "confusion": {p: _confusion_json(c) for p, c in conf.items()}, "figure": best}
        frames[split].append(df)
        segframes[split].append(seg)
        for p, c in conf.items():
            confs[split][p] = confs[split].get(p, 0) + c
    for split in ("test", "train"):
        if frames[split]:
            summary[split] = {"policies": summarize_rooms(pd.concat(frames[split], ignore_index=True)),
                              "segments": summarize_segments(pd.concat(segframes[split], ignore_index=True)),
                              "confusion": {p: _confusion_json(c) for p, c in confs[split].items()}}
    write_json_atomic(out_dir / "summary.json", summary)
    return summary


def _draw(world, task: RoomTask, rollout_recs, scale: int) -> np.ndarray:
    """The episodes of one policy: paths green (success) or red, the goal room's point a cross,
    the goal rooms' regions tinted."""
    from ..evaluation import draw_episodes
    from .sim import Rollout

    ro, recs = rollout_recs
    img = draw_episodes(world, Rollout(recs, ro.paths, ro.actions), scale)
    import cv2

    goals = sorted({r["goal_room"] for r in recs})
    tint = np.zeros(world.plan.shape, bool)
    for g in goals:
        tint |= task.region(g)
    tint = cv2.resize(tint.astype(np.uint8), (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST) > 0
    img = img.copy()
    img[tint] = (0.8 * img[tint] + 0.2 * np.array([250, 200, 60])).astype(np.uint8)
    return img
