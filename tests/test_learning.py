"""Imitation learning end to end on rendered shards: the frames loader, splits, the train stage
(relabelled by the one expert along each path's own plan), resume after SIGKILL reproducing an
uninterrupted run, the training areas only, DAgger, and the closed-loop evaluation (twice: same
bytes)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from indoornav.actions import BEHAVIORS, ActionSpace
from indoornav.artifacts import write_parquet_atomic, write_png_atomic
from indoornav.evaluation import PlanRaycastRenderer, World, two_room_plan
from indoornav.learning import LearningError, depth_to_mm, load_checkpoint, load_frames, point_goal, split_by_path
from indoornav.nav.mapping import camera_from_dataset
from indoornav.nav.sequences import action_weights
from indoornav.nav.training import dagger_stage, train_stage
from indoornav.planning import PathPlanner, PlannerParams, seed_ompl
from indoornav.rendering import CameraSpec
from indoornav.trajectories import dense_path_table, rollout_path

TINY = {"type": "cnn_gru", "encoder_channels": [8, 16], "hidden": 32, "aux_weight": 0.2}
TINY_MAP = {"type": "map_gru", "map_encoder_channels": [8, 16], "hidden": 32}
FAST = {"val_fraction": 0.25, "batch_episodes": 4, "bptt": 16, "lr": 3e-3, "num_threads": 1, "device": "cpu"}
CONFIG = {
    "seed": 3,
    "robot": {"radius": 0.18, "camera_height": 0.8, "height": 1.0},
    "actions": {"forward_step": 0.25, "turn_angle_deg": 10.0, "success_distance": 0.2},
    "trajectories": {"margin": 0.05, "min_geodesic_m": 1.0, "max_geodesic_m": 6.0, "lookahead_m": 0.6},
    "datasets": {"tiny": {"width": 24, "height": 24, "fov_deg": 90.0}},
}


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


def test_depth_mm_roundtrip():
    d = np.array([[0.0, 1.2344, np.inf, 70.0]], np.float32)
    assert depth_to_mm(d).tolist() == [[0, 1234, 0, 65535]]


def make_run(root: Path, n_paths: int = 6, seed: int = 0, area: str = "Area_1", shard: str = "shard_000") -> dict:
    """A floor plan, a trajectories shard (dense plans) and a renders shard (PNG layout) of the
    two-room map: the expert planned with RRT-Connect and rolled out, depth by the plan ray caster."""
    seed_ompl(17)
    plan = two_room_plan(resolution=0.1)
    fp = root / "floorplans" / area
    plan.save(fp)
    world = World(plan, 0.18, ActionSpace(), 0.2)
    planner = PathPlanner(world.cmap, PlannerParams())
    eps = world.sample_episodes(n_paths, seed, 1.0, 6.0)
    rows, dense = [], []
    for pid, e in enumerate(eps):
        res = planner.plan((e.start_x, e.start_y), (e.goal_x, e.goal_y))
        ro = rollout_path(world.cmap, res.path, e.start_yaw, world.space, 0.2, 0.6)
        d = dense_path_table(res.path, 0.05)
        dense.append(pd.DataFrame({"path_id": pid, "idx": np.arange(len(d["x"])), "x": d["x"], "y": d["y"]}))
        prev = -1
        for t, (p, a) in enumerate(zip(ro.poses, ro.actions)):
            rows.append(dict(area=area, shard=shard, path_id=pid, step=t, x=float(p[0]), y=float(p[1]), yaw=float(p[2]),
                             camera_z=0.8, action=np.int8(a), prev_action=np.int8(prev), behavior="traverse_room",
                             room=1, room_name="office_1", goal_x=float(res.path[-1, 0]), goal_y=float(res.path[-1, 1])))
            prev = int(a)
    tdir = root / "trajectories" / area
    tdir.mkdir(parents=True, exist_ok=True)
    write_parquet_atomic(pd.concat(dense, ignore_index=True), tdir / f"{shard}.dense.parquet")
    df = pd.DataFrame(rows)
    cam = CameraSpec(24, 24, 90.0, 0.8)
    out = PlanRaycastRenderer(plan, cam).render(df[["x", "y", "yaw"]].to_numpy(), ("depth",))
    rdir = root / "renders" / area / shard
    df["depth"] = [f"depth/{p:05d}_{s:04d}.png" for p, s in zip(df.path_id, df.step)]
    for i, r in df.iterrows():
        write_png_atomic(rdir / r.depth, depth_to_mm(out["depth"][i]))
    write_parquet_atomic(df, rdir / "frames.parquet")
    return {"frames": rdir / "frames.parquet", "plans": {area: {"floorplan": str(fp), "dense": [str(tdir / f"{shard}.dense.parquet")]}},
            "maps": {area: {"floorplan": str(fp)}}}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return make_run(tmp_path_factory.mktemp("run"))


def _train(run, ckpt, model=TINY, epochs=3, seed=5, **kw):
    lcfg = dict(FAST, epochs=epochs, test_areas=["Area_3"])
    cam = camera_from_dataset(CONFIG["datasets"]["tiny"], CONFIG["robot"])
    return train_stage([run["frames"]], run["plans"], ckpt, model, lcfg, dict(CONFIG, learning=lcfg), cam, seed, **kw)


def test_load_frames_and_split(run):
    df = pd.read_parquet(run["frames"])
    data = load_frames([run["frames"]], ["depth"])
    assert len(data) == len(df) and np.array_equal(data.action, df.action.to_numpy(np.int64))
    assert data.depth.dtype == np.uint16 and np.array_equal(data.pose, df[["x", "y", "yaw"]].to_numpy())
    rho, phi = point_goal(df.x[5], df.y[5], df.yaw[5], df.goal_x[5], df.goal_y[5])
    assert data.goal[5] == pytest.approx([rho, phi])
    assert set(data.behavior) <= set(range(len(BEHAVIORS)))
    tr, va = split_by_path(data, 0.34, seed=1)
    assert len(tr) + len(va) == len(data) and len(va) > 0
    assert not set(data.path_key[tr]) & set(data.path_key[va])  # split by path, never within one


def test_train_stage_relabels_with_the_expert_and_writes_its_outputs(run, tmp_path):
    ck = _train(run, tmp_path / "m" / "checkpoint.pt", TINY_MAP, epochs=2)
    meta = ck["meta"]
    assert meta["expert_agreement_ties"] >= 0.98 and meta["step_gaps"] == 0
    assert meta["frames"] == len(pd.read_parquet(run["frames"]))
    out = tmp_path / "m"
    assert (out / "checkpoint.pt").is_file() and (out / "curve.png").is_file()
    assert (out / "metrics.csv").read_text().startswith("epoch,train_loss")
    assert ck["model_config"]["inputs"] == ["egomap"] and ck["model_config"]["map_size"] == 32


def test_action_weights_inverse_frequency():
    from indoornav.nav.sequences import Sequences

    act = np.array([1] * 6 + [2] * 2 + [3] * 1)
    n = len(act)
    s = Sequences(offsets=np.array([0, n]), key=np.array(["a"], object), area=np.array(["A"], object),
                  goal=np.zeros((n, 2)), prev_action=np.zeros(n, np.int64), action=act, ties=np.eye(4, dtype=bool)[act],
                  behavior=np.zeros(n, np.int64), pose=np.zeros((n, 3)))
    w = action_weights(s, [0], cap=10.0)
    # N / (K n_k) normalised by the smallest: 1, 3, 6 for 6, 2, 1 frames; absent STOP -> 0
    assert w == pytest.approx([0.0, 1.0, 3.0, 6.0])


def _child_script(run, ckpt, epochs):
    return textwrap.dedent(
        f"""
        import logging, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        logging.basicConfig(level=logging.INFO)
        from pathlib import Path
        import test_learning as T
        run = {{"frames": Path({str(run["frames"])!r}), "plans": {run["plans"]!r}}}
        T._train(run, {str(ckpt)!r}, epochs={epochs})
        """
    )


def test_sigkill_then_resume_matches_uninterrupted(run, tmp_path, caplog):
    import logging

    import torch

    epochs = 8
    ref = tmp_path / "ref" / "checkpoint.pt"
    _train(run, ref, epochs=epochs)
    ck_ref = load_checkpoint(ref)

    out = tmp_path / "run" / "checkpoint.pt"
    out.parent.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", _child_script(run, out, epochs)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = out.parent / "last.pt"
    t0 = time.time()
    while not last.exists() and proc.poll() is None and time.time() - t0 < 120:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert last.exists(), "the child never wrote its first checkpoint"
    assert not out.exists(), "the child finished before it was killed; the test checked nothing"
    assert load_checkpoint(last)["epoch"] < epochs - 1

    with caplog.at_level(logging.INFO, logger="indoornav.learning"):
        _train(run, out, epochs=epochs)
    assert any("resuming" in r.message for r in caplog.records)
    ck = load_checkpoint(out)
    assert ck["metrics"] == ck_ref["metrics"]
    for k, v in ck_ref["model_state"].items():
        assert torch.equal(v, ck["model_state"][k]), k
    assert (out.parent / "metrics.csv").read_bytes() == (ref.parent / "metrics.csv").read_bytes()


def test_train_stage_rejects_test_areas(tmp_path):
    bad = make_run(tmp_path, n_paths=1, area="Area_3")
    with pytest.raises(LearningError, match="Area_3"):
        _train(bad, tmp_path / "m" / "checkpoint.pt", epochs=1)


def test_dagger_then_closed_loop_evaluation(run, tmp_path):
    """BC -> DAgger in the training area -> both evaluated with the baselines on a held-out area
    and on the training floor, twice: same bytes."""
    from indoornav.artifacts import read_png
    from indoornav.evaluation import evaluate_stage

    bc = tmp_path / "models" / "bc" / "checkpoint.pt"
    _train(run, bc, TINY_MAP, epochs=2, seed=0)
    plan = two_room_plan(resolution=0.1)
    plan.save(tmp_path / "fp" / "Area_3")
    maps = dict(run["maps"], Area_3={"floorplan": str(tmp_path / "fp" / "Area_3")})

    def factory(plan, dcfg, robot, files):
        return PlanRaycastRenderer(plan, CameraSpec(dcfg["width"], dcfg["height"], dcfg["fov_deg"], robot["camera_height"]))

    config = dict(CONFIG, learning=dict(FAST, train_areas=["Area_1"], test_areas=["Area_3"],
                                        dagger={"enabled": True, "rounds": 1, "episodes_per_round": 3, "beta": 0.5,
                                                "epochs": 1, "max_steps": 40}),
                  evaluation={"episodes_per_area": 3, "max_steps": 80})
    dg = tmp_path / "models" / "bc_dagger" / "checkpoint.pt"
    ck = dagger_stage([run["frames"]], run["plans"], bc, dg, {"Area_1": maps["Area_1"]}, config, "tiny", "bc",
                      renderer_factory=factory)
    info = ck["meta"]["rounds"][0]
    n_demo = len(pd.read_parquet(run["frames"]))
    assert info["new_states"] > 0 and info["total_states"] == n_demo + info["new_states"]
    assert ck["dataset_hash"] != load_checkpoint(bc)["dataset_hash"]
    assert [r["stage"] for r in ck["metrics"]] == ["bc"] * 2 + ["dagger0"]
    with pytest.raises(LearningError, match="Area_3"):
        dagger_stage([run["frames"]], run["plans"], bc, tmp_path / "x" / "checkpoint.pt", {"Area_3": maps["Area_3"]},
                     config, "tiny", renderer_factory=factory)
    outs = []
    for k in range(2):
        out = tmp_path / f"eval{k}"
        # each evaluation in a fresh process would seed OMPL alike; here reuse the process: compare
        # the learned policies and the baselines that do not plan
        summary = evaluate_stage({"bc": bc, "dagger": dg}, {"Area_3": maps["Area_3"]}, out, config, "tiny",
                                 renderer_factory=factory, train_areas={"Area_1": maps["Area_1"]})
        outs.append(out)
    df = pd.read_parquet(outs[0] / "Area_3.parquet")
    expected = {"expert", "mapping_agent", "goal_follower", "forward_only", "random", "bc", "dagger",
                "bc_learned_stop", "dagger_learned_stop"}
    assert set(df.policy) == expected and (df.groupby("policy").size() == 3).all()
    assert set(summary["test"]) == expected
    assert set(summary["train"]) == expected - {"bc_learned_stop", "dagger_learned_stop"}
    assert summary["splits"] == {"Area_3": "test", "Area_1": "train"}
    assert summary["test"]["expert"]["success"] == 1.0
    assert set(summary["test"]["bc"]["by_geodesic"]) == {"1-3", "3-6", "6-12", "12-30"}
    assert read_png(outs[0] / "Area_3.png").ndim == 3
    d2 = pd.read_parquet(outs[1] / "Area_3.parquet")
    keep = ~df.policy.isin(["expert"])
    assert df[keep].reset_index(drop=True).equals(d2[~d2.policy.isin(["expert"])].reset_index(drop=True))


def test_dagger_from_scratch_retrains_on_the_aggregate(run, tmp_path):
    """dagger.from_scratch: each round trains a new policy (learning.epochs epochs, no init) on
    the demonstrations plus every round's states; the fine-tune path keeps dagger.epochs."""
    bc = tmp_path / "models" / "bc" / "checkpoint.pt"
    _train(run, bc, TINY_MAP, epochs=2, seed=0)

    def factory(plan, dcfg, robot, files):
        return PlanRaycastRenderer(plan, CameraSpec(dcfg["width"], dcfg["height"], dcfg["fov_deg"], robot["camera_height"]))

    config = dict(CONFIG, learning=dict(FAST, epochs=3, train_areas=["Area_1"], test_areas=["Area_3"],
                                        dagger={"enabled": True, "rounds": 1, "episodes_per_round": 2, "beta": 0.5,
                                                "epochs": 1, "max_steps": 30, "from_scratch": True}))
    dg = tmp_path / "models" / "bc_dagger" / "checkpoint.pt"
    ck = dagger_stage([run["frames"]], run["plans"], bc, dg, {"Area_1": run["maps"]["Area_1"]}, config, "tiny", "bc",
                      renderer_factory=factory)
    assert [r["stage"] for r in ck["metrics"]] == ["bc"] * 2 + ["dagger0"] * 3
    round0 = load_checkpoint(tmp_path / "models" / "bc_dagger" / "round_0" / "last.pt")
    assert round0["ident"]["init_hash"] is None


def test_a_cuda_device_that_is_not_there_is_a_config_error():
    """learning.device: cuda on a machine (or a torch build) without it names the key and the
    fix instead of failing deep in torch; auto and cpu always work."""
    import torch

    from indoornav.config import ConfigError
    from indoornav.learning import pick_device

    assert pick_device("cpu").type == "cpu"
    assert pick_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    n = torch.cuda.device_count() if torch.cuda.is_available() else 0
    missing = "cuda" if n == 0 else f"cuda:{n}"
    with pytest.raises(ConfigError, match=r"learning\.device.*use auto"):
        pick_device(missing)
