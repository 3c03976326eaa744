"""Which steps of an expert path get a rendered view (paper's conclusion: sample few points).

Modes (config ``datasets.<name>.keyframes``):

* ``every_k`` with ``every_k: k``: steps 0, k, 2k, ... (``k = 1`` renders every step);
* ``distance_angle`` with ``distance_m`` and ``angle_deg``: a step is a keyframe when the
  robot has moved at least ``distance_m`` (straight-line, in x-y) or turned at least
  ``angle_deg`` (absolute wrapped yaw difference) since the last keyframe.

Always kept, whatever the mode: the first and the last step of each path, and *every* step
of the initial turn-in-place (the leading run of steps whose behaviour is
``turn_in_place``, or, without a behaviour column, whose action is a turn) together with the
step right after it (the first pose facing the first leg, the paper's Figure 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .actions import TURN_LEFT, TURN_RIGHT, wrap_angle

KEYFRAME_MODES = ("every_k", "distance_angle")


class KeyframeError(ValueError):
    pass


@dataclass(frozen=True)
class KeyframeSpec:
    mode: str = "every_k"
    every_k: int = 1
    distance_m: float = 0.5
    angle_deg: float = 30.0

    @staticmethod
    def from_config(cfg: dict | None, where: str = "datasets.<name>.keyframes") -> "KeyframeSpec":
        cfg = dict(cfg or {})
        unknown = set(cfg) - {"mode", "every_k", "distance_m", "angle_deg"}
        if unknown:
            raise KeyframeError(f"{where}: unknown key(s) {sorted(unknown)}; expected mode, every_k, distance_m, angle_deg")
        spec = KeyframeSpec(**cfg)
        spec.validate(where)
        return spec

    def validate(self, where: str = "datasets.<name>.keyframes") -> None:
        if self.mode not in KEYFRAME_MODES:
            raise KeyframeError(f"{where}.mode = {self.mode!r}: expected one of {list(KEYFRAME_MODES)}")
        if not (isinstance(self.every_k, (int, np.integer)) and self.every_k >= 1):
            raise KeyframeError(f"{where}.every_k = {self.every_k!r}: expected an integer >= 1")
        if not (isinstance(self.distance_m, (int, float)) and self.distance_m > 0):
            raise KeyframeError(f"{where}.distance_m = {self.distance_m!r}: expected metres > 0")
        if not (isinstance(self.angle_deg, (int, float)) and self.angle_deg > 0):
            raise KeyframeError(f"{where}.angle_deg = {self.angle_deg!r}: expected degrees > 0")


def initial_turn_length(action: np.ndarray, behavior: np.ndarray | None = None) -> int:
    """Number of leading steps that turn in place."""
    if behavior is not None:
        flags = np.asarray(behavior).astype(str) == "turn_in_place"
    else:
        a = np.asarray(action)
        flags = (a == TURN_LEFT) | (a == TURN_RIGHT)
    if not flags.size or not flags[0]:
        return 0
    off = np.flatnonzero(~flags)
    return int(off[0]) if off.size else int(flags.size)


def select_keyframes(
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    action: np.ndarray,
    spec: KeyframeSpec,
    behavior: np.ndarray | None = None,
) -> np.ndarray:
    """Boolean mask over the steps of one path (in step order)."""
    n = len(x)
    keep = np.zeros(n, bool)
    if n == 0:
        return keep
    t = initial_turn_length(action, behavior)
    keep[: min(n, t + 1)] = True
    if spec.mode == "every_k":
        keep[:: int(spec.every_k)] = True
    else:
        ang = np.radians(spec.angle_deg)
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        yaw = np.asarray(yaw, np.float64)
        last = 0
        for i in range(1, n):
            if keep[i] or (
                np.hypot(x[i] - x[last], y[i] - y[last]) >= spec.distance_m - 1e-9
                or abs(float(wrap_angle(yaw[i] - yaw[last]))) >= ang - 1e-9
            ):
                keep[i] = True
                last = i
    keep[0] = keep[-1] = True
    return keep
