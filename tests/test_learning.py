"""Imitation learning: observations, the frames loader, splits, class weights, overfitting a tiny
set, checkpoint reload, and resume-after-SIGKILL reproducing an uninterrupted run."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from indoornav.actions import BEHAVIORS, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, ActionSpace, apply_action
from indoornav.evaluation import PlanRaycastRenderer, World, two_room_plan
from indoornav.artifacts import write_parquet_atomic, write_png_atomic
from indoornav.learning import (
    IGNORE,
    FrameDataset,
    LearnedPolicy,
    LearningError,
    class_weights,
    depth_to_mm,
    finish_outputs,
    load_checkpoint,
    load_frames,
    point_goal,
    split_by_path,
    train_policy,
    train_stage,
)

TINY = {"encoder_channels": [8, 16], "hidden": 32, "modalities": ["depth"], "aux_weight": 0.2}
FAST = {"val_fraction": 0.25, "batch_size": 16, "lr": 3e-3, "num_threads": 1, "device": "cpu"}


def test_point_goal_by_hand():
    # robot at (1, 1) facing +y; goal at (1, 3): straight ahead, 2 m
    rho, phi = point_goal(1.0, 1.0, math.pi / 2, 1.0, 3.0)
    assert rho == pytest.approx(2.0) and phi == pytest.approx(0.0, abs=1e-12)
    # goal at (0, 1): to the robot's left (counter-clockwise), 1 m
    rho, phi = point_goal(1.0, 1.0, math.pi / 2, 0.0, 1.0)
    assert rho == pytest.approx(1.0) and phi == pytest.approx(math.pi / 2)
    # goal behind: |phi| = pi
    rho, phi = point_goal(0.0, 0.0, 0.0, -1.0, 0.0)
    assert abs(phi) == pytest.approx(math.pi)


def test_class_weights_inverse_frequency():
    y = np.array([1] * 6 + [2] * 2 + [3] * 1 + [IGNORE])
    w = class_weights(y, 4)
    # N / (K n_k) over the 3 present classes: 9 / (3 * 6), 9 / (3 * 2), 9 / (3 * 1); absent STOP -> 0
    assert w == pytest.approx([0.0, 0.5, 1.5, 3.0])
    # weighted counts are equal across present classes
    assert w[1] * 6 == pytest.approx(w[2] * 2) == pytest.approx(w[3] * 1)


def test_depth_mm_roundtrip():
    d = np.array([[0.0, 1.2344, np.inf, 70.0]], np.float32)
    assert depth_to_mm(d).tolist() == [[0, 1234, 0, 65535]]


def _teacher(x, y, yaw, gx, gy, space):
    """An independent labelling rule (goal follower): STOP near the goal, turn toward it, else forward."""
    rho, phi = point_goal(x, y, yaw, gx, gy)
    if rho < 0.15:
        return STOP
    if abs(phi) > 0.5 * space.turn_angle:
        return TURN_LEFT if phi > 0 else TURN_RIGHT
    return MOVE_FORWARD


def make_shard(root: Path, n_paths: int = 6, steps: int = 12, seed: int = 0, area: str = "Area_1", shard: str = "000") -> Path:
    """A renders shard in the frames.parquet layout: random valid starts in the two-room map, the
    teacher's actions applied step by step, depth (and rgb) rendered by the floor-plan ray caster."""
    from indoornav.rendering import CameraSpec

    plan = two_room_plan(resolution=0.1)
    world = World(plan, 0.18, ActionSpace(), 0.2, use_planning=False)
    space = world.space
    rng = np.random.default_rng(seed)
    cells = np.argwhere(world.valid)
    rows = []
    for pid in range(n_paths):
        s = cells[rng.integers(len(cells))]
        g = cells[rng.integers(len(cells))]
        x, y = plan.pixel_to_world(*s)
        gx, gy = plan.pixel_to_world(*g)
        yaw = float(rng.uniform(-math.pi, math.pi))
        prev = -1
        for t in range(steps):
            a = _teacher(x, y, yaw, gx, gy, space)
            beh = "turn_in_place" if a in (TURN_LEFT, TURN_RIGHT) else ("stop" if a == STOP else "traverse_room")
            rows.append(dict(area=area, shard=shard, path_id=pid, step=t, x=float(x), y=float(y), yaw=float(yaw),
                             camera_z=0.8, action=np.int8(a), prev_action=np.int8(prev), behavior=beh, room=1,
                             room_name="office_1", goal_x=float(gx), goal_y=float(gy)))
            if a == STOP:
                break
            nx, ny, nyaw = apply_action(x, y, yaw, a, space)
            if world.motion_valid(x, y, nx, ny):
                x, y, yaw = nx, ny, nyaw
            prev = a
    df = pd.DataFrame(rows)
    cam = CameraSpec(24, 24, 90.0, 0.8)
    out = PlanRaycastRenderer(plan, cam).render(df[["x", "y", "yaw"]].to_numpy(), ("depth", "rgb"))
    d = root / area / shard
    df["depth"] = [f"depth/{p:05d}_{s:04d}.png" for p, s in zip(df.path_id, df.step)]
    df["rgb"] = [f"rgb/{p:05d}_{s:04d}.png" for p, s in zip(df.path_id, df.step)]
    for i, r in df.iterrows():
        write_png_atomic(d / r.depth, depth_to_mm(out["depth"][i]))
        write_png_atomic(d / r.rgb, out["rgb"][i])
    write_parquet_atomic(df, d / "frames.parquet")
    return d / "frames.parquet"


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    return make_shard(tmp_path_factory.mktemp("renders"))


def test_load_frames_and_split(shard, tmp_path):
    df = pd.read_parquet(shard)
    data = load_frames([shard], ["depth", "rgb"])
    assert len(data) == len(df)
    # loader sorts by (path_id, step); the shard was written in that order
    assert np.array_equal(data.action, df.action.to_numpy(np.int64))
    assert data.depth.dtype == np.uint16 and data.rgb.dtype == np.uint8
    from indoornav.artifacts import read_png

    assert np.array_equal(data.depth[5], read_png(shard.parent / df.depth[5]))
    rho, phi = point_goal(df.x[5], df.y[5], df.yaw[5], df.goal_x[5], df.goal_y[5])
    assert data.goal[5] == pytest.approx([rho, phi])
    assert set(data.behavior) <= set(range(len(BEHAVIORS)))
    tr, va = split_by_path(data, 0.34, seed=1)
    assert len(tr) + len(va) == len(data) and len(va) > 0
    assert not set(data.path_key[tr]) & set(data.path_key[va])  # split by path, never within one
    tr2, va2 = split_by_path(data, 0.34, seed=1)
    assert np.array_equal(va, va2)
    ds = FrameDataset(data, TINY, tr)
    x, a, b = ds[0]
    assert x["image"].shape == (1, 24, 24) and 0 <= float(x["image"].min()) and float(x["image"].max()) <= 1
    assert a == data.action[tr[0]]
    # a shard missing a column fails with the file and the column named
    bad = tmp_path / "frames.parquet"
    write_parquet_atomic(df.drop(columns=["goal_x"]), bad)
    with pytest.raises(LearningError, match=r"frames.parquet.*goal_x"):
        load_frames([bad], ["depth"])


def test_overfits_tiny_set_and_reloads(shard, tmp_path):
    data = load_frames([shard], ["depth"])
    small = data.subset(np.arange(min(48, len(data))))
    lcfg = dict(FAST, val_fraction=0.0, epochs=60)
    ck = train_policy(small, tmp_path, TINY, lcfg, seed=0)
    assert ck["metrics"][-1]["train_acc"] >= 0.95
    paths = finish_outputs(ck, tmp_path)
    assert paths["curve"].is_file() and paths["metrics"].read_text().startswith("epoch,train_loss")
    pol = LearnedPolicy.from_checkpoint(paths["checkpoint"], "cpu")
    pred = pol.logits(small).argmax(1)
    assert np.mean(pred == small.action) >= 0.95
    # reload twice -> identical logits
    pol2 = LearnedPolicy(load_checkpoint(paths["checkpoint"]), "cpu")
    assert np.array_equal(pol.logits(small), pol2.logits(small))
    assert ck["dataset_hash"] == small.content_hash() and ck["seed"] == 0 and "torch" in ck["versions"]


def _child_script(shard, ckpt, epochs):
    return textwrap.dedent(
        f"""
        import logging, sys
        logging.basicConfig(level=logging.INFO)
        from indoornav.learning import train_stage
        train_stage([{str(shard)!r}], {str(ckpt)!r}, {TINY!r}, {dict(FAST, epochs=epochs)!r}, seed=5)
        """
    )


def test_sigkill_then_resume_matches_uninterrupted(shard, tmp_path, caplog):
    import logging

    import torch

    epochs = 8
    ref = tmp_path / "ref" / "checkpoint.pt"
    train_stage([shard], ref, TINY, dict(FAST, epochs=epochs), seed=5)
    ck_ref = load_checkpoint(ref)

    run = tmp_path / "run" / "checkpoint.pt"
    run.parent.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", _child_script(shard, run, epochs)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = run.parent / "last.pt"
    t0 = time.time()
    while not last.exists() and proc.poll() is None and time.time() - t0 < 120:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert last.exists(), "the child never wrote its first checkpoint"
    assert not run.exists(), "the child finished before it was killed; the test checked nothing"
    killed_epoch = load_checkpoint(last)["epoch"]
    assert killed_epoch < epochs - 1

    with caplog.at_level(logging.INFO, logger="indoornav.learning"):
        train_stage([shard], run, TINY, dict(FAST, epochs=epochs), seed=5)
    assert any("resuming" in r.message for r in caplog.records)
    ck = load_checkpoint(run)
    assert ck["metrics"] == ck_ref["metrics"]
    for k, v in ck_ref["model_state"].items():
        assert torch.equal(v, ck["model_state"][k]), k
    assert (run.parent / "metrics.csv").read_bytes() == (ref.parent / "metrics.csv").read_bytes()


def test_train_stage_rejects_test_area_frames(tmp_path):
    p = make_shard(tmp_path, n_paths=1, steps=3, area="Area_3")
    with pytest.raises(LearningError, match="Area_3"):
        train_stage([p], tmp_path / "m" / "checkpoint.pt", TINY, dict(FAST, epochs=1), seed=0)


def test_dagger_then_closed_loop_evaluation(shard, tmp_path):
    """BC -> DAgger in the training area -> both evaluated with the baselines on a held-out area,
    twice: same bytes."""
    from indoornav.evaluation import dagger_stage, evaluate_stage
    from indoornav.artifacts import read_png
    from indoornav.rendering import CameraSpec

    bc = tmp_path / "models" / "bc" / "checkpoint.pt"
    train_stage([shard], bc, TINY, dict(FAST, epochs=3), seed=0)
    plan = two_room_plan(resolution=0.1)
    maps = {}
    for a in ("Area_1", "Area_3"):
        plan.save(tmp_path / "fp" / a)
        maps[a] = {"floorplan": str(tmp_path / "fp" / a)}

    def factory(plan, dcfg, robot, files):
        return PlanRaycastRenderer(plan, CameraSpec(dcfg["width"], dcfg["height"], dcfg["fov_deg"], robot["camera_height"]))

    config = {
        "seed": 3,
        "robot": {"radius": 0.18, "camera_height": 0.8},
        "actions": {"forward_step": 0.25, "turn_angle_deg": 10.0, "success_distance": 0.2},
        "trajectories": {"margin": 0.05, "min_geodesic_m": 1.0, "max_geodesic_m": 3.0},
        "datasets": {"tiny": {"width": 24, "height": 24, "fov_deg": 90.0}},
        "learning": dict(FAST, train_areas=["Area_1"], test_areas=["Area_3"],
                         dagger={"enabled": True, "rounds": 1, "episodes_per_round": 3, "beta": 0.5, "epochs": 1,
                                 "max_steps": 30}),
        "evaluation": {"episodes_per_area": 3, "max_steps": 80},
    }
    dg = tmp_path / "models" / "bc_dagger" / "checkpoint.pt"
    ck = dagger_stage([shard], bc, dg, {"Area_1": maps["Area_1"]}, config, "tiny", "bc", renderer_factory=factory)
    info = ck["meta"]["rounds"][0]
    assert info["new_states"] > 0 and info["total_states"] == len(load_frames([shard], ["depth"])) + info["new_states"]
    assert ck["dataset_hash"] != load_checkpoint(bc)["dataset_hash"]
    assert [r["stage"] for r in ck["metrics"]] == ["bc"] * 3 + ["dagger0"]
    with pytest.raises(LearningError, match="Area_3"):
        dagger_stage([shard], bc, tmp_path / "x" / "checkpoint.pt", {"Area_3": maps["Area_3"]}, config, "tiny",
                     renderer_factory=factory)

    outs = []
    for k in range(2):
        out = tmp_path / f"eval{k}"
        summary = evaluate_stage({"bc": bc, "dagger": dg}, {"Area_3": maps["Area_3"]}, out, config, "tiny",
                                 renderer_factory=factory)
        outs.append(out)
    df = pd.read_parquet(outs[0] / "Area_3.parquet")
    assert set(df.policy) == {"expert", "random", "forward_only", "goal_follower", "bc", "dagger"}
    assert len(df) == 3 * 6 and (df.groupby("policy").size() == 3).all()
    assert set(summary["all"]) == set(df.policy)
    assert summary["all"]["expert"]["success"] == 1.0
    assert read_png(outs[0] / "Area_3.png").ndim == 3
    for name in ("Area_3.parquet", "Area_3.png"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
