"""Habitat's PointNav measures (success, SPL, SoftSPL), the behaviour segments of an episode
and the summaries per policy, per segment and per geodesic bin (CMP's hardness bins)."""

from __future__ import annotations

import numpy as np

from .world import Episode, World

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
