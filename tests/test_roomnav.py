"""Room-goal navigation against the synthetic floor's true rooms and doors: the goal regions,
the room's point, the entry points of the room-graph planner, the episodes, the success rule,
the planner over the expert (every goal room reached, STOP nowhere else), the local targets of
the demonstrations and the behaviour-conditioned model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from indoornav.actions import BEHAVIOR_ID, STOP, ActionSpace
from indoornav.nav.policies import ExpertPolicyAdapter, Policy, RandomPolicy
from indoornav.nav.roomnav import COMMANDS, DOOR_BINS, RoomGraphAgent, RoomTask, door_bin, room_records
from indoornav.nav.sim import Rollout, simulate
from indoornav.nav.world import World
from indoornav.roomgraph import room_graph
from indoornav.scenes.synthetic import generate_area
from indoornav.trajectories import synthetic_floorplan

RADIUS = 0.18


@pytest.fixture(scope="module")
def floor():
    """The exact floor plan of synthetic Area_1 (seed 42), its World, room graph and truth."""
    plan = synthetic_floorplan("Area_1", 42)
    world = World(plan, RADIUS, ActionSpace(), 0.2, area="Area_1")
    task = RoomTask(world, room_graph(plan, RADIUS))
    return {"plan": plan, "world": world, "task": task, "area": generate_area("Area_1", 42)}


def _rects(area, name):
    return [r for r, n in area.floor_rects if n == name]


def _in_rect(x, y, rects, pad=0.0):
    return any(x0 + pad <= x <= x1 - pad and y0 + pad <= y <= y1 - pad for x0, y0, x1, y1 in rects)


def test_entry_points_lie_in_the_true_room_beyond_the_true_door(floor):
    task, area = floor["task"], floor["area"]
    assert area.doors, "the area has no doors: the test checks nothing"
    checked = 0
    for d in area.doors:
        a, b = d.rooms
        if a not in task.ids or b not in task.ids:
            continue
        for src, dst in ((a, b), (b, a)):
            x, y, portal = task.entry_point(src, dst, d.center)
            assert _in_rect(x, y, _rects(area, dst), pad=RADIUS), (src, dst, (x, y))
            assert math.hypot(x - d.center[0], y - d.center[1]) <= 1.6, (src, dst, (x, y), d.center)
            assert task.room_at(x, y) == dst and task.inside(dst, x, y)
            checked += 1
    assert checked >= 10


def test_room_point_is_inside_the_room_and_d0_is_the_nearest_cell(floor):
    task, world, area = floor["task"], floor["world"], floor["area"]
    eps = task.sample_episodes(9, 11)
    for e in eps:
        assert _in_rect(e.goal_x, e.goal_y, _rects(area, e.goal_room))
        assert task.inside(e.goal_room, e.goal_x, e.goal_y)
        # the point is at least the success distance inside: STOP within it is inside too
        for ang in np.linspace(0, 2 * math.pi, 16, endpoint=False):
            px, py = e.goal_x + 0.19 * math.cos(ang), e.goal_y + 0.19 * math.sin(ang)
            assert task.inside(e.goal_room, px, py)
        # d0 to the region: no longer than to the point, and no cell of the region is nearer
        assert e.geodesic <= world.geodesic(e.start_x, e.start_y, e.goal_x, e.goal_y) + 0.1
        f = world.field(e.start_x, e.start_y)
        assert e.geodesic == pytest.approx(float(f[task.region(e.goal_room)].min()))
        assert _in_rect(e.start_x, e.start_y, _rects(area, e.start_room))


def test_episodes_are_seeded_and_spread_over_door_counts(floor):
    task = floor["task"]
    a, b = task.sample_episodes(12, 5), task.sample_episodes(12, 5)
    assert a == b
    assert a != task.sample_episodes(12, 6)
    bins = [door_bin(e.doors) for e in a]
    assert {k: bins.count(k) for k in DOOR_BINS} == {"1": 4, "2": 4, "3+": 4}
    for e in a:
        route = task.route(e.start_room, e.goal_room)
        assert route[0] == e.start_room and route[-1] == e.goal_room and len(route) - 1 == e.doors
        for r, q in zip(route[:-1], route[1:]):
            assert q in task.nb[r]


def test_success_is_stop_inside_the_goal_room(floor):
    task = floor["task"]
    e = task.sample_episodes(1, 3)[0]
    inside = np.array([[e.start_x, e.start_y, 0.0], [e.goal_x, e.goal_y, 0.0]])
    outside = np.array([[e.start_x, e.start_y, 0.0]] * 2)
    L = e.geodesic * 1.25

    def rec(stop):
        return {"stop_called": stop, "path_length": L, "collisions": 0, "steps": 10}

    ro = Rollout([rec(True), rec(False), rec(True)], [inside, inside, outside], [np.zeros(1)] * 3)
    got = room_records(task, [e, e, e], ro)
    assert [g["success"] for g in got] == [True, False, False]
    assert got[0]["spl"] == pytest.approx(1 / 1.25)
    assert got[1]["spl"] == 0.0 and got[1]["soft_spl"] == pytest.approx(1 / 1.25)  # at the room, no STOP
    assert got[2]["final_geodesic"] == pytest.approx(e.geodesic, abs=0.1) and got[2]["soft_spl"] == pytest.approx(0.0, abs=0.01)


class _CountingRandom(RandomPolicy):
    name = "random"
    stops = 0

    def act(self, idx, poses, prev_action, obs):
        a = super().act(idx, poses, prev_action, obs)
        _CountingRandom.stops += int((np.asarray(a) == STOP).sum())
        return a


def test_room_graph_planner_over_the_expert_reaches_every_goal_room_and_stops_only_there(floor):
    task, world = floor["task"], floor["world"]
    eps = task.sample_episodes(6, 21, max_geodesic=30.0)
    assert max(e.geodesic for e in eps) <= 30.0
    agent = RoomGraphAgent(ExpertPolicyAdapter(), lambda w: task)
    ro = simulate(world, eps, agent, 1, None, 600)
    recs = room_records(task, eps, ro)
    assert all(r["success"] for r in recs), [(r["start_room"], r["goal_room"], r["final_room"]) for r in recs]
    # the route's doors were taken in order and the commands are the planner's vocabulary
    for st, cmds, e in zip(agent.state, agent.commands, eps):
        assert st["k"] == len(st["route"]) - 1 and st["route"][-1] == e.goal_room
        assert set(cmds) <= set(COMMANDS) and cmds[-1] == "stop"
    # a policy that calls STOP anywhere: under the planner, STOP only in the goal room
    rnd = RoomGraphAgent(_CountingRandom(), lambda w: task)
    _CountingRandom.stops = 0
    ro = simulate(world, eps, rnd, 2, None, 200)
    assert _CountingRandom.stops > 0
    for e, p, rec in zip(eps, ro.paths, ro.records):
        if rec["stop_called"]:
            assert task.room_at(float(p[-1][0]), float(p[-1][1])) == e.goal_room


def test_local_targets_follow_the_path_through_its_rooms(floor):
    """The demonstration's goal at each step is the entry point of the next room the path
    enters (the path's goal in its last room), and the command is the step's behaviour."""
    from indoornav.nav.policies import point_goal
    from indoornav.nav.training import _local_targets

    task, world = floor["task"], floor["world"]
    e = next(e for e in task.sample_episodes(6, 21, max_geodesic=30.0) if e.doors >= 2)
    ro = simulate(world, [e], RoomGraphAgent(ExpertPolicyAdapter(), lambda w: task), 4, None, 600)
    actions = np.asarray(ro.actions[0])
    poses = np.asarray(ro.paths[0][: len(actions)])  # the pose of each step (STOP adds none)
    goal = (float(poses[-1, 0]), float(poses[-1, 1]))
    behaviors = np.full(len(poses), BEHAVIOR_ID["traverse_room"])
    behaviors[0] = BEHAVIOR_ID["turn_in_place"]
    local, cmd = _local_targets(task, poses, behaviors, goal)
    tx = poses[:, 0] + local[:, 0] * np.cos(poses[:, 2] + local[:, 1])
    ty = poses[:, 1] + local[:, 0] * np.sin(poses[:, 2] + local[:, 1])
    rooms = [task.room_at(float(x), float(y)) for x, y in poses[:, :2]]
    seq = [r for k, r in enumerate(rooms) if r and (k == 0 or r != next((q for q in reversed(rooms[:k]) if q), None))]
    assert len(seq) >= 3, seq  # two doors at least
    last = max(k for k, r in enumerate(rooms) if r == seq[-2])
    for k in range(last + 1):
        r = rooms[k] or next(q for q in reversed(rooms[:k]) if q)
        nxt = seq[seq.index(r) + 1]
        assert task.room_at(float(tx[k]), float(ty[k])) == nxt, (k, r, nxt)
    assert np.allclose(tx[-1], goal[0]) and np.allclose(ty[-1], goal[1])
    assert cmd[0] == COMMANDS.index("traverse_room") or cmd[0] == COMMANDS.index("follow_hallway")
    assert set(cmd.tolist()) <= set(range(len(COMMANDS)))
    rho, _ = point_goal(poses[:, 0], poses[:, 1], poses[:, 2], tx, ty)
    assert np.allclose(rho, local[:, 0])


def test_the_behaviour_model_reads_its_command():
    import torch

    from indoornav.learning import LearningError
    from indoornav.nav.models import build_model, to_batch
    from indoornav.nav.training import model_config

    mc = model_config({"type": "map_gru", "condition": "behavior", "map_encoder_channels": [8], "hidden": 16})
    assert "command" in mc["inputs"]
    mc["map_channels"], mc["map_size"] = 8, 32
    torch.manual_seed(0)
    model = build_model(mc)
    rng = np.random.default_rng(0)
    arrs = {"goal": rng.random((2, 1, 2)), "prev_action": np.zeros((2, 1), np.int64),
            "egomap": rng.integers(0, 255, (2, 1, 8, 32, 32)).astype(np.uint8), "subgoal": rng.random((2, 1, 2)),
            "plan_action": np.zeros((2, 1), np.int64), "command": np.array([[0], [2]])}
    a, _, _ = model(to_batch(arrs, mc))
    arrs["command"] = np.array([[3], [2]])
    b, _, _ = model(to_batch(arrs, mc))
    assert not torch.allclose(a[0], b[0]) and torch.allclose(a[1], b[1])
    with pytest.raises(LearningError, match="condition"):
        model_config({"type": "map_gru", "condition": "rooms"})


def test_room_goal_config_errors_name_the_key():
    from indoornav.config import ConfigError, load_config_files

    import yaml
    import tempfile
    from pathlib import Path

    base = {"evaluation": {"rooms": {"policies": ["expert", "map_gru_x"]}}}
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "c.yaml"
        f.write_text(yaml.safe_dump(base))
        with pytest.raises(ConfigError, match=r"evaluation\.rooms\.policies.*map_gru_x"):
            load_config_files(["config/config.yaml", f])
        f.write_text(yaml.safe_dump({"evaluation": {"rooms": {"policies": ["behavior_gru"]}}}))
        with pytest.raises(ConfigError, match=r"behavior_gru\+rooms"):
            load_config_files(["config/config.yaml", f])
        f.write_text(yaml.safe_dump({"default_models": ["behavior_gru"]}))
        with pytest.raises(ConfigError, match="default_models"):
            load_config_files(["config/config.yaml", f])
