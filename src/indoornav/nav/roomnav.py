"""Room-goal navigation: "go from office_3 to conferenceRoom_1", the paper's own goal.

**The task** (:class:`RoomEpisode`). A start pose and a goal room. Success: the agent calls
STOP with its position inside the goal room's *region*: the cells of that room (``rooms.png``)
where the robot is valid, at least its radius (plus the planner's margin) from anything busy.
``d0`` is the geodesic from the start to the nearest cell of the region (Habitat ObjectNav's
view points, for rooms); SPL = S d0 / max(d0, L) and SoftSPL with the final geodesic to the
region. Episodes are seeded and stratified by room-graph distance: 1, 2 and 3+ doors (edges of
:mod:`indoornav.roomgraph`; an opening without a leaf counts as one).

**The agents.**

* A point-goal agent is given the goal room's *point* (:meth:`RoomTask.room_point`): the
  region's cell nearest the start, geodesically, among those at least the success distance
  inside the region, so that its goal-sensor STOP falls in the room.
* :class:`RoomGraphAgent`: a high-level planner on the room graph. From the room the robot is
  in (the room label of its position: the paper's "label associated with each position", as
  GPS is the point-goal agent's) it takes the fewest-doors route to the goal room; the local
  target is the *entry point* of the next room of the route across the door (or opening) that
  joins them (:meth:`RoomTask.entry_point`); the behaviour command is ``cross_doorway`` within
  ``door_radius`` of where the robot passes through it (:meth:`RoomTask.threshold`), else ``follow_hallway`` in a hallway, else ``traverse_room``,
  and ``stop`` in the goal room, where it calls STOP. When the room label becomes the next room
  of the route (or one further on) the target moves to the next door; a room off the route
  changes nothing (the low-level planner may pass through one on its way, and replanning the
  route from there sent the robot back and forth across a doorway). The
  low-level policy is any point-goal policy (its goal moved to the local target), given the
  command as an input when its network takes one (``models.<name>.condition: behavior``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..actions import STOP, TURN_LEFT
from ..classes import room_type
from .policies import Policy
from .world import Episode, EvaluationError, World, grid_geodesic, largest_component

COMMANDS: tuple[str, ...] = ("cross_doorway", "follow_hallway", "traverse_room", "stop")
COMMAND_ID: dict[str, int] = {c: i for i, c in enumerate(COMMANDS)}
DOOR_BINS: tuple[str, ...] = ("1", "2", "3+")


def command_of_label(label: str, hallway: bool) -> str:
    """The planner's command that a behaviour label of the expert's steps stands for: the
    turns in place are part of what the robot is doing in that room."""
    if label in COMMAND_ID:
        return label
    return "follow_hallway" if hallway else "traverse_room"


def door_bin(n: int) -> str:
    return "3+" if n >= 3 else str(int(n))


@dataclass
class RoomEpisode:
    episode_id: int
    start_x: float
    start_y: float
    start_yaw: float
    start_room: str
    goal_room: str
    doors: int  # edges of the room graph on the fewest-doors route
    goal_x: float  # the room's point (given to the point-goal agents)
    goal_y: float
    geodesic: float  # d0: to the nearest cell of the goal region

    def point_episode(self) -> Episode:
        return Episode(self.episode_id, self.start_x, self.start_y, self.start_yaw, self.goal_x, self.goal_y,
                       self.geodesic)


class RoomTask:
    """The rooms of one area as goals: regions, points, entry points and the room graph."""

    def __init__(self, world: World, graph: dict, entry_depth: float = 0.6, door_radius: float = 0.5):
        import cv2

        from ..roomgraph import neighbours

        plan = world.plan
        if any(not e["doors"] and e.get("center") is None for e in graph.get("edges", [])):
            # a room graph of an earlier indoornav (no portal for doorless edges): build it again
            from ..roomgraph import room_graph

            graph = room_graph(plan, **{k: v for k, v in (graph.get("params") or {}).items()
                                        if k in ("radius", "n_view_points", "reach", "min_opening")})
        if plan.rooms is None or not plan.room_names:
            raise EvaluationError(f"{world.area or 'the area'}: the floor plan has no rooms (rooms.png); room goals "
                                  "need a scan with room labels")
        self.world = world
        self.graph = graph
        self.plan = plan
        self.entry_depth = float(entry_depth)
        self.door_radius = float(door_radius)
        self.res = float(plan.resolution)
        self.ids = {str(r["name"]): int(r["id"]) for r in graph["rooms"]}
        self.names = {v: k for k, v in self.ids.items()}
        self.types = {str(r["name"]): str(r["type"]) for r in graph["rooms"]}
        self.nb = neighbours(graph)
        self.valid = np.asarray(world.valid, bool)
        self.clearance = cv2.distanceTransform(plan.free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * self.res
        self._entry: dict = {}
        self._regions: dict[str, np.ndarray] = {}
        # the portals of each pair of rooms: door centres, else the opening's centre
        self.portals: dict[tuple[str, str], list[tuple[float, float]]] = {}
        for e in graph["edges"]:
            a, b = (str(v) for v in e["rooms"])
            pts = [tuple(graph["doors"][i]["center"]) for i in e["doors"]]
            if not pts and e.get("center") is not None:
                pts = [tuple(e["center"])]
            self.portals[(a, b)] = self.portals[(b, a)] = [(float(x), float(y)) for x, y in pts]

    # -- rooms -----------------------------------------------------------------------------
    def region(self, name: str) -> np.ndarray:
        m = self._regions.get(name)
        if m is None:
            m = self.valid & (self.plan.rooms == self.ids[name])
            self._regions[name] = m
        return m

    def room_at(self, x: float, y: float) -> str:
        """The room label of a position ("" outside every room: a doorway, a wall's thickness)."""
        rid = int(np.asarray(self.plan.room_at(np.array([x]), np.array([y]))).ravel()[0])
        return self.names.get(rid, "")

    def inside(self, name: str, x: float, y: float) -> bool:
        r, c = self.plan.world_to_pixel(np.array([x]), np.array([y]))
        r, c = int(r[0]), int(c[0])
        return bool(self.plan.in_bounds(r, c) and self.region(name)[r, c])

    def distance_to(self, name: str, x: float, y: float) -> float:
        """Geodesic from a position to the nearest cell of a room's region."""
        f = self.world.field(float(x), float(y))
        v = f[self.region(name)]
        return float(v.min()) if v.size else math.inf

    def room_point(self, name: str, x: float, y: float) -> tuple[float, float, float]:
        """(x, y, d0): the goal point of a point-goal agent and the geodesic to the region.

        The point is the region's cell nearest ``(x, y)`` geodesically among those at least the
        success distance (plus one cell) inside the region; d0 is to the region itself."""
        import cv2

        reg = self.region(name)
        f = self.world.field(float(x), float(y))
        d0 = float(f[reg].min()) if reg.any() else math.inf
        inner = cv2.distanceTransform(np.pad(reg, 1).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        deep = reg & (inner * self.res >= self.world.success_distance + self.res)
        cand = deep if deep.any() and np.isfinite(f[deep]).any() else reg
        ff = np.where(cand, f, np.inf)
        j = int(np.argmin(ff))
        r, c = divmod(j, ff.shape[1])
        px, py = self.plan.pixel_to_world(np.array([r]), np.array([c]))
        return float(px[0]), float(py[0]), d0

    # -- the route ---------------------------------------------------------------------------
    def route(self, start: str, goal: str) -> list[str] | None:
        from ..roomgraph import route_of

        return route_of(self.nb, start, goal)

    def entry_point(self, a: str, b: str, near: tuple[float, float] | None = None) -> tuple[float, float, tuple[float, float]]:
        """(x, y, portal): where the robot stands once through the portal from room ``a`` into
        room ``b``: the cell of ``b``'s region ``entry_depth`` (geodesically) beyond ``a``'s
        region near the portal, the most open one of those; the portal nearest ``near`` when
        several join the rooms."""
        portals = self.portals.get((a, b)) or []
        if not portals:
            raise EvaluationError(f"rooms {a!r} and {b!r} are not joined in the room graph")
        if near is not None and len(portals) > 1:
            portals = sorted(portals, key=lambda p: math.hypot(p[0] - near[0], p[1] - near[1]))
        p = portals[0]
        key = (a, b, p)
        if key not in self._entry:
            self._entry[key] = self._entry_point(a, b, p)
        x, y = self._entry[key]
        return x, y, p

    def threshold(self, a: str, b: str, portal: tuple[float, float]) -> tuple[float, float]:
        """Where the robot passes from room ``a`` into ``b`` through ``portal``: midway between
        the entry points of the two directions (a door's centre is its leaf's, which an open
        door puts half a metre into the room)."""
        key = (b, a, portal)
        if key not in self._entry:
            self._entry[key] = self._entry_point(b, a, portal)
        x1, y1 = self._entry[(a, b, portal)]
        x0, y0 = self._entry[key]
        return 0.5 * (x0 + x1), 0.5 * (y0 + y1)

    def _entry_point(self, a: str, b: str, p: tuple[float, float]) -> tuple[float, float]:
        plan = self.plan
        H, W = self.valid.shape
        half = int(math.ceil(2.5 / self.res))
        r, c = (int(v) for v in np.ravel(plan.world_to_pixel(np.array([p[0]]), np.array([p[1]]))))
        r0, r1, c0, c1 = max(0, r - half), min(H, r + half + 1), max(0, c - half), min(W, c + half + 1)
        ra, rb = self.region(a)[r0:r1, c0:c1], self.region(b)[r0:r1, c0:c1]
        free = self.valid[r0:r1, c0:c1]
        seeds = np.argwhere(ra)
        if len(seeds) and rb.any():
            g = grid_geodesic(free, seeds) * self.res
            depth = min(self.entry_depth, float(np.nanmax(np.where(rb & np.isfinite(g), g, np.nan))) if np.isfinite(g[rb]).any() else 0.0)
            cand = rb & np.isfinite(g) & (g >= depth - 1e-9)
            if cand.any():
                # nearest to that depth, then the most open (the middle of the doorway)
                score = np.where(cand, np.round(g / self.res) * 1e3 - self.clearance[r0:r1, c0:c1], np.inf)
                j = int(np.argmin(score))
                rr, cc = divmod(j, score.shape[1])
                x, y = plan.pixel_to_world(np.array([rr + r0]), np.array([cc + c0]))
                return float(x[0]), float(y[0])
        # no region of b near the portal: the view point of b nearest to it
        vps = next((r["view_points"] for r in self.graph["rooms"] if r["name"] == b), [])
        if not vps:
            raise EvaluationError(f"room {b!r} has no valid point (too small for the robot)")
        v = min(vps, key=lambda q: math.hypot(q[0] - p[0], q[1] - p[1]))
        return float(v[0]), float(v[1])

    # -- episodes ---------------------------------------------------------------------------
    def sample_episodes(self, n: int, seed: int, max_tries: int = 200, max_geodesic: float = math.inf) -> list[RoomEpisode]:
        """``n`` seeded episodes, as evenly as the graph allows over 1, 2 and 3+ doors: a random
        valid start in a room, a random goal room at that many doors, reachable within
        ``max_geodesic`` (the point-goal episodes' bound: on a large floor a room 16 doors and
        97 m away is beyond the expert's 500 steps)."""
        rng = np.random.default_rng(seed)
        main = largest_component(self.valid)
        rooms_px = self.plan.rooms
        # a start room drawn uniformly (a hallway is not more likely for being large), then a cell
        cells = {nm: np.argwhere(main & self.region(nm)) for nm in sorted(self.ids)}
        cells = {nm: c for nm, c in cells.items() if len(c)}
        if not cells:
            raise EvaluationError("no valid start position inside a room")
        start_rooms = sorted(cells)
        reach = {nm: bool((self.region(nm) & main).any()) for nm in self.ids}
        out: list[RoomEpisode] = []
        for k in range(n):
            want = k % len(DOOR_BINS)
            ep = None
            for t in range(max_tries):
                # after many misses, any door count (a graph without rooms 3 doors apart)
                bins = [want] if t < max_tries // 2 else list(range(len(DOOR_BINS)))
                room = start_rooms[int(rng.integers(len(start_rooms)))]
                s = cells[room][rng.integers(len(cells[room]))]
                sx, sy = self.plan.pixel_to_world(s[0], s[1])
                sroom = self.names[int(rooms_px[s[0], s[1]])]
                hops = self._hops(sroom)
                cand = sorted(nm for nm, h in hops.items() if h >= 1 and reach[nm] and min(h, 3) - 1 in bins)
                if not cand:
                    continue
                goal = cand[int(rng.integers(len(cand)))]
                gx, gy, d0 = self.room_point(goal, float(sx), float(sy))
                if not np.isfinite(d0) or d0 <= 0 or d0 > max_geodesic:
                    continue
                yaw = float(rng.uniform(-math.pi, math.pi))
                ep = RoomEpisode(k, float(sx), float(sy), yaw, sroom, goal, int(hops[goal]), gx, gy, d0)
                break
            if ep is None:
                raise EvaluationError(f"could not sample room-goal episode {k}: the room graph joins too few rooms")
            out.append(ep)
        return out

    def _hops(self, room: str) -> dict[str, int]:
        from ..roomgraph import _breadth_first

        return _breadth_first(self.nb, room)[1] if room in self.nb else {}

    # -- the planner's command ----------------------------------------------------------------
    def command(self, room: str, goal_room: str, portal, x: float, y: float, next_room: str | None) -> str:
        if room == goal_room:
            return "stop"
        hallway = self.types.get(room) == "hallway"
        if portal is not None and math.hypot(x - portal[0], y - portal[1]) <= self.door_radius:
            if not (hallway and next_room is not None and self.types.get(next_room) == "hallway"):
                return "cross_doorway"
        return "follow_hallway" if hallway else "traverse_room"


def segment_kind(types: dict[str, str], a: str, b: str) -> str:
    """What passing from room ``a`` into ``b`` is: exit (into a hallway), enter (from one),
    hallway (hallway to hallway) or room (room to room)."""
    ha, hb = types.get(a) == "hallway", types.get(b) == "hallway"
    return "hallway" if ha and hb else "exit" if hb else "enter" if ha else "room"


def room_goal_instructions(task: RoomTask, x: float, y: float, goal_room: str) -> dict:
    """The room-goal episode from ``(x, y)`` to ``goal_room`` as the room-graph planner runs it:
    the route, the goal room's point and the geodesic to the room, and the behaviour sequence
    (traverse / follow the hallway, cross the doorway into the next room at its entry point,
    ..., stop in the goal room) with a one-line text."""
    if goal_room not in task.ids:
        raise EvaluationError(f"room {goal_room!r} is not in the room graph (rooms: {', '.join(sorted(task.ids))})")
    start = task.room_at(x, y)
    gx, gy, d0 = task.room_point(goal_room, x, y)
    out: dict = {"start_room": start, "goal_room": goal_room, "room_point": [round(gx, 4), round(gy, 4)],
                 "geodesic_to_room_m": round(d0, 4) if math.isfinite(d0) else None}
    route = task.route(start, goal_room) if start else None
    out["route"], out["doors"] = route, (None if route is None else len(route) - 1)
    steps: list[dict] = []
    words: list[str] = []
    if route is not None:
        near = (x, y)
        for a, b in zip(route[:-1], route[1:]):
            hall = task.types.get(a) == "hallway"
            steps.append({"behavior": "follow_hallway" if hall else "traverse_room", "room": a})
            if not task.portals.get((a, b)):
                steps.append({"behavior": "cross_doorway", "from": a, "to": b, "kind": segment_kind(task.types, a, b)})
                words.append(f"{'follow' if hall else 'cross'} {a} into {b}")
                continue
            ex, ey, p = task.entry_point(a, b, near)
            tx, ty = task.threshold(a, b, p)
            kind = segment_kind(task.types, a, b)
            steps.append({"behavior": "cross_doorway", "from": a, "to": b, "kind": kind,
                          "doorway": [round(tx, 4), round(ty, 4)], "entry_point": [round(ex, 4), round(ey, 4)]})
            words.append({"exit": f"leave {a} for {b}", "enter": f"follow {a}, enter {b}",
                          "hallway": f"follow {a} into {b}", "room": f"go through {a} into {b}"}[kind])
            near = (ex, ey)
        steps.append({"behavior": "stop", "room": goal_room})
        words.append(f"stop in {goal_room}")
    out["instructions"] = steps
    out["text"] = "; ".join(words) if route is not None else f"no route from {start or 'here'} to {goal_room}"
    return out


class RoomGraphAgent(Policy):
    """The room-graph planner over a point-goal policy (see the module docstring)."""

    def __init__(self, inner: Policy, task_of, name: str | None = None):
        self.inner = inner
        self.task_of = task_of  # world -> RoomTask
        self.name = name or f"{inner.name}+rooms"
        self.needs_obs = inner.needs_obs
        self.modalities = inner.modalities

    def reset(self, world, episodes, seed):
        self.world = world
        self.task: RoomTask = self.task_of(world)
        self.room_episodes = list(episodes)
        self.state = []
        for e in self.room_episodes:
            route = self.task.route(e.start_room, e.goal_room) or [e.start_room, e.goal_room]
            st = {"route": route, "k": 0, "room": e.start_room}
            self._retarget(st, e, e.start_x, e.start_y)
            self.state.append(st)
        self.episodes = [Episode(e.episode_id, e.start_x, e.start_y, e.start_yaw, float(st["target"][0]),
                                 float(st["target"][1]), e.geodesic) for e, st in zip(self.room_episodes, self.state)]
        # the robot's map must hold every door of the route (not only the start and the first target)
        self.inner.map_extent = [self._route_points(e, st["route"]) for e, st in zip(self.room_episodes, self.state)]
        self.inner.reset(world, self.episodes, seed)
        self.commands: list[list[str]] = [[] for _ in self.room_episodes]

    def _route_points(self, e: RoomEpisode, route: list[str]) -> list[tuple[float, float]]:
        pts = [(e.start_x, e.start_y), (e.goal_x, e.goal_y)]
        for a, b in zip(route[:-1], route[1:]):
            pts += self.task.portals.get((a, b), [])
        return pts

    def _retarget(self, st: dict, e: RoomEpisode, x: float, y: float) -> None:
        route, k = st["route"], st["k"]
        if k + 1 >= len(route) or not self.task.portals.get((route[k], route[k + 1])):
            st["target"], st["portal"], st["next"] = (e.goal_x, e.goal_y), None, None
            return
        tx, ty, p = self.task.entry_point(route[k], route[k + 1], (x, y))
        st["target"], st["portal"], st["next"] = (tx, ty), self.task.threshold(route[k], route[k + 1], p), route[k + 1]

    def act(self, idx, poses, prev_action, obs):
        out_stop = np.zeros(len(idx), bool)
        for k, i in enumerate(idx):
            i = int(i)
            e, st = self.room_episodes[i], self.state[i]
            x, y = float(poses[k, 0]), float(poses[k, 1])
            room = self.task.room_at(x, y)
            route = st["route"]
            ahead = route[st["k"] + 1:]
            advance = None
            if room and room in ahead:
                # into the next room of the route (or one further on): on to its door. A room off
                # the route changes nothing: the low-level planner may pass through it on its way
                advance = st["k"] + 1 + ahead.index(room)
            elif st.pop("reached", False) and st["k"] + 2 < len(route):
                # at the entry point with the room label not the next room's: on to the next door
                advance = st["k"] + 1
            if room:
                st["room"] = room
            if advance is not None:
                st["k"] = advance
                self._retarget(st, e, x, y)
                self.inner.set_goal(i, st["target"])
            cmd = self.task.command(route[st["k"]], e.goal_room, st["portal"], x, y, st.get("next"))
            self.commands[i].append(cmd)
            out_stop[k] = room == e.goal_room
            if hasattr(self.inner, "set_command"):
                self.inner.set_command(i, COMMAND_ID["stop" if out_stop[k] else cmd])
        a = np.asarray(self.inner.act(idx, poses, prev_action, obs), np.int64).copy()
        # STOP is the room sensor's: in the goal room, and only there
        a[out_stop] = STOP
        for k in np.flatnonzero((a == STOP) & ~out_stop):
            self.state[int(idx[k])]["reached"] = True
            a[k] = TURN_LEFT
        return a


class PointGoalAgent(Policy):
    """A point-goal policy sent to the goal room's point; its own STOP (the goal sensor's)."""

    def __init__(self, inner: Policy, name: str | None = None):
        self.inner = inner
        self.name = name or inner.name
        self.needs_obs = inner.needs_obs
        self.modalities = inner.modalities

    def reset(self, world, episodes, seed):
        self.world = world
        self.room_episodes = list(episodes)
        self.episodes = [e.point_episode() for e in episodes]
        self.inner.reset(world, self.episodes, seed)

    def act(self, idx, poses, prev_action, obs):
        return self.inner.act(idx, poses, prev_action, obs)


def room_records(task: RoomTask, episodes: Sequence[RoomEpisode], rollout) -> list[dict]:
    """Room-goal measures of a rollout (its point-goal records are recomputed for the room)."""
    from .metrics import soft_spl, spl

    out = []
    for e, path, rec in zip(episodes, rollout.paths, rollout.records):
        x, y = float(path[-1][0]), float(path[-1][1])
        inside = task.inside(e.goal_room, x, y)
        succ = bool(rec["stop_called"] and inside)
        dT = 0.0 if inside else task.distance_to(e.goal_room, x, y)
        L = float(rec["path_length"])
        out.append({
            "episode_id": int(e.episode_id), "start_x": e.start_x, "start_y": e.start_y, "start_yaw": e.start_yaw,
            "start_room": e.start_room, "goal_room": e.goal_room, "goal_type": room_type(e.goal_room),
            "doors": int(e.doors), "door_bin": door_bin(e.doors), "goal_x": e.goal_x, "goal_y": e.goal_y,
            "geodesic_start": float(e.geodesic), "success": succ, "spl": float(spl(succ, e.geodesic, L)),
            "soft_spl": float(soft_spl(e.geodesic, dT, L)), "path_length": L, "final_geodesic": float(dT),
            "final_room": task.room_at(x, y), "collisions": int(rec["collisions"]), "steps": int(rec["steps"]),
            "stop_called": bool(rec["stop_called"]),
        })
    return out


def summarize_rooms(df) -> dict:
    """Success, SPL and SoftSPL per policy, overall and per door bin (1, 2, 3+)."""
    out = {}
    for pol, g in df.groupby("policy", sort=True):
        s = {"episodes": int(len(g)), "success": float(g["success"].mean()), "spl": float(g["spl"].mean()),
             "soft_spl": float(g["soft_spl"].mean()), "collisions": float(g["collisions"].mean()),
             "steps": float(g["steps"].mean()), "by_doors": {}}
        for b in DOOR_BINS:
            sub = g[g["door_bin"] == b]
            s["by_doors"][b] = {"episodes": int(len(sub)),
                                "success": float(sub["success"].mean()) if len(sub) else None,
                                "spl": float(sub["spl"].mean()) if len(sub) else None}
        out[str(pol)] = s
    return out
