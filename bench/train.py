"""Training and closed-loop evaluation throughput on the CPU (or CUDA when present).

Prints training steps/s of a recurrent model (``--model cnn_gru`` over 64 x 64 depth, or
``map_gru`` over the egocentric map) against its inference-only rate measured in the same
process, and closed-loop evaluation steps/s (render + mapping + network + simulator) against the
blind forward-only policy on the same episodes (simulator alone).

    .venv/bin/python bench/train.py [--model map_gru] [--frames 2048] [--episodes 16] [--steps 60] [--threads 1]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from indoornav.actions import ActionSpace  # noqa: E402
from indoornav.evaluation import (  # noqa: E402
    ForwardOnlyPolicy,
    PlanRaycastRenderer,
    World,
    make_renderer,
    simulate,
    two_room_plan,
)
from indoornav.nav.policies import RecurrentNetPolicy  # noqa: E402
from indoornav.nav.sequences import Sequences, run_epoch, train_sequences  # noqa: E402
from indoornav.nav.training import learning_config, model_config  # noqa: E402
from indoornav.rendering import CameraSpec  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="map_gru", choices=["cnn_gru", "map_gru"])
    ap.add_argument("--frames", type=int, default=2048)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--area", default="Area_3", help="use results/{floorplans,scenes}/AREA when present")
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(0)
    n, L = a.frames, 100
    E = n // L
    mcfg = model_config({"type": a.model})
    seqs = Sequences(
        offsets=np.arange(0, E * L + 1, L), key=np.array([f"A/s/{i}" for i in range(E)], object),
        area=np.full(E, "A", object), goal=np.stack([rng.uniform(0, 10, E * L), rng.uniform(-np.pi, np.pi, E * L)], 1),
        prev_action=rng.integers(-1, 4, E * L), action=rng.integers(0, 4, E * L),
        ties=np.eye(4, dtype=bool)[rng.integers(0, 4, E * L)], behavior=rng.integers(0, 5, E * L),
        pose=np.zeros((E * L, 3)), depth=rng.integers(0, 10000, (E * L, 64, 64)).astype(np.uint16),
        egomap=rng.integers(0, 255, (E * L, 8, 32, 32)).astype(np.uint8), subgoal=rng.uniform(-1, 1, (E * L, 2)),
    )
    lcfg = learning_config({"epochs": a.epochs, "val_fraction": 0.0, "num_threads": a.threads})
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        ck = train_sequences(seqs, d, mcfg, lcfg, seed=0)
        dt = time.perf_counter() - t
    train_sps = len(seqs) * a.epochs / dt
    cam = CameraSpec(64, 64, 90.0, 0.8)
    pol = RecurrentNetPolicy(ck, "net", "auto", camera=cam, robot={"radius": 0.18})
    import torch as _t

    t = time.perf_counter()
    run_epoch(pol.model, seqs, np.arange(E), pol.mcfg, lcfg, _t.ones(4), pol.device)
    infer_sps = len(seqs) / (time.perf_counter() - t)
    print(f"model {a.model}, device {pol.device}, threads {a.threads}")
    print(f"training:  {train_sps:9.1f} steps/s  (forward only {infer_sps:9.1f} steps/s; train/forward = {train_sps / infer_sps:.3f})")

    fp = Path("results/floorplans") / a.area
    mesh = Path("results/scenes") / a.area / "mesh.ply"
    if (fp / "floorplan.yaml").is_file() and mesh.is_file():
        from indoornav.floorplan import FloorPlan

        plan = FloorPlan.load(fp)
        world = World(plan, 0.18, ActionSpace(), 0.2, area=a.area)
        renderer = make_renderer(mesh, mesh.with_name("mesh_labels.parquet"), plan, {"width": 64, "height": 64, "fov_deg": 90}, {"camera_height": 0.8})
        where = f"{a.area} (mesh renderer)"
    else:
        plan = two_room_plan()
        world = World(plan, 0.18, ActionSpace(), 0.2, area="two_rooms")
        renderer = PlanRaycastRenderer(plan, CameraSpec(64, 64, 90.0, 0.8))
        where = "two-room map (floor-plan ray caster)"
    eps = world.sample_episodes(a.episodes, 0, 2.0, 30.0)
    rates = {}
    for name, p in (("forward_only", ForwardOnlyPolicy()), ("network", pol)):
        t = time.perf_counter()
        ro = simulate(world, eps, p, 0, renderer, a.steps)
        steps = sum(r["steps"] for r in ro.records)
        rates[name] = steps / (time.perf_counter() - t)
    print(f"evaluation on {where}: {a.episodes} episodes x <= {a.steps} steps")
    print(f"  {a.model} policy (render + map + net + sim): {rates['network']:9.1f} steps/s")
    print(f"  forward-only (sim alone):            {rates['forward_only']:9.1f} steps/s  (network/forward = {rates['network'] / rates['forward_only']:.3f})")


if __name__ == "__main__":
    main()
