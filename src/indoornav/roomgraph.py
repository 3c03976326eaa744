"""The room graph of an area: rooms as nodes, doors and openings as edges.

Built from a floor plan's ``rooms`` and ``doors`` rasters (``rooms.png``, ``doors.png``):

* a **room** is the free space of one room id: its name and type (``office_3`` -> ``office``),
  area (m^2), centroid, and a few *view points*: valid positions for the robot (at least
  ``radius`` from anything busy) spread over the room by farthest-point sampling from its most
  open point. The room-goal episodes measure their geodesic to the nearest of these (Habitat
  ObjectNav's view points, for rooms); a room too small for the robot has none;
* a **door** is a connected component of door pixels; the rooms whose free space lies within
  ``reach`` of it are the rooms it joins. Its width is the long side of the smallest rectangle
  round its pixels: the opening for a closed leaf or a frame, the leaf's length (the opening's
  width) for a leaf swung open, and the opening too for the L of frame and leaf;
* an **edge** joins two rooms that a door joins, or whose free space touches over at least
  ``min_opening`` of boundary away from any door (an opening without a door leaf: rooms
  joined all the same; its ``center`` is the middle of that boundary).

:func:`room_graph` returns a JSON-ready dict; :func:`save_room_graph` writes
``room_graph.json`` beside the floor plan; :func:`draw_room_graph` draws it on a preview.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .classes import room_type


def _view_points(ok: np.ndarray, clearance: np.ndarray, n: int) -> list[tuple[int, int]]:
    """Up to ``n`` pixels of ``ok``: the most open one, then farthest-point sampling."""
    rr, cc = np.nonzero(ok)
    if not len(rr):
        return []
    first = int(np.argmax(clearance[rr, cc]))  # ties: the first in row-major order (deterministic)
    out = [first]
    d = np.hypot(rr - rr[first], cc - cc[first]).astype(np.float64)
    for _ in range(n - 1):
        j = int(np.argmax(d))
        if d[j] <= 0:
            break
        out.append(j)
        d = np.minimum(d, np.hypot(rr - rr[j], cc - cc[j]))
    return [(int(rr[j]), int(cc[j])) for j in out]


def room_graph(plan, radius: float = 0.18, n_view_points: int = 5, reach: float = 0.3,
               min_opening: float = 0.5) -> dict[str, Any]:
    """The room graph of a floor plan (see the module docstring). ``radius``: the robot's (view
    points keep it from walls); ``reach``: how far from a door a room's free space may lie and
    still be joined by it; ``min_opening``: the shortest doorless boundary that joins two rooms."""
    import cv2

    res = float(plan.resolution)
    rooms_px = plan.rooms if plan.rooms is not None else np.zeros(plan.shape, np.uint16)
    names = {int(k): str(v) for k, v in (plan.room_names or {}).items()}
    free = plan.free
    clearance = cv2.distanceTransform(free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * res
    rooms: list[dict[str, Any]] = []
    ids = sorted(int(r) for r in np.unique(rooms_px[free & (rooms_px > 0)]))
    for rid in ids:
        m = free & (rooms_px == rid)
        rr, cc = np.nonzero(m)
        x, y = plan.pixel_to_world(rr, cc)
        name = names.get(rid, f"room_{rid}")
        vps = _view_points(m & (clearance >= radius + 0.5 * res), clearance, n_view_points)  # pixel centres: half a pixel to the surface
        vx, vy = plan.pixel_to_world(np.array([p[0] for p in vps], np.int64), np.array([p[1] for p in vps], np.int64))
        rooms.append({
            "id": rid, "name": name, "type": room_type(name), "area_m2": round(float(m.sum() * res * res), 4),
            "centroid": [round(float(np.mean(x)), 4), round(float(np.mean(y)), 4)],
            "view_points": [[round(float(a), 4), round(float(b), 4)] for a, b in zip(np.atleast_1d(vx), np.atleast_1d(vy))],
        })
    name_of = {r["id"]: r["name"] for r in rooms}

    doors: list[dict[str, Any]] = []
    pairs: dict[tuple[int, int], dict[str, Any]] = {}
    door_mask = plan.doors if plan.doors is not None else np.zeros(plan.shape, bool)
    k = max(1, int(math.ceil(reach / res)))
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
    n_comp, comp = cv2.connectedComponents(door_mask.astype(np.uint8), connectivity=8)
    for d in range(1, n_comp):
        m = comp == d
        rr, cc = np.nonzero(m)
        if len(rr) < 2:
            continue
        near = cv2.dilate(m.astype(np.uint8), ker) > 0
        rid, cnt = np.unique(rooms_px[near & free & (rooms_px > 0)], return_counts=True)
        joined = sorted(int(r) for r, c in zip(rid, cnt) if c >= 2)
        # the long side of the smallest rectangle round the pixels: the opening of a closed
        # door, and of an open one too (frame and leaf make an L, its rectangle a square)
        (_, _), (rw, rh), _ = cv2.minAreaRect(np.stack([cc, rr], 1).astype(np.float32))
        width = (max(rw, rh) + 1.0) * res
        x, y = plan.pixel_to_world(rr, cc)
        door = {"id": len(doors), "center": [round(float(np.mean(x)), 4), round(float(np.mean(y)), 4)],
                "width_m": round(width, 4), "pixels": int(len(rr)), "rooms": [name_of[r] for r in joined if r in name_of]}
        doors.append(door)
        for i in range(len(joined)):
            for j in range(i + 1, len(joined)):
                e = pairs.setdefault((joined[i], joined[j]), {"doors": [], "opening_m": 0.0})
                e["doors"].append(door["id"])

    # openings: free pixels of two rooms side by side, away from every door
    away = ~(cv2.dilate(door_mask.astype(np.uint8), ker) > 0) if door_mask.any() else np.ones(plan.shape, bool)
    for dr, dc in ((0, 1), (1, 0)):
        a = rooms_px[: rooms_px.shape[0] - dr, : rooms_px.shape[1] - dc]
        b = rooms_px[dr:, dc:]
        fa = free[: free.shape[0] - dr, : free.shape[1] - dc] & free[dr:, dc:]
        ok = fa & (a > 0) & (b > 0) & (a != b) & away[: away.shape[0] - dr, : away.shape[1] - dc]
        if not ok.any():
            continue
        lo = np.minimum(a[ok], b[ok]).astype(np.int64)
        hi = np.maximum(a[ok], b[ok]).astype(np.int64)
        key, inv, cnt = np.unique(lo * 65536 + hi, return_inverse=True, return_counts=True)
        rr, cc = np.nonzero(ok)
        sr = np.bincount(inv, weights=rr + 0.5 * dr)
        sc = np.bincount(inv, weights=cc + 0.5 * dc)
        for j, (kk, c) in enumerate(zip(key, cnt)):
            p = (int(kk // 65536), int(kk % 65536))
            e = pairs.setdefault(p, {"doors": [], "opening_m": 0.0})
            e["opening_m"] += float(c) * res
            e["_sum"] = e.get("_sum", np.zeros(3)) + np.array([sr[j], sc[j], c], np.float64)
    edges = []
    for (a, b), e in sorted(pairs.items()):
        if a not in name_of or b not in name_of:
            continue
        opening = e["opening_m"] >= min_opening
        if not e["doors"] and not opening:
            continue
        # a door's width is its own (the free boundary beside an open leaf is the same doorway)
        widths = [doors[i]["width_m"] for i in e["doors"]] or [e["opening_m"]]
        edge = {"rooms": [name_of[a], name_of[b]], "doors": e["doors"],
                "opening_m": round(e["opening_m"], 4) if opening else 0.0, "width_m": round(max(widths), 4)}
        if opening:  # where the two rooms' free space meets (the portal of a doorless edge)
            r_, c_, n_ = e["_sum"]
            ox, oy = plan.pixel_to_world(r_ / n_, c_ / n_)
            edge["center"] = [round(float(ox), 4), round(float(oy), 4)]
        edges.append(edge)
    return {"rooms": rooms, "doors": doors, "edges": edges,
            "params": {"radius": radius, "n_view_points": n_view_points, "reach": reach, "min_opening": min_opening}}


def save_room_graph(graph: dict, path: str | os.PathLike) -> None:
    import json

    from .artifacts import write_text_atomic

    write_text_atomic(path, json.dumps(graph, indent=1, sort_keys=True) + "\n")


def load_room_graph(path: str | os.PathLike) -> dict:
    import json

    with open(path) as f:
        return json.load(f)


def graph_of(plan_dir, plan, radius: float) -> dict:
    """The room graph of a floor plan folder: its ``room_graph.json``, else built."""
    from pathlib import Path

    f = Path(plan_dir) / "room_graph.json"
    return load_room_graph(f) if f.is_file() else room_graph(plan, radius)


def neighbours(graph: dict) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {r["name"]: [] for r in graph["rooms"]}
    for e in graph["edges"]:
        a, b = e["rooms"]
        out[a].append(b)
        out[b].append(a)
    return {k: sorted(v) for k, v in out.items()}


def door_hops(graph: dict, start: str) -> dict[str, int]:
    """Rooms reachable from ``start`` and the number of edges (doors or openings) on the way."""
    nb = neighbours(graph)
    if start not in nb:
        raise KeyError(f"room {start!r} is not in the room graph (rooms: {', '.join(sorted(nb))})")
    return _breadth_first(nb, start)[1]


def _breadth_first(nb: dict[str, list[str]], start: str) -> tuple[dict[str, str | None], dict[str, int]]:
    """Breadth-first search from ``start``: (the room each was reached from, edges to each)."""
    prev: dict[str, str | None] = {start: None}
    hops = {start: 0}
    frontier = [start]
    while frontier:
        nxt = []
        for r in frontier:
            for q in nb[r]:
                if q not in prev:
                    prev[q], hops[q] = r, hops[r] + 1
                    nxt.append(q)
        frontier = nxt
    return prev, hops


def room_path(graph: dict, start: str, goal: str) -> list[str] | None:
    """A fewest-edges route of rooms from ``start`` to ``goal`` (ties: alphabetical), None when
    the goal room is not reachable or either room is not in the graph."""
    return route_of(neighbours(graph), start, goal)


def route_of(nb: dict[str, list[str]], start: str, goal: str) -> list[str] | None:
    """:func:`room_path` on a neighbour map (:func:`neighbours`), for callers that keep one."""
    if start not in nb or goal not in nb:
        return None
    prev = _breadth_first(nb, start)[0]
    if goal not in prev:
        return None
    route = [goal]
    while prev[route[-1]] is not None:
        route.append(prev[route[-1]])
    return route[::-1]


def draw_room_graph(img: np.ndarray, graph: dict, plan, scale: int = 2) -> np.ndarray:
    """Edges as lines from room centroid to door centre to room centroid, rooms as dots."""
    import cv2

    def px(xy):
        r, c = plan.world_to_pixel_float(np.array([xy[0]]), np.array([xy[1]]))
        return int(round((float(c[0]) + 0.5) * scale)), int(round((float(r[0]) + 0.5) * scale))

    cen = {r["name"]: r["centroid"] for r in graph["rooms"]}
    col = (40, 90, 200)
    for e in graph["edges"]:
        a, b = (cen[n] for n in e["rooms"])
        via = [graph["doors"][i]["center"] for i in e["doors"][:1]]
        pts = [px(a)] + [px(v) for v in via] + [px(b)]
        for p, q in zip(pts[:-1], pts[1:]):
            cv2.line(img, p, q, col, 1, cv2.LINE_AA)
    for r in graph["rooms"]:
        cv2.circle(img, px(r["centroid"]), max(2, scale + 1), col, -1, cv2.LINE_AA)
    return img
