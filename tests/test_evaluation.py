"""Closed-loop evaluation: PointNav metrics against hand-computed episodes, the expert in the loop,
fixed episodes per area, the floor-plan ray caster against analytic depth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from indoornav.actions import MOVE_FORWARD as F
from indoornav.actions import STOP, TURN_LEFT as L, TURN_RIGHT as R, ActionSpace
from indoornav.evaluation import (
    BASELINES,
    Episode,
    ExpertPolicyAdapter,
    ForwardOnlyPolicy,
    PlanRaycastRenderer,
    ScriptedPolicy,
    World,
    evaluate_area,
    simulate,
    soft_spl,
    spl,
    summarize,
    two_room_plan,
)
from indoornav.floorplan import FloorPlan
from indoornav.nav.policies import CollisionMemory, Policy

BACKENDS = [pytest.param(True, id="planning"), pytest.param(False, id="grid")]


def corridor_plan(res: float = 0.05) -> FloorPlan:
    """10 m x 1.6 m raster; free for x in [0.2, 9.8), y in [0.2, 1.4) (cell-centre test)."""
    H, W = int(round(1.6 / res)), int(round(10.0 / res))
    plan = FloorPlan(free=np.zeros((H, W), bool), resolution=res, origin=(0.0, 0.0))
    xs, ys = plan.pixel_to_world(*np.mgrid[0:H, 0:W])
    plan.free = (xs > 0.2) & (xs < 9.8) & (ys > 0.2) & (ys < 1.4)
    return plan


def test_spl_formulas_by_hand():
    assert spl([1, 1, 0], [2.0, 2.0, 2.0], [2.0, 3.0, 1.0]) == pytest.approx([1.0, 2 / 3, 0.0])
    # SoftSPL: progress 1 - dT/d0 times d0 / max(d0, L); never negative
    assert soft_spl([2.0, 2.0, 2.0], [0.0, 1.0, 5.0], [3.0, 1.0, 4.0]) == pytest.approx([2 / 3, 0.5, 0.0])


@pytest.mark.parametrize("use_planning", BACKENDS)
def test_hand_computed_episodes(use_planning):
    plan = corridor_plan()
    world = World(plan, radius=0.18, space=ActionSpace(0.25, 10.0), success_distance=0.2, margin=0.05,
                  use_planning=use_planning)
    sx, sy, gx, gy = 1.025, 0.825, 3.025, 0.825  # cell centres, 2 m apart along the corridor
    d0 = world.geodesic(sx, sy, gx, gy)
    assert d0 == pytest.approx(2.0, abs=1e-9)  # straight free corridor: geodesic = euclidean
    scripts = [
        [F] * 8 + [STOP],  # A: straight to the goal
        [F] * 10 + [L] * 18 + [F] * 2 + [STOP],  # B: overshoot 0.5 m, turn back
        [F] * 4 + [STOP],  # C: stops 1 m short
        [L] * 9 + [F] * 3 + [R] * 9 + [F] * 8 + [R] * 9 + [F] + [STOP],  # D: two collisions with the wall
        [L] * 600,  # E: never stops (max_steps)
    ]
    eps = [Episode(i, sx, sy, 0.0, gx, gy, d0) for i in range(len(scripts))]
    ro = simulate(world, eps, ScriptedPolicy(scripts), seed=0, max_steps=500)
    a, b, c, d, e = ro.records
    # A
    assert a["success"] and a["spl"] == pytest.approx(1.0) and a["soft_spl"] == pytest.approx(1.0)
    assert a["path_length"] == pytest.approx(2.0) and a["steps"] == 9 and a["collisions"] == 0
    # B: L = 3 m
    assert b["success"] and b["path_length"] == pytest.approx(3.0)
    assert b["spl"] == pytest.approx(2 / 3) and b["soft_spl"] == pytest.approx(2 / 3)
    assert b["final_euclidean"] == pytest.approx(0.0, abs=1e-9)
    # C: dT = 1 m, not a success
    assert not c["success"] and c["stop_called"] and c["spl"] == 0.0
    assert c["final_geodesic"] == pytest.approx(1.0, abs=1e-9)
    assert c["soft_spl"] == pytest.approx((1 - 1.0 / 2.0) * 2.0 / 2.0)
    # D: up 0.25 m (y = 1.075 valid), then y = 1.325 is within 0.23 m of the wall at y = 1.4
    assert d["collisions"] == 2 and d["success"]
    assert d["path_length"] == pytest.approx(2.5) and d["spl"] == pytest.approx(0.8)
    assert d["steps"] == 9 + 3 + 9 + 8 + 9 + 1 + 1
    # E: 500 steps, no STOP: failure, no progress
    assert e["steps"] == 500 and not e["stop_called"] and not e["success"]
    assert e["soft_spl"] == pytest.approx(0.0, abs=1e-9)
    # paths: every executed action is recorded and poses only change on non-collisions
    assert len(ro.actions[3]) == d["steps"] and len(ro.paths[3]) == d["steps"]


def test_forward_into_wall_counts_collisions():
    plan = corridor_plan()
    world = World(plan, 0.18, ActionSpace(), 0.2)
    ep = Episode(0, 9.0, 0.825, 0.0, 1.025, 0.825, world.geodesic(9.0, 0.825, 1.025, 0.825))
    ro = simulate(world, [ep], ForwardOnlyPolicy(), seed=0, max_steps=20)
    r = ro.records[0]
    # 9.0 -> 9.25 -> 9.5 is too close to the wall at x = 9.8 (needs 0.23 m): 2 moves, 18 collisions
    assert r["path_length"] == pytest.approx(0.25 * 2)
    assert r["collisions"] == 18 and r["steps"] == 20 and not r["success"]


@pytest.mark.parametrize("use_planning", BACKENDS)
def test_expert_succeeds_on_hand_built_map(use_planning):
    plan = two_room_plan(resolution=0.1)
    world = World(plan, 0.18, ActionSpace(), 0.2, area="T", use_planning=use_planning)
    eps = world.sample_episodes(12, seed=3, min_geodesic=1.0, max_geodesic=30.0)
    ro = simulate(world, eps, ExpertPolicyAdapter(), seed=0, max_steps=500)
    succ = np.mean([r["success"] for r in ro.records])
    assert succ >= 0.95
    assert np.mean([r["spl"] for r in ro.records]) >= 0.85
    assert sum(r["collisions"] for r in ro.records) == 0
    # some episodes must go through the doorway, or the map tests nothing
    assert any(plan.room_at(e.start_x, e.start_y) != plan.room_at(e.goal_x, e.goal_y) for e in eps)


def test_episodes_fixed_per_area_and_shared_by_policies():
    plan = two_room_plan(resolution=0.1)
    world = World(plan, 0.18, ActionSpace(), 0.2, area="T")
    pols = [BASELINES[b]() for b in ("expert", "random", "forward_only", "goal_follower")]
    df1, _ = evaluate_area(world, pols, seed=7, n_episodes=6, max_steps=150)
    world2 = World(plan, 0.18, ActionSpace(), 0.2, area="T")
    pols2 = [BASELINES[b]() for b in ("expert", "random", "forward_only", "goal_follower")]
    df2, _ = evaluate_area(world2, pols2, seed=7, n_episodes=6, max_steps=150)
    # The expert plans with OMPL RRT-Connect, whose random stream is seeded once per process
    # (the workflow runs each job in a fresh process, so its bytes repeat; tests/test_workflow.py):
    # within one process a second evaluation continues that stream, so compare the other policies.
    keep = df1.policy != "expert"
    assert df1[keep].reset_index(drop=True).equals(df2[df2.policy != "expert"].reset_index(drop=True))
    assert (df2[df2.policy == "expert"]["success"]).all() and (df1[df1.policy == "expert"]["success"]).all()
    starts = df1.groupby("policy")[["start_x", "start_y", "start_yaw", "goal_x", "goal_y"]].apply(lambda g: tuple(map(tuple, g.values)))
    assert len(set(starts)) == 1  # every policy met the same episodes
    s = summarize(df1)
    assert s["forward_only"]["success"] == 0.0  # never calls STOP
    assert s["expert"]["success"] >= s["random"]["success"]
    other = World(plan, 0.18, ActionSpace(), 0.2, area="U").sample_episodes(6, 123)
    assert [(e.start_x, e.goal_x) for e in other] != list(zip(df1.start_x[:6], df1.goal_x[:6]))


def test_raycast_depth_matches_geometry():
    from indoornav.rendering import CameraSpec

    plan = corridor_plan()
    cam = CameraSpec(33, 33, 90.0, 0.8)
    r = PlanRaycastRenderer(plan, cam, wall_height=2.6)
    d = r.render(np.array([[1.025, 0.825, 0.0], [9.0, 0.825, math.pi]]), ("depth",))["depth"]
    # centre pixel looks along the corridor: the far wall (busy cells start at x = 9.8) / near wall x = 0.2
    assert d[0, 16, 16] == pytest.approx(9.8 - 1.025, abs=0.03)
    assert d[1, 16, 16] == pytest.approx(9.0 - 0.2, abs=0.03)
    # bottom row centre sees the floor: z-depth = camera height / ((v - cy) / fy)
    b = (32 - cam.cy) / cam.fy
    assert d[0, 32, 16] == pytest.approx(0.8 / b, rel=1e-5)
    # the side walls are 0.575 m away (busy from y = 1.4): the leftmost column sees them first
    assert d[0, 16, 0] < 1.0


@pytest.mark.slow
def test_expert_succeeds_on_synthetic_area():
    """The expert through the closed-loop simulator on the exact floor plan of a synthetic office floor."""
    from indoornav.trajectories import synthetic_floorplan

    plan = synthetic_floorplan("Area_3", seed=42, resolution=0.1)
    world = World(plan, 0.18, ActionSpace(), 0.2, area="Area_3")
    eps = world.sample_episodes(10, seed=11, min_geodesic=2.0, max_geodesic=30.0)
    ro = simulate(world, eps, ExpertPolicyAdapter(), seed=0, max_steps=500)
    assert np.mean([r["success"] for r in ro.records]) >= 0.95
    assert np.mean([r["spl"] for r in ro.records]) >= 0.85
    assert sum(r["collisions"] for r in ro.records) == 0


class _AlwaysForward(Policy):
    """A stand-in network: prefers FORWARD, then TURN_LEFT (logits), never STOP; decoded with the
    networks' collision memory (indoornav.nav.policies.CollisionMemory) when ``aware``."""

    def __init__(self, name, aware):
        self.name, self.aware = name, aware

    def reset(self, world, episodes, seed):
        super().reset(world, episodes, seed)
        self.memory = CollisionMemory(len(episodes), world.space.turn_angle)

    def act(self, idx, poses, prev_action, obs):
        logits = np.array([-9.0, 2.0, 1.0, 0.0])
        out = []
        for k, i in enumerate(idx):
            self.memory.observe(int(i), poses[k], int(prev_action[k]))
            a = self.memory.decode(int(i), poses[k], F, logits) if self.aware else F
            self.memory.remember(int(i), poses[k])
            out.append(a)
        return np.array(out, np.int64)


def test_collision_aware_decoding_turns_away_from_a_blocked_heading():
    plan = corridor_plan()
    world = World(plan, 0.18, ActionSpace(), 0.2)
    # facing the side wall (+y) from the corridor centre line: forward is blocked after one step
    ep = Episode(0, 5.025, 0.825, math.pi / 2, 9.0, 0.825, world.geodesic(5.025, 0.825, 9.0, 0.825))
    plain = simulate(world, [ep], _AlwaysForward("plain", False), 0, max_steps=40).records[0]
    aware = simulate(world, [ep], _AlwaysForward("aware", True), 0, max_steps=40).records[0]
    assert plain["collisions"] == 39 and plain["path_length"] == pytest.approx(0.25)
    # aware: blocked once per heading it tries (90..150 deg), then turns on until forward is free
    assert aware["collisions"] <= 15 and aware["path_length"] >= 1.0
