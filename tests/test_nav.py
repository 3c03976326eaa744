"""The navigation package: the one expert, the online map, recurrent policies, the STOP rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from indoornav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, ActionSpace, apply_action
from indoornav.evaluation import (
    ExpertPolicyAdapter,
    PlanRaycastRenderer,
    World,
    grid_geodesic,
    simulate,
    two_room_plan,
)
from indoornav.learning import depth_to_mm
from indoornav.nav.expert import PathExpert
from indoornav.nav.mapping import EgoMap, GridGraph, MapSpec
from indoornav.nav.policies import MappingAgent, RecurrentNetPolicy
from indoornav.nav.sequences import Sequences, train_sequences
from indoornav.nav.training import add_maps, learning_config, model_config, samples_to_sequences
from indoornav.planning import PathPlanner, PlannerParams, seed_ompl
from indoornav.rendering import CameraSpec
from indoornav.trajectories import rollout_path

SPACE = ActionSpace(0.25, 10.0)
CAM = CameraSpec(32, 32, 90.0, 0.8)


@pytest.fixture(scope="module")
def world():
    seed_ompl(11)
    return World(two_room_plan(), 0.18, SPACE, 0.2, area="two")


@pytest.fixture(scope="module")
def renderer(world):
    return PlanRaycastRenderer(world.plan, CAM)


def test_expert_relabels_its_own_demonstrations(world):
    """Relabelling the poses of a rolled-out demonstration with the expert on the same plan
    gives the demonstrated action (ties counted) at >= 0.98 of the poses; float32 storage too."""
    cm = world.cmap
    planner = PathPlanner(cm, PlannerParams())
    eps = world.sample_episodes(12, 5, 2.0, 30.0)
    n = agree = 0
    for e in eps:
        res = planner.plan((e.start_x, e.start_y), (e.goal_x, e.goal_y))
        assert res.status == "ok"
        ro = rollout_path(cm, res.path, e.start_yaw, SPACE, 0.2, 0.6)
        assert ro.status == "ok" and ro.actions[-1] == STOP
        ex = PathExpert(cm, res.path[-1], SPACE, 0.2, 0.6, path=res.path)
        for p, a in zip(ro.poses.astype(np.float32).astype(np.float64), ro.actions):
            n += 1
            agree += bool(ex.action_set(*p)[int(a)])
    assert n > 300 and agree / n >= 0.98


def test_expert_replans_from_states_off_its_plan(world):
    """From a state far off its plan the expert replans with the planner and still reaches the goal."""
    eps = world.sample_episodes(6, 8, 2.0, 30.0)
    for e in eps:
        ex = world.expert((e.goal_x, e.goal_y), (e.start_x, e.start_y))
        # drop the robot somewhere else in the free space, then follow the expert
        x, y = world.plan.pixel_to_world(*np.argwhere(world.valid)[len(np.argwhere(world.valid)) // 3])
        x, y, yaw = float(x), float(y), 0.3
        for _ in range(600):
            a = ex.act(x, y, yaw)
            if a == STOP:
                break
            nx, ny, nyaw = apply_action(x, y, yaw, a, SPACE)
            assert a != MOVE_FORWARD or world.motion_valid(x, y, nx, ny)
            x, y, yaw = nx, ny, nyaw
        assert a == STOP and math.hypot(x - e.goal_x, y - e.goal_y) <= 0.2


def test_grid_graph_matches_reference_geodesic():
    rng = np.random.default_rng(0)
    free = rng.random((40, 50)) > 0.25
    free[20, 25] = True
    ref = grid_geodesic(free, np.array([[20, 25]])) * 0.1
    d = GridGraph(free.shape, 0.1).distances(free, 20 * 50 + 25)
    fin = np.isfinite(ref)
    assert np.array_equal(fin, np.isfinite(d))
    assert np.allclose(d[fin], ref[fin], atol=1e-9)


def test_egomap_occupancy_and_crops_against_geometry(world, renderer):
    """Depth back-projected into the map lands on the true walls; the crop puts what is ahead up."""
    import cv2

    plan = world.plan
    m = EgoMap(MapSpec(), (2.0, 3.0), (6.0, 3.0), CAM)
    for yaw in np.linspace(0, 2 * math.pi, 16, endpoint=False):
        d = renderer.render(np.array([[2.0, 3.0, yaw]]))["depth"][0]
        m.integrate(depth_to_mm(d), (2.0, 3.0, yaw))
    rr, cc = np.nonzero(m.occupied)
    assert len(rr) > 50
    xs, ys = m.x0 + (cc + 0.5) * 0.1, m.y1 - (rr + 0.5) * 0.1
    pr, pc = plan.world_to_pixel(xs, ys)
    dist = cv2.distanceTransform(plan.free.astype(np.uint8), cv2.DIST_L2, 5) * plan.resolution
    assert np.median(dist[pr, pc]) <= 0.05 and dist[pr, pc].max() <= 0.15  # within a map cell of a wall
    # facing +x, along the centre column of the 0.4 m crop (centre row 15.5): the dividing wall
    # (x = 4 m, 2 m ahead: 5 cells up), the far outer wall (5.8 m: 14.5 up), the wall behind (1.8 m: 4.5 down)
    f = m.features((2.0, 3.0, 0.0))
    rows = set(np.nonzero(f[4][:, 14:18].astype(bool).any(axis=1))[0].tolist())
    assert rows & {10, 11} and rows & {0, 1} and rows & {19, 20} and not rows & set(range(13, 19))
    goal = np.argwhere(f[6] > 0).mean(axis=0)  # goal 4 m ahead: 10 coarse cells up the centre column
    assert abs(goal[0] - (15.5 - 10)) <= 1 and abs(goal[1] - 15.5) <= 1
    f2 = m.features((2.0, 3.0, math.pi / 2))  # facing +y the goal is to the right
    goal2 = np.argwhere(f2[6] > 0).mean(axis=0)
    assert abs(goal2[0] - 15.5) <= 1 and abs(goal2[1] - (15.5 + 10)) <= 1


def test_cost_to_go_on_a_known_map_is_the_geodesic(world, renderer):
    """Once the walls are seen, the map's cost-to-go from the start is within 10% of the true geodesic."""
    m = EgoMap(MapSpec(), (2.0, 3.0), (6.0, 1.5), CAM)
    for x in (1.0, 2.0, 3.0):
        for yaw in np.linspace(0, 2 * math.pi, 16, endpoint=False):
            d = renderer.render(np.array([[x, 3.0, yaw]]))["depth"][0]
            m.integrate(depth_to_mm(d), (x, 3.0, yaw))
    v = m.value_at(2.0, 3.0)
    g = world.geodesic(2.0, 3.0, 6.0, 1.5)
    assert abs(v - g) <= 0.1 * g


def test_planner_relaxes_the_inflation_through_a_narrow_door():
    """A 0.9 m doorway with a stray point in its middle (a door leaf's edge, scan noise) is
    closed by the full inflation but planned through with less; with the door shut the goal
    stays unreachable at every level (hard inflation: ``inflation_cost`` 0)."""
    spec = MapSpec(radius=0.23, inflation_cost=0.0)
    m = EgoMap(spec, (1.0, 1.0), (5.0, 1.0), CAM)
    r, c = m.cell_of(np.array([3.0]), np.array([1.0]))
    wall_c = int(c[0])
    rows = np.arange(m.shape[0])
    door = np.abs(rows - int(r[0])) <= 4  # 9 cells = 0.9 m
    m.occupied[~door, wall_c] = True
    m.occupied[int(r[0]), wall_c] = True
    m._version += 1
    assert not np.isfinite(m._plan(0, m.cell_of(1.0, 1.0))[m.cell_of(1.0, 1.0)])  # closed at full inflation
    v = m.value_at(1.0, 1.0)
    assert m.level > 0 and abs(v - 4.0) <= 0.5  # relaxed: straight through the doorway
    dist, bearing = m.subgoal((1.0, 1.0, 0.0))
    assert abs(bearing) < 0.3 and dist >= 0.6
    m.occupied[:, wall_c] = True  # the door shut
    m._version += 1
    assert not np.isfinite(m.cost_to_go((1.0, 1.0), force=True)[m.cell_of(1.0, 1.0)])
    assert m.level == len(m.levels()) - 1


def _doorway_map(spec, stray=True):
    m = EgoMap(spec, (1.0, 1.0), (5.0, 1.0), CAM)
    r, c = m.cell_of(np.array([3.0]), np.array([1.0]))
    rows = np.arange(m.shape[0])
    door = np.abs(rows - int(r[0])) <= 4  # 9 cells = 0.9 m
    m.occupied[~door, int(c[0])] = True
    if stray:
        m.occupied[int(r[0]), int(c[0])] = True
    m._version += 1
    return m, int(r[0]), int(c[0])


def test_soft_inflation_passes_a_narrowed_doorway_at_a_price_and_bumps_stay_hard():
    """Soft inflation (the default): the doorway with a stray point is planned through at the
    full map (level 0), dearer than the open doorway by the cells within the radius; a bump in
    the doorway is inflated by the whole radius: what is left of the doorway is dearer still."""
    spec = MapSpec(radius=0.23, inflation_cost=10.0)
    narrowed, _, _ = _doorway_map(spec)
    v = narrowed.value_at(1.0, 1.0)
    assert narrowed.level == 0 and 4.0 <= v <= 4.0 + 10.0 * 0.8
    open_, _, _ = _doorway_map(spec, stray=False)
    v_open = open_.value_at(1.0, 1.0)
    assert open_.level == 0 and abs(v_open - 4.0) <= 0.5 and v_open < v
    dist, bearing = narrowed.subgoal((1.0, 1.0, 0.0))
    assert abs(bearing) < 0.3 and dist >= 0.6  # straight at the doorway, not along the wall
    bumped, r, c = _doorway_map(spec, stray=False)
    bumped.collision((bumped.x0 + (c - 3.5) * 0.1 - 0.115, bumped.y1 - (r + 0.5) * 0.1, 0.0), 0.25)
    assert bumped.bumps.any()
    bumped._cost = None
    v_bump = bumped.value_at(1.0, 1.0)
    assert v_bump > v_open + 2.0, (v_bump, v_open)


def test_model_target_is_validated():
    from indoornav.learning import LearningError

    assert model_config({"type": "map_gru"})["target"] == "subgoal"
    assert model_config({"type": "cnn_gru"})["target"] == "goal"
    assert model_config({"type": "map_gru", "target": "goal"})["target"] == "goal"
    with pytest.raises(LearningError, match=r"models.m.target = subgoal needs type map_gru"):
        model_config({"type": "cnn_gru", "target": "subgoal"}, "models.m")
    with pytest.raises(LearningError, match=r"models.m.target = 'waypoint'"):
        model_config({"type": "map_gru", "target": "waypoint"}, "models.m")


def test_a_bump_marks_one_cell_not_the_doorway():
    m = EgoMap(MapSpec(), (1.0, 1.0), (5.0, 1.0), CAM)
    m.collision((2.5, 1.0, 0.0), 0.25)
    assert m.bumps.sum() == 1 and not m.occupied.any()
    r, c = np.argwhere(m.bumps)[0]
    assert abs(m.x0 + (c + 0.5) * 0.1 - (2.5 + 0.25 + 0.115)) <= 0.1
    assert np.isfinite(m.value_at(1.0, 1.0))  # one cell does not cut the way


def test_subgoal_labels_follow_the_short_term_goal(world):
    """The one expert aimed at a short-term goal: FORWARD toward a goal ahead, a turn toward one
    behind or to the side, STOP kept where the point-goal expert stops; turning round the
    divider it does not see (the straight line through the wall is not taken)."""
    from indoornav.nav.training import subgoal_labels

    poses = np.array([[2.0, 3.0, 0.0], [2.0, 3.0, 0.0], [2.0, 3.0, 0.0], [2.0, 3.0, 0.0]])
    sub = np.array([[1.5, 0.0], [1.5, math.pi], [1.5, 1.2], [1.5, 0.0]])
    stop = np.array([False, False, False, True])
    act, ties = subgoal_labels(world.cmap, poses, sub, stop, SPACE)
    assert list(act) == [MOVE_FORWARD, act[1], TURN_LEFT, STOP]
    assert act[1] in (TURN_LEFT, TURN_RIGHT) and ties[np.arange(4), act].all()
    # facing the divider at x = 4 m off the doorway, a subgoal beyond it: no FORWARD into the wall
    a, _ = subgoal_labels(world.cmap, np.array([[3.55, 1.0, 0.0]]), np.array([[1.5, 0.0]]), np.array([False]), SPACE)
    assert a[0] != MOVE_FORWARD


def test_simulate_labels_and_mixes_with_a_given_labeller(world, renderer):
    """DAgger's labeller replaces the point-goal expert: its labels are stored and, with beta 1,
    its actions are the ones executed."""
    eps = world.sample_episodes(2, 3, 2.0, 30.0)
    calls = []

    def labeler(idx, poses):
        calls.append(len(idx))
        a = np.full(len(idx), TURN_LEFT, np.int64)
        m = np.zeros((len(idx), 4), bool)
        m[:, TURN_LEFT] = True
        return a, m

    ro = simulate(world, eps, MappingAgent(CAM, {"radius": 0.18}), 0, renderer, 12, label_expert=True, beta=1.0,
                  labeler=labeler)
    assert sum(calls) == len(ro.samples["action"]) == 24
    assert (ro.samples["action"] == TURN_LEFT).all() and ro.samples["ties"][:, TURN_LEFT].all()
    assert all((a == TURN_LEFT).all() for a in ro.actions)


def test_classical_mapping_agent_reaches_goals_through_the_door(world, renderer):
    eps = world.sample_episodes(6, 21, 3.0, 30.0)
    ro = simulate(world, eps, MappingAgent(CAM, {"radius": 0.18}), 0, renderer, 300)
    assert np.mean([r["success"] for r in ro.records]) >= 5 / 6


def _expert_sequences(world, renderer, n, seed, mcfg):
    eps = world.sample_episodes(n, seed, 2.0, 30.0)
    ro = simulate(world, eps, ExpertPolicyAdapter(), 0, renderer, 300, label_expert=True, beta=1.0,
                  record_modalities=("depth",))
    seqs = samples_to_sequences(ro.samples, "two", "expert")
    if "egomap" in mcfg["inputs"]:
        add_maps(seqs, MapSpec.from_config(mcfg, {"radius": 0.18}), CAM)
    return seqs, eps


@pytest.mark.parametrize("typ", ["cnn_gru", "map_gru"])
def test_recurrent_policy_overfits_and_replays_its_episodes(world, renderer, tmp_path, typ):
    """A tiny set is fitted (>= 0.95 of steps in the tie set) and, in closed loop, the fitted
    policy reaches the goals of its training episodes."""
    mcfg = model_config({"type": typ, "hidden": 64, "encoder_channels": [8, 16], "map_encoder_channels": [16, 32]})
    seqs, eps = _expert_sequences(world, renderer, 3, 31, mcfg)
    lcfg = learning_config({"epochs": 120, "val_fraction": 0.0, "lr": 3e-3, "batch_episodes": 3, "num_threads": 1})
    ck = train_sequences(seqs, tmp_path, mcfg, lcfg, 0)
    assert ck["metrics"][-1]["train_acc"] >= 0.95
    pol = RecurrentNetPolicy(ck, "net", "cpu", camera=CAM, robot={"radius": 0.18})
    ro = simulate(world, eps, pol, 0, renderer, 300)
    assert sum(r["success"] for r in ro.records) >= 2


def test_goal_sensor_stop_rule(world, renderer, tmp_path):
    """With STOP by the goal sensor a network stops exactly when the point goal is within the
    success distance, whatever its weights; with its own STOP it may stop anywhere."""
    mcfg = model_config({"type": "cnn_gru", "hidden": 16, "encoder_channels": [4]})
    seqs, eps = _expert_sequences(world, renderer, 2, 41, mcfg)
    ck = train_sequences(seqs, tmp_path, mcfg, learning_config({"epochs": 1, "val_fraction": 0.0, "num_threads": 1}), 0)
    import torch

    for k, v in ck["model_state"].items():  # make STOP the network's favourite
        if k == "action_head.bias":
            v[:] = torch.tensor([50.0, 0.0, 0.0, 0.0])
    pol = RecurrentNetPolicy(ck, "net", "cpu")
    pol.reset(world, eps, 0)
    gx, gy = eps[0].goal_x, eps[0].goal_y
    for d, expect_stop in ((0.5, False), (0.25, False), (0.21, False), (0.19, True), (0.05, True)):
        pose = np.array([[gx - d, gy, 0.0]])
        depth = depth_to_mm(renderer.render(pose)["depth"])
        a = pol.act(np.array([0]), pose, np.array([MOVE_FORWARD]), {"depth": depth})[0]
        assert (a == STOP) == expect_stop, (d, a)
        assert a in (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT)
    learned = RecurrentNetPolicy(ck, "net", "cpu", stop="learned")
    learned.reset(world, eps, 0)
    pose = np.array([[gx - 2.0, gy, 0.0]])
    depth = depth_to_mm(renderer.render(pose)["depth"])
    assert learned.act(np.array([0]), pose, np.array([-1]), {"depth": depth})[0] == STOP


def test_sequences_select_and_concatenate_roundtrip(world, renderer):
    mcfg = model_config({"type": "cnn_gru"})
    seqs, _ = _expert_sequences(world, renderer, 3, 51, mcfg)
    parts = [seqs.select([i]) for i in range(seqs.n_episodes)]
    back = Sequences.concatenate(parts)
    assert back.content_hash() == seqs.content_hash()
    assert len(back) == sum(len(p) for p in parts)


def test_no_turn_back_breaks_the_left_right_limit_cycle(world, renderer, tmp_path):
    """A network that always prefers to undo its last turn stays on its start pose for the whole
    episode (a left-right limit cycle); with ``no_turn_back`` (the default) it never takes a turn
    opposite to the one just made, and so leaves the start."""
    import torch

    mcfg = model_config({"type": "cnn_gru", "hidden": 16, "encoder_channels": [4]})
    seqs, eps = _expert_sequences(world, renderer, 1, 43, mcfg)
    ck = train_sequences(seqs, tmp_path, mcfg, learning_config({"epochs": 1, "val_fraction": 0.0, "num_threads": 1}), 0)

    class UndoLastTurn(torch.nn.Module):
        """Logits: the turn opposite to the previous action first, FORWARD second."""

        def forward(self, batch, h):
            pa = batch["prev_action"]
            la = torch.zeros(pa.shape + (4,))
            la[..., MOVE_FORWARD] = 1.0
            la[..., TURN_RIGHT] = torch.where(pa == TURN_LEFT, 5.0, 0.0)
            la[..., TURN_LEFT] = torch.where(pa == TURN_LEFT, 0.0, 5.0)
            return la, None, h

    lengths = {}
    for rule in (True, False):
        pol = RecurrentNetPolicy(ck, "net", "cpu", no_turn_back=rule)
        pol.model = UndoLastTurn()
        ro = simulate(world, eps, pol, 0, renderer, 60)
        a = ro.actions[0]
        reversals = int(np.sum(((a[:-1] == TURN_LEFT) & (a[1:] == TURN_RIGHT)) | ((a[:-1] == TURN_RIGHT) & (a[1:] == TURN_LEFT))))
        lengths[rule] = ro.records[0]["path_length"]
        if rule:
            assert reversals == 0
        else:
            assert reversals >= 50  # L R L R ... from the first step on
    assert lengths[False] == 0.0 and lengths[True] > 1.0
