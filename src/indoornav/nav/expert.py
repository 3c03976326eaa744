"""The one expert: (pose, goal, world) -> action.

The same :class:`PathExpert` makes the demonstrations (the trajectory stage rolls it out from
the start pose along the OMPL RRT-Connect plan), relabels the states DAgger visits and plays
the expert row of the evaluation. Two controllers that disagree teach a network noise: the
issue that brought this module measured 47.9 % agreement between the old carrot follower of
the demonstrations and the field-descent expert of DAgger.

The controller follows a plan (the post-processed RRT-Connect path):

* progress is the nearest plan point that the robot sees (a valid straight motion) within
  ``join_distance``: a function of the position only, so relabelling a demonstration pose
  gives the action the demonstration took;
* the carrot is the plan point ``lookahead`` ahead of it (or 3/4, 1/2 of that), the first one
  seen along a segment with spare clearance; the goal itself once within reach;
* of the headings reachable by whole turns (yaw + k * turn) it takes the one nearest the
  carrot bearing whose FORWARD step is valid: FORWARD when that is the current heading, else
  one turn toward it. The lattice of reachable headings does not change while turning, so the
  choice never flips between steps; at the start this is the turn in place toward the first
  leg (the paper's Figure 6);
* STOP within ``success_distance`` of the goal.

At a state off the plan (no plan point in sight within ``join_distance``, as DAgger's states
often are) the expert does what the same controller would do on a plan from that state: it
replans with the same planner and post-processing (seeded, so deterministic) and follows the
new plan from then on.

Ties: the actions the controller takes when the carrot bearing is perturbed by ``+-tie_eps``
(a fraction of a turn) are equally good; :meth:`PathExpert.action_set` returns them and the
trainer uses them as soft targets.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..actions import MOVE_FORWARD, N_ACTIONS, STOP, TURN_LEFT, TURN_RIGHT, ActionSpace, wrap_angle


def _resample(path: np.ndarray, step: float) -> np.ndarray:
    from ..planning import resample_polyline

    return resample_polyline(np.asarray(path, np.float64).reshape(-1, 2), step)


class PathExpert:
    """Follows a plan with the discrete actions; replans (``replan``) when off it.

    ``cmap`` is the :class:`indoornav.planning.ClearanceMap` of the area; ``path`` an (N, 2)
    plan ending at the goal (``None``: plan on the first call, which needs ``replan``);
    ``replan(x, y) -> (N, 2) path or None`` plans from a pose to the goal.
    """

    def __init__(self, cmap, goal, space: ActionSpace | None = None, success_distance: float = 0.2,
                 lookahead: float = 0.6, path: np.ndarray | None = None,
                 replan: Callable[[float, float], np.ndarray | None] | None = None,
                 join_distance: float = 1.0, tie_eps: float = 0.2):
        self.cmap = cmap
        self.goal = (float(goal[0]), float(goal[1]))
        self.space = space or ActionSpace()
        self.success_distance = float(success_distance)
        self.lookahead = float(lookahead)
        self.join_distance = float(join_distance)
        self.tie_eps = float(tie_eps) * self.space.turn_angle
        self._replan = replan
        self.replans = 0
        self.path = None
        if path is not None and len(path):
            self.set_path(path)

    # -- the plan ----------------------------------------------------------------------
    def set_path(self, path: np.ndarray) -> None:
        p = _resample(path, 0.05)
        if math.hypot(p[-1, 0] - self.goal[0], p[-1, 1] - self.goal[1]) > 1e-6:
            p = np.vstack([p, self.goal])
        self.path = p
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
        self.total = float(self.s[-1])

    def _progress(self, x: float, y: float) -> int | None:
        """Index of the nearest plan point in sight within ``join_distance`` (None: off the plan)."""
        p = self.path
        d2 = (p[:, 0] - x) ** 2 + (p[:, 1] - y) ** 2
        order = np.argsort(d2, kind="stable")
        cm = self.cmap
        jd2 = self.join_distance ** 2
        for n, i in enumerate(order[:12]):
            if d2[i] > jd2:
                break
            if d2[i] < 1e-12 or cm.motion_valid((x, y), (float(p[i, 0]), float(p[i, 1]))):
                return int(i)
        return None

    def _ensure_plan(self, x: float, y: float) -> int:
        k = self._progress(x, y) if self.path is not None else None
        if k is not None:
            return k
        if self._replan is not None:
            new = self._replan(x, y)
            self.replans += 1
            if new is not None and len(new) >= 2:
                self.set_path(new)
                k = self._progress(x, y)
                if k is not None:
                    return k
        if self.path is None:
            self.set_path(np.array([[x, y], self.goal]))
        d2 = (self.path[:, 0] - x) ** 2 + (self.path[:, 1] - y) ** 2
        return int(np.argmin(d2))

    # -- the controller ----------------------------------------------------------------
    def bearing(self, x: float, y: float) -> float | None:
        """Bearing (rad) of the carrot, or None when the goal is reached (STOP)."""
        gx, gy = self.goal
        if math.hypot(gx - x, gy - y) <= self.success_distance - 1e-3:
            return None
        k = self._ensure_plan(x, y)
        cm = self.cmap
        path, s, total = self.path, self.s, self.total
        pad = self.space.forward_step * math.sin(0.5 * self.space.turn_angle) + 0.5 * cm.resolution
        goal = path[-1]
        carrot = None
        for la in (self.lookahead, 0.75 * self.lookahead, 0.5 * self.lookahead):
            is_goal = total - s[k] <= la
            cand = goal if is_goal else path[min(int(np.searchsorted(s, s[k] + la)), len(path) - 1)]
            if _segment_clear(cm, (x, y), cand, pad) or (is_goal and cm.motion_valid((x, y), (goal[0], goal[1]))):
                carrot = cand
                break
        if carrot is None:
            step = self.space.forward_step
            carrot = goal if total - s[k] <= step else path[min(int(np.searchsorted(s, s[k] + step)), len(path) - 1)]
        return math.atan2(float(carrot[1]) - y, float(carrot[0]) - x)

    def _lattice(self, x: float, y: float, yaw: float, bearing: float) -> int:
        step = self.space.forward_step
        cm = self.cmap

        def forward_valid(h: float) -> bool:
            return cm.motion_valid((x, y), (x + step * math.cos(h), y + step * math.sin(h)))

        a = heading_choice(yaw, bearing, self.space.turn_angle, forward_valid, 0.5 * math.pi)
        if a is None:
            return TURN_LEFT if float(wrap_angle(bearing - yaw)) >= 0 else TURN_RIGHT
        return a

    def act(self, x: float, y: float, yaw: float) -> int:
        """The expert action at a pose (Habitat ids)."""
        b = self.bearing(float(x), float(y))
        if b is None:
            return STOP
        return self._lattice(float(x), float(y), float(yaw), b)

    def action_set(self, x: float, y: float, yaw: float) -> np.ndarray:
        """(4,) bool: the action and the ones tied with it (bearing perturbed by +-tie_eps)."""
        return self.label(x, y, yaw)[1]

    def label(self, x: float, y: float, yaw: float) -> tuple[int, np.ndarray]:
        """(action, tie mask) at a pose, sharing the carrot computation."""
        b = self.bearing(float(x), float(y))
        mask = np.zeros(N_ACTIONS, bool)
        if b is None:
            mask[STOP] = True
            return STOP, mask
        a = self._lattice(float(x), float(y), float(yaw), b)
        mask[a] = True
        for d in (-self.tie_eps, self.tie_eps):
            mask[self._lattice(float(x), float(y), float(yaw), b + d)] = True
        return a, mask


def heading_choice(yaw: float, bearing: float, turn: float, allowed: Callable[[float], bool],
                   max_error: float = math.pi) -> int | None:
    """The expert's heading rule: of the headings reachable by whole turns (yaw + k * turn), the
    one nearest ``bearing`` (within ``max_error``) whose FORWARD is ``allowed``; FORWARD when it
    is the current heading, else one turn toward it; None when there is none. The lattice of
    reachable headings does not change while turning, so the choice never flips between steps."""
    n = max(1, int(round(math.pi / turn)))
    two_pi = 2.0 * math.pi

    def err(k: int) -> float:  # |wrap_angle(yaw + k turn - bearing)| in plain floats (same arithmetic, 10x faster)
        return abs((yaw + k * turn - bearing + math.pi) % two_pi - math.pi)

    ks = sorted(range(-n, n + 1), key=lambda k: (err(k), abs(k), k))
    for k in ks:
        h = yaw + k * turn
        if err(k) > max_error:
            break
        if allowed(h):
            return MOVE_FORWARD if k == 0 else (TURN_LEFT if k > 0 else TURN_RIGHT)
    return None


def _segment_clear(cmap, p0, p1, extra: float) -> bool:
    """The segment keeps clearance >= required + extra (a stricter line of sight)."""
    n = max(1, int(math.ceil(math.hypot(p1[0] - p0[0], p1[1] - p0[1]) / cmap.resolution)))
    t = np.linspace(0.0, 1.0, n + 1)
    c = cmap.clearance_at(p0[0] + t * (p1[0] - p0[0]), p0[1] + t * (p1[1] - p0[1]))
    return bool(c.min() >= cmap.required_clearance + extra - 1e-9)
