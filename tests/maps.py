"""Test maps beyond the synthetic offices, generated (seeded) at any resolution.

* :func:`room_maze` -- n x n square rooms; the doors of a random spanning tree plus a few
  extra ones (so some pairs have two routes), each door at a random place along its wall,
  as in the MovingAI "room" benchmark maps;
* :func:`loop_block` -- a floor with a loop round a central block: the two ways round differ
  greatly in length;
* :func:`building_outside` -- a building with rooms, a hallway and two entrances, in a map
  whose outside is free space (so the way round the building competes with the way through);
* :func:`unknown_map` -- a ROS map_server map (pgm + yaml) with unknown cells (grey, 205):
  two rooms whose only link is an unobserved corridor, and an unobserved patch in a room.

Geometry is given in metres and rasterised by cell centres (a cell is free when its centre is
inside a free rectangle), so the same map exists at every resolution.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from indoornav.floorplan import FloorPlan


def _raster(width_m: float, height_m: float, res: float, rects, origin=(0.0, 0.0)) -> FloorPlan:
    """Free where a cell centre lies inside one of ``rects`` (x0, x1, y0, y1), metres."""
    w, h = int(round(width_m / res)), int(round(height_m / res))
    cx = origin[0] + (np.arange(w) + 0.5) * res
    cy = origin[1] + (h - np.arange(h) - 0.5) * res
    free = np.zeros((h, w), bool)
    for x0, x1, y0, y1 in rects:
        free |= ((cy > y0) & (cy < y1))[:, None] & ((cx > x0) & (cx < x1))[None, :]
    return FloorPlan(free=free, resolution=res, origin=origin)


def room_maze(n: int = 6, room_m: float = 4.0, wall_m: float = 0.2, door_m: float = 0.9, res: float = 0.05,
              seed: int = 0, extra_doors: float = 0.25) -> FloorPlan:
    """An n x n maze of square rooms (side ``room_m``, walls ``wall_m``), 0.5 m border.

    Doors (``door_m`` wide, at a uniform place along the wall) join the rooms of a random
    spanning tree (depth-first, seeded) and, with probability ``extra_doors``, other
    neighbours. ``meta['doors']`` lists them as ((i, j), (i2, j2)) room pairs."""
    rng = np.random.default_rng(seed)
    pitch = room_m + wall_m
    b = 0.5
    size = 2 * b + n * pitch - wall_m
    rects = []
    for i in range(n):
        for j in range(n):
            x0, y0 = b + j * pitch, b + i * pitch
            rects.append((x0, x0 + room_m, y0, y0 + room_m))
    seen = np.zeros((n, n), bool)
    doors = set()
    stack = [(int(rng.integers(n)), int(rng.integers(n)))]
    seen[stack[0]] = True
    while stack:
        i, j = stack[-1]
        nbs = [(i + di, j + dj) for di, dj in ((0, 1), (1, 0), (0, -1), (-1, 0))
               if 0 <= i + di < n and 0 <= j + dj < n and not seen[i + di, j + dj]]
        if not nbs:
            stack.pop()
            continue
        nxt = nbs[int(rng.integers(len(nbs)))]
        doors.add(tuple(sorted([(i, j), nxt])))
        seen[nxt] = True
        stack.append(nxt)
    for i in range(n):
        for j in range(n):
            for nb in ((i, j + 1), (i + 1, j)):
                if nb[0] < n and nb[1] < n and tuple(sorted([(i, j), nb])) not in doors and rng.random() < extra_doors:
                    doors.add(tuple(sorted([(i, j), nb])))
    for (i, j), (i2, j2) in sorted(doors):
        t = float(rng.uniform(0.3, room_m - door_m - 0.3))
        if i2 == i:  # east-west neighbours: a door in the vertical wall
            x0 = b + j2 * pitch - wall_m - 0.01
            y0 = b + i * pitch + t
            rects.append((x0, x0 + wall_m + 0.02, y0, y0 + door_m))
        else:
            y0 = b + i2 * pitch - wall_m - 0.01
            x0 = b + j * pitch + t
            rects.append((x0, x0 + door_m, y0, y0 + wall_m + 0.02))
    plan = _raster(size, size, res, rects)
    plan.meta = {"source": f"room_maze:{n}:{seed}", "doors": sorted(doors)}
    return plan


def loop_block(res: float = 0.05) -> FloorPlan:
    """A 20 x 12 m floor (0.5 m walls) round a central block x in [3, 17], y in [3, 9]: a
    corridor loop 2.5 m wide. From (1.75, 4) to (1.75, 8) the short way is 4 m along the left
    corridor; the way round the right end is about 36 m."""
    plan = _raster(21.0, 13.0, res, [(0.5, 20.5, 0.5, 3.0), (0.5, 20.5, 10.0, 12.5), (0.5, 3.0, 0.5, 12.5),
                                     (18.0, 20.5, 0.5, 12.5)])
    plan.meta = {"source": "loop_block"}
    return plan


def building_outside(res: float = 0.05) -> FloorPlan:
    """A 20 x 14 m building (walls 0.25 m) centred in a 36 x 30 m map whose outside is free.

    Inside: a hallway along y in [14, 16] (building from x = 8 to 28, y = 8 to 22) with two
    rooms above and two below, each with a 1 m door onto the hallway; entrances at both ends of
    the hallway (x = 8 and x = 28). The way through the building and the way round it differ."""
    x0, x1, y0, y1, t = 8.0, 28.0, 8.0, 22.0, 0.25
    rects = [(0.0, 36.0, 0.0, y0), (0.0, 36.0, y1, 30.0), (0.0, x0, 0.0, 30.0), (x1, 36.0, 0.0, 30.0)]
    rects.append((x0 + t, x1 - t, 14.0, 16.0))  # hallway
    xm = 0.5 * (x0 + x1)
    for (ax, bx) in ((x0 + t, xm - t / 2), (xm + t / 2, x1 - t)):
        rects.append((ax, bx, 16.0 + t, y1 - t))  # room above
        rects.append((ax, bx, y0 + t, 14.0 - t))  # room below
        d = 0.5 * (ax + bx)
        rects.append((d - 0.5, d + 0.5, 15.9, 16.0 + t + 0.1))
        rects.append((d - 0.5, d + 0.5, 14.0 - t - 0.1, 14.1))
    rects.append((x0 - 0.1, x0 + t + 0.1, 14.4, 15.6))  # entrances
    rects.append((x1 - t - 0.1, x1 + 0.1, 14.4, 15.6))
    plan = _raster(36.0, 30.0, res, rects)
    plan.meta = {"source": "building_outside"}
    return plan


UNKNOWN_VALUE = 205  # map_server's grey (p = 0.196: neither free nor occupied)


def unknown_map_image(res: float = 0.05) -> np.ndarray:
    """The map picture (uint8: 254 free, 0 occupied, 205 unknown) of :func:`unknown_map`.

    12 x 6 m: room A x in [0.5, 4.5], room B x in [7.5, 11.5] (y in [0.5, 5.5]); between
    them, x in [4.5, 7.5], y in [2, 4], a corridor that was never observed (unknown); an
    unknown 1 m square patch in room A at x in [2, 3], y in [3.5, 4.5]."""
    plan = _raster(12.0, 6.0, res, [(0.5, 4.5, 0.5, 5.5), (7.5, 11.5, 0.5, 5.5)])
    unk = _raster(12.0, 6.0, res, [(4.4, 7.6, 2.0, 4.0), (2.0, 3.0, 3.5, 4.5)]).free
    img = np.where(plan.free, 254, 0).astype(np.uint8)
    img[unk] = UNKNOWN_VALUE
    return img


def unknown_map(directory, res: float = 0.05) -> tuple[Path, np.ndarray]:
    """Write :func:`unknown_map_image` as a map_server pair (map.pgm + map.yaml, negate 0) into
    ``directory``; returns (yaml path, unknown mask by map_server's rule)."""
    import yaml

    from indoornav.scenes.rosmap import occupancy_from_image

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    img = unknown_map_image(res)
    h, w = img.shape
    (d / "map.pgm").write_bytes(f"P5\n{w} {h}\n255\n".encode() + img.tobytes())
    (d / "map.yaml").write_text(yaml.safe_dump({"image": "map.pgm", "resolution": res, "origin": [0.0, 0.0, 0.0],
                                                "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}))
    free, occ = occupancy_from_image(img, 0, 0.65, 0.196)
    return d / "map.yaml", ~free & ~occ


FAMILIES = {
    "room_maze": lambda res, seed=0: room_maze(res=res, seed=seed),
    "loop_block": lambda res, seed=0: loop_block(res),
    "building_outside": lambda res, seed=0: building_outside(res),
}
