"""The simulator: episodes in lock-step, one batched render and one policy call per step.

The state is the pose (x, y, yaw); actions move it with :func:`indoornav.actions.apply_action`.
A MOVE_FORWARD whose motion is not valid on the inflated floor plan leaves the robot in place
and counts a collision. An episode ends when the policy calls STOP or after ``max_steps``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..actions import (
    ACTIONS,
    MOVE_FORWARD,
    N_ACTIONS,
    STOP,
    apply_action,
)
from ..artifacts import derive_seed
from .metrics import soft_spl, spl
from .policies import Policy
from .world import Episode, EvaluationError, World

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------
# Simulator
# ----------------------------------------------------------------------------------------


def observe(renderer, poses: np.ndarray, modalities: Sequence[str]) -> dict[str, np.ndarray]:
    """Render the poses and encode like the stored frames (depth uint16 mm, rgb uint8)."""
    from ..learning import depth_to_mm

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
    labeler: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
) -> Rollout:
    """Run all episodes in lock-step (one batched render + policy call per step).

    ``label_expert``: also query the expert at every visited state and return the samples
    (pose, goal, previous action, expert action, observations) for DAgger; with ``beta`` > 0
    the expert's action is executed instead of the policy's with probability ``beta``.
    ``labeler(idx, poses) -> (actions, tie masks)``, called after the policy's ``act`` of the
    step, replaces the point-goal expert as the labeller (and as the mixture's expert).
    """
    n = len(episodes)
    space = world.space
    policy.reset(world, episodes, seed)
    experts = ([world.expert((e.goal_x, e.goal_y), (e.start_x, e.start_y)) for e in episodes]
               if label_expert and labeler is None else None)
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
            if labeler is not None:
                ea, tie_masks = labeler(idx, poses[idx])
                ea = np.asarray(ea, np.int64)
            else:
                labels = [_label(experts[i], poses[i]) for i in idx]
                ea = np.array([lab[0] for lab in labels], np.int64)
                tie_masks = [lab[1] for lab in labels]
            for k, i in enumerate(idx):
                samples["ties"].append(tie_masks[k])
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
