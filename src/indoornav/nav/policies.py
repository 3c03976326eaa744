"""Closed-loop policies: the batched interface, the recurrent networks and the classical
mapping agent.

Every policy sees what a robot has: the rendered observation of its current pose, the point
goal relative to that pose (GPS+compass, as Habitat's PointNav), its previous action, and
whatever memory it keeps. STOP is decided by the goal sensor by default (``stop="goal_sensor"``:
STOP exactly when the point goal is within the success distance, the expert's own rule;
Habitat agents get GPS+compass), or by the network's STOP logit (``stop="learned"``).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from ..actions import MOVE_FORWARD, N_ACTIONS, STOP, TURN_LEFT, TURN_RIGHT, wrap_angle
from ..artifacts import derive_seed
from .expert import heading_choice
from .mapping import EgoMap, MapSpec


class Policy:
    """Batched closed-loop policy. ``act`` gets the indices of active episodes and their state."""

    name = "policy"
    needs_obs = False
    modalities: tuple[str, ...] = ()
    map_extent: list | None = None  # per episode, points the robot's map must hold (room goals)

    def reset(self, world, episodes: Sequence, seed: int) -> None:
        self.world = world
        self.episodes = list(episodes)

    def set_goal(self, i: int, xy) -> None:
        """Move the point goal of episode ``i`` (a room-graph planner's next local target)."""
        e = self.episodes[i]
        e.goal_x, e.goal_y = float(xy[0]), float(xy[1])

    def _extent(self, i: int):
        return None if self.map_extent is None else self.map_extent[i]

    def act(self, idx: np.ndarray, poses: np.ndarray, prev_action: np.ndarray, obs: dict | None) -> np.ndarray:
        raise NotImplementedError


def point_goal(x, y, yaw, gx, gy):
    """(rho, phi): distance and bearing of the goal relative to the pose (counter-clockwise)."""
    dx, dy = np.asarray(gx, np.float64) - x, np.asarray(gy, np.float64) - y
    return np.hypot(dx, dy), np.asarray(wrap_angle(np.arctan2(dy, dx) - yaw), np.float64)


def lattice_action(yaw: float, bearing: float, turn: float, blocked: Sequence[float] = (), half: float | None = None) -> int:
    """The expert's heading rule (:func:`indoornav.nav.expert.heading_choice`) on what the robot
    knows: a heading is allowed unless a FORWARD there just collided (``blocked``)."""
    half = 0.5 * turn + 1e-6 if half is None else half
    a = heading_choice(yaw, bearing, turn, lambda h: not any(abs(float(wrap_angle(h - b))) < half for b in blocked))
    return TURN_LEFT if a is None else a


def map_step(m: EgoMap, memory: "CollisionMemory", i: int, bumped: bool, depth, pose, forward_step: float,
             lookahead: float, turn: float, features: bool = True):
    """One step of the robot's own map, the same online and when replaying demonstrations: a
    blocked FORWARD marks the cells ahead, the depth frame goes in, then the egocentric features
    (when ``features``), the planner's short-term goal and the action its heading rule proposes."""
    if bumped:
        m.collision(memory.last[i], forward_step)
    m.integrate(depth, pose)
    f = m.features(pose) if features else None
    sg = m.subgoal(pose, lookahead)
    pa = lattice_action(float(pose[2]), float(pose[2]) + sg[1], turn, memory.blocked[i], memory.half)
    return f, sg, pa


class CollisionMemory:
    """Collision-aware decoding: a MOVE_FORWARD (the action executed last, which under DAgger's
    mixture may be the expert's) that left the GPS reading unchanged was blocked; at that
    position the blocked headings are remembered, and while facing one, FORWARD is replaced by
    the last turn (else the preferred turn)."""

    def __init__(self, n: int, turn_angle: float):
        self.last: list = [None] * n  # (x, y, yaw) of the previous step
        self.prev: list[int] = [-1] * n  # the action executed there
        self.blocked: list[list[float]] = [[] for _ in range(n)]
        self.half = 0.5 * turn_angle + 1e-6

    def observe(self, i: int, pose, executed: int) -> bool:
        """Update with the new pose of episode ``i`` and the action executed to reach it; True
        when that was a blocked FORWARD."""
        last = self.last[i]
        self.prev[i] = int(executed)
        if last is None:
            return False
        if abs(pose[0] - last[0]) > 1e-9 or abs(pose[1] - last[1]) > 1e-9:
            self.blocked[i] = []
            return False
        if int(executed) == MOVE_FORWARD:
            self.blocked[i].append(last[2])
            return True
        return False

    def decode(self, i: int, pose, action: int, logits: np.ndarray | None) -> int:
        if action == MOVE_FORWARD and any(abs(float(wrap_angle(pose[2] - b))) < self.half for b in self.blocked[i]):
            if self.prev[i] in (TURN_LEFT, TURN_RIGHT):
                action = self.prev[i]
            elif logits is not None:
                action = TURN_LEFT if logits[TURN_LEFT] >= logits[TURN_RIGHT] else TURN_RIGHT
            else:
                action = TURN_LEFT
        return action

    def remember(self, i: int, pose) -> None:
        self.last[i] = (float(pose[0]), float(pose[1]), float(pose[2]))


class RecurrentNetPolicy(Policy):
    """A trained recurrent policy (:mod:`indoornav.nav.models`) in the loop, greedy over its logits.

    Decoding rules (``evaluation.collision_aware``, ``evaluation.no_turn_back``): a FORWARD at a
    heading that was just blocked is replaced by a turn (:class:`CollisionMemory`), and a turn
    that undoes the turn just made (a left right after a right) is never taken: it brings the
    robot back to the pose of two steps before, and a greedy recurrent policy that does it once
    tends to do it for the rest of the episode (a left-right limit cycle). The expert's
    demonstrations never contain one.

    Keeps the GRU state and, for ``map_gru``, the :class:`EgoMap` of every episode. With
    ``record=True`` the inputs of every call are kept in ``last_inputs`` (DAgger stores them).
    """

    needs_obs = True

    def __init__(self, ck: dict, name: str = "model", device: str = "auto", stop: str = "goal_sensor",
                 avoid_collisions: bool = True, camera=None, robot: dict | None = None, margin: float = 0.05,
                 lookahead: float = 0.6, no_turn_back: bool = True):
        import torch

        from ..learning import pick_device
        from .models import build_model

        self.mcfg = dict(ck["model_config"])
        self.name = name
        self.device = pick_device(device)
        self.model = build_model(self.mcfg).to(self.device)
        self.model.load_state_dict(ck["model_state"])
        self.model.eval()
        self.inputs = tuple(self.mcfg["inputs"])
        self.modalities = ("depth",)
        if stop not in ("goal_sensor", "learned"):
            raise ValueError(f"stop = {stop!r}: expected goal_sensor or learned")
        self.stop = stop
        self.avoid_collisions = bool(avoid_collisions)
        self.no_turn_back = bool(no_turn_back)
        self.camera = camera
        self.map_spec = MapSpec.from_config(self.mcfg, robot, margin) if "egomap" in self.inputs else None
        if self.map_spec is not None and camera is None:
            raise ValueError("a map_gru policy needs the camera of its depth frames")
        self.lookahead = float(lookahead)
        self.record = False
        self.last_inputs: dict | None = None
        self._torch = torch
        self._graphs: dict = {}

    def reset(self, world, episodes, seed):
        super().reset(world, episodes, seed)
        n = len(self.episodes)
        h = int(self.mcfg["hidden"])
        self.hidden = self._torch.zeros(1, n, h, device=self.device)
        self.memory = CollisionMemory(n, world.space.turn_angle)
        self.step_len = world.space.forward_step
        self.turn = world.space.turn_angle
        self.success = float(world.success_distance)
        self.maps = None
        if self.map_spec is not None:
            self.maps = [EgoMap(self.map_spec, (e.start_x, e.start_y), (e.goal_x, e.goal_y), self.camera,
                                graph_cache=self._graphs, extent=self._extent(i)) for i, e in enumerate(self.episodes)]
        self.command = np.full(n, -1, np.int64)

    def set_goal(self, i, xy):
        super().set_goal(i, xy)
        if self.maps is not None:
            self.maps[i].set_goal(xy)

    def set_command(self, i: int, command: int) -> None:
        """The behaviour command of episode ``i`` (:data:`indoornav.nav.roomnav.COMMANDS`), read
        by a network trained with ``condition: behavior``."""
        self.command[i] = int(command)

    def act(self, idx, poses, prev_action, obs):
        from .models import to_batch

        idx = np.asarray(idx)
        gx = np.array([self.episodes[i].goal_x for i in idx])
        gy = np.array([self.episodes[i].goal_y for i in idx])
        rho, phi = point_goal(poses[:, 0], poses[:, 1], poses[:, 2], gx, gy)
        depth = (obs or {}).get("depth")
        arrs = {"goal": np.stack([rho, phi], 1)[:, None], "prev_action": np.asarray(prev_action, np.int64)[:, None]}
        bumped = [self.memory.observe(int(i), poses[k], int(prev_action[k])) for k, i in enumerate(idx)]
        if "depth" in self.inputs:
            arrs["depth"] = depth[:, None]
        if "command" in self.inputs:
            arrs["command"] = self.command[idx][:, None]
        if self.maps is not None:
            feats, sub, pa = [], [], []
            for k, i in enumerate(idx):
                f, sg, a = map_step(self.maps[int(i)], self.memory, int(i), bumped[k], depth[k], poses[k],
                                    self.step_len, self.lookahead, self.turn)
                feats.append(f)
                sub.append(sg)
                pa.append(a)
            arrs["egomap"] = np.stack(feats)[:, None]
            arrs["subgoal"] = np.asarray(sub, np.float64)[:, None]
            arrs["plan_action"] = np.asarray(pa, np.int64)[:, None]
        with self._torch.no_grad():
            x = to_batch(arrs, self.mcfg, self.device)
            ti = self._torch.from_numpy(idx.astype(np.int64)).to(self.device)
            la, _, h = self.model(x, self.hidden[:, ti])
            self.hidden[:, ti] = h
            logits = la[:, 0].cpu().numpy()
        if self.record:
            self.last_inputs = {k: v[:, 0] for k, v in arrs.items() if k in ("egomap", "subgoal", "plan_action")}
        if self.stop == "goal_sensor" or self.no_turn_back:
            logits = logits.copy()
        if self.stop == "goal_sensor":
            logits[:, STOP] = -np.inf
        if self.no_turn_back:
            pa = np.asarray(prev_action, np.int64)
            logits[pa == TURN_LEFT, TURN_RIGHT] = -np.inf
            logits[pa == TURN_RIGHT, TURN_LEFT] = -np.inf
        act = logits.argmax(1).astype(np.int64)
        if self.stop == "goal_sensor":
            act[rho <= self.success - 1e-3] = STOP
        for k, i in enumerate(idx):
            a = int(act[k])
            if self.avoid_collisions and a != STOP:
                a = self.memory.decode(int(i), poses[k], a, logits[k])
            act[k] = a
            self.memory.remember(int(i), poses[k])
        return act


class MappingAgent(Policy):
    """The classical mapping agent (no learning): the :class:`EgoMap` from depth and pose,
    the cost-to-go to the goal on it (unknown = free), a carrot ``lookahead`` along its
    descent, the heading lattice of the expert, STOP by the goal sensor."""

    name = "mapping_agent"
    needs_obs = True
    modalities = ("depth",)

    def __init__(self, camera, robot: dict | None = None, margin: float = 0.05, lookahead: float = 0.6,
                 spec: MapSpec | None = None):
        self.camera = camera
        self.spec = spec or MapSpec.from_config({}, robot, margin)
        self.lookahead = float(lookahead)
        self._graphs: dict = {}

    def reset(self, world, episodes, seed):
        super().reset(world, episodes, seed)
        self.maps = [EgoMap(self.spec, (e.start_x, e.start_y), (e.goal_x, e.goal_y), self.camera, graph_cache=self._graphs,
                            extent=self._extent(i)) for i, e in enumerate(self.episodes)]
        self.memory = CollisionMemory(len(self.episodes), world.space.turn_angle)

    def set_goal(self, i, xy):
        super().set_goal(i, xy)
        self.maps[i].set_goal(xy)

    def act(self, idx, poses, prev_action, obs):
        depth = obs["depth"]
        out = np.empty(len(idx), np.int64)
        space = self.world.space
        for k, i in enumerate(idx):
            i = int(i)
            x, y, yaw = (float(v) for v in poses[k])
            bumped = self.memory.observe(i, poses[k], int(prev_action[k]))
            _, _, a = map_step(self.maps[i], self.memory, i, bumped, depth[k], poses[k], space.forward_step,
                               self.lookahead, space.turn_angle, features=False)
            e = self.episodes[i]
            if math.hypot(e.goal_x - x, e.goal_y - y) <= self.world.success_distance - 1e-3:
                a = STOP
            self.memory.remember(i, poses[k])
            out[k] = a
        return out


# ----------------------------------------------------------------------------------------
# Baselines
# ----------------------------------------------------------------------------------------


class ExpertPolicyAdapter(Policy):
    name = "expert"

    def reset(self, world, episodes, seed):
        super().reset(world, episodes, seed)
        self.experts = [world.expert((e.goal_x, e.goal_y), (e.start_x, e.start_y)) for e in self.episodes]

    def set_goal(self, i, xy):
        super().set_goal(i, xy)
        self.experts[i] = self.world.expert((float(xy[0]), float(xy[1])))  # plans from the next pose it is asked about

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
