"""Discrete actions and behaviour labels (Habitat's PointNav action ids).

Every stage uses these ids: the expert rollout writes them, the renderer copies them into
``frames.parquet``, the policies predict them, the simulator applies them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2, 3
ACTIONS: tuple[str, ...] = ("STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT")
N_ACTIONS = len(ACTIONS)

BEHAVIORS: tuple[str, ...] = (
    "turn_in_place",
    "cross_doorway",
    "follow_hallway",
    "traverse_room",
    "stop",
)
BEHAVIOR_ID: dict[str, int] = {b: i for i, b in enumerate(BEHAVIORS)}


@dataclass(frozen=True)
class ActionSpace:
    forward_step: float = 0.25  # metres per MOVE_FORWARD
    turn_angle_deg: float = 10.0  # degrees per TURN_LEFT / TURN_RIGHT

    @property
    def turn_angle(self) -> float:
        return math.radians(self.turn_angle_deg)


def wrap_angle(a):
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def apply_action(x: float, y: float, yaw: float, action: int, space: ActionSpace) -> tuple[float, float, float]:
    """The pose after ``action``: FORWARD moves along yaw, turns rotate (left = +yaw, CCW), STOP nothing.

    Yaw is measured in the world x-y plane from +x towards +y (z up).
    """
    if action == MOVE_FORWARD:
        return x + space.forward_step * math.cos(yaw), y + space.forward_step * math.sin(yaw), yaw
    if action == TURN_LEFT:
        return x, y, float(wrap_angle(yaw + space.turn_angle))
    if action == TURN_RIGHT:
        return x, y, float(wrap_angle(yaw - space.turn_angle))
    if action == STOP:
        return x, y, yaw
    raise ValueError(f"unknown action id {action!r}; expected one of {dict(enumerate(ACTIONS))}")
