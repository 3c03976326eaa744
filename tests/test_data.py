"""Shard containers (read back with zarr, the consumer's library) and the PyTorch Datasets over
rendered shards (against the renderer's own output at the recorded poses)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from indoornav.data import ContainerError, ShardContainer, ShardWriter, open_shard
from indoornav.data.container import CONTAINER_NAME, modality_specs
from indoornav.floorplan import FloorPlan
from indoornav.artifacts import sha256_file
from indoornav.mesh import save_mesh
from indoornav.rendering import DatasetSpec, Renderer, render_shard, world_to_camera

from test_rendering import _path, box_room


def _arrays(n, h=6, w=5, seed=0):
    rng = np.random.default_rng(seed)
    return {
        "rgb": rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8),
        "depth": rng.integers(0, 65536, (n, h, w), dtype=np.uint16),
        "semantic": rng.integers(0, 14, (n, h, w), dtype=np.uint8),
        "instance": rng.integers(-1, 3000, (n, h, w), dtype=np.int32),
    }


def _write(path, arrs, chunk, batch, threads=1):
    n = len(arrs["rgb"])
    specs = modality_specs(list(arrs), *arrs["rgb"].shape[1:3])
    with ShardWriter(path, specs, n, chunk_frames=chunk, threads=threads, attributes={"area": "A", "n": n}) as w:
        for a in range(0, n, batch):
            w.write({k: v[a : a + batch] for k, v in arrs.items()})
    return w


@pytest.mark.parametrize("n,chunk,batch", [(37, 8, 5), (16, 16, 16), (3, 64, 2), (0, 4, 4)])
def test_container_reads_back_with_zarr(tmp_path, n, chunk, batch):
    zarr = pytest.importorskip("zarr")
    arrs = _arrays(n)
    p = tmp_path / CONTAINER_NAME
    _write(p, arrs, chunk, batch)
    g = zarr.open_group(zarr.storage.ZipStore(p, mode="r"), mode="r")
    assert g.attrs["indoornav"] == {"area": "A", "n": n}
    c = ShardContainer(p)
    assert len(c) == n and sorted(c.arrays) == sorted(arrs)
    for k, v in arrs.items():
        z = g[k]
        assert z.shape == v.shape and z.dtype == v.dtype and z.chunks[0] == chunk
        np.testing.assert_array_equal(z[:], v)
        np.testing.assert_array_equal(c.read_all(k), v)
        if n:
            idx = np.array([n - 1, 0, n // 2, n - 1])
            np.testing.assert_array_equal(c.read(k, idx), v[idx])
            np.testing.assert_array_equal(c.read(k, -1), v[-1])


def test_container_bytes_do_not_depend_on_threads_and_failures_leave_nothing(tmp_path):
    arrs = _arrays(50, seed=1)
    _write(tmp_path / "a.zarr.zip", arrs, 8, 7, threads=1)
    _write(tmp_path / "b.zarr.zip", arrs, 8, 13, threads=3)
    _write(tmp_path / "c.zarr.zip", arrs, 8, 50, threads=0)  # compressed in the caller's thread
    assert sha256_file(tmp_path / "a.zarr.zip") == sha256_file(tmp_path / "b.zarr.zip")
    assert sha256_file(tmp_path / "a.zarr.zip") == sha256_file(tmp_path / "c.zarr.zip")
    (tmp_path / "c.zarr.zip").unlink()
    specs = modality_specs(["rgb", "depth"], 6, 5)
    # a wrong dtype is refused with the array named; the with-block leaves no file behind
    with pytest.raises(ContainerError, match=r"depth frames of shape \(6, 5\) int32; expected \(6, 5\) uint16"):
        with ShardWriter(tmp_path / "c.zarr.zip", specs, 4) as w:
            w.write({"rgb": arrs["rgb"][:4], "depth": arrs["depth"][:4].astype(np.int32)})
    with pytest.raises(ContainerError, match="2 frames written, 4 announced"):
        with ShardWriter(tmp_path / "d.zarr.zip", specs, 4) as w:
            w.write({"rgb": arrs["rgb"][:2], "depth": arrs["depth"][:2]})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zarr.zip", "b.zarr.zip"]
    (tmp_path / "bad.zarr.zip").write_text("not a zip")
    with pytest.raises(ContainerError, match=r"bad.zarr.zip: not a zip container"):
        ShardContainer(tmp_path / "bad.zarr.zip")
    with pytest.raises(ContainerError, match=r"no array 'room'; it holds"):
        ShardContainer(tmp_path / "a.zarr.zip").read("room", 0)


# --------------------------------------------------------------------------------------
# Datasets over a rendered shard
# --------------------------------------------------------------------------------------

W, H = 20, 16


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    d = tmp_path_factory.mktemp("rendered")
    mesh = box_room()
    save_mesh(mesh, d / "mesh.ply", d / "mesh_labels.parquet")
    FloorPlan(free=np.ones((60, 80), bool), resolution=0.05, origin=(0.0, 0.0), meta={"floor_z": 0.0}).save(d / "fp")
    rows = []
    for pid, (n_turn, n_fwd) in enumerate([(3, 6), (0, 5), (2, 3)]):
        x, y, yaw, act, beh = _path(n_turn, n_fwd)
        for s in range(len(x)):
            rows.append(dict(path_id=pid, step=s, x=x[s] + 1.0 + 0.5 * pid, y=y[s] + 0.8, yaw=yaw[s], action=act[s],
                             behavior=beh[s]))
    pd.DataFrame(rows).astype({"path_id": "int32", "step": "int32", "action": "int8"}).to_parquet(d / "steps.parquet")
    spec = DatasetSpec.from_config("t", {"width": W, "height": H, "modalities": ["rgb", "depth", "semantic"]})
    for area in ("Area_A", "Area_B"):
        render_shard(d / "steps.parquet", d / "mesh.ply", d / "mesh_labels.parquet", d / "fp",
                     d / "renders" / area / "shard_000", spec, camera_height=0.8, nthreads=1, area=area,
                     shard="shard_000")
    return d, mesh, spec


def test_frames_dataset_items_are_the_renderers_views(rendered):
    from indoornav.data import RenderedFrames, point_goal

    d, mesh, spec = rendered
    ds = RenderedFrames(d / "renders", modalities=("rgb", "depth", "semantic"), areas=["Area_B"])
    steps = pd.read_parquet(d / "steps.parquet")
    assert len(ds) == len(steps)  # every_k 1: every step is a frame
    cam = spec.camera(0.8)
    r = Renderer(mesh, cam, nthreads=1, floor_z=0.0)
    for i in (0, 5, len(ds) - 1):
        it = ds[i]
        x, y, z, yaw = map(float, it["pose"])
        ref = r.render(np.array([[x, y, yaw]]), ("rgb", "depth", "semantic"), stored=True)
        np.testing.assert_array_equal(it["rgb"], ref["rgb"][0])
        np.testing.assert_array_equal(it["semantic"], ref["semantic"][0])
        assert it["depth"].dtype == np.float32
        np.testing.assert_allclose(it["depth"], ref["depth"][0] / 1000.0, atol=1e-6)
        np.testing.assert_allclose(it["K"], cam.K(), rtol=1e-6)
        np.testing.assert_allclose(it["world_to_camera"], world_to_camera(x, y, 0.8, yaw)[0], atol=1e-5)
        row = steps[(steps.path_id == it["path_id"]) & (steps.step == it["step"])].iloc[0]
        assert it["action"] == row.action and z == pytest.approx(0.8)
        goal = steps[steps.path_id == it["path_id"]].iloc[-1]
        rho, phi = point_goal(row.x, row.y, row.yaw, goal.x, goal.y)
        assert it["point_goal"][0] == pytest.approx(rho, abs=1e-5)
        if rho > 1e-3:  # the bearing of the goal from the goal itself is arbitrary
            assert it["point_goal"][1] == pytest.approx(phi, abs=1e-5)
    with pytest.raises(ValueError, match="modalities \\['room'\\] not rendered"):
        RenderedFrames(d / "renders", modalities=("room",))


def test_dataloader_workers_give_the_same_batches(rendered):
    import torch

    from indoornav.data import RenderedFrames

    d, _, _ = rendered
    ds = RenderedFrames(d / "renders", modalities=("depth", "rgb"))
    assert len(ds) == 2 * len(pd.read_parquet(d / "steps.parquet"))
    ref = list(torch.utils.data.DataLoader(ds, batch_size=7, num_workers=0))
    got = list(torch.utils.data.DataLoader(ds, batch_size=7, num_workers=2))
    assert len(ref) == len(got)
    for a, b in zip(ref, got):
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]), k
    assert ref[0]["depth"].shape == (7, H, W) and ref[0]["rgb"].dtype == torch.uint8


def test_episodes_dataset_is_each_path_in_step_order(rendered):
    from indoornav.data import RenderedEpisodes

    d, _, _ = rendered
    steps = pd.read_parquet(d / "steps.parquet")
    eps = RenderedEpisodes(d / "renders" / "Area_A", modalities=("depth",))
    assert len(eps) == steps.path_id.nunique()
    for i in range(len(eps)):
        e = eps[i]
        g = steps[steps.path_id == int(e["path_id"][0])]
        assert e["area"] == "Area_A" and e["depth"].shape == (len(g), H, W)
        assert e["step"].tolist() == g.step.tolist() and e["action"].tolist() == g.action.tolist()
        assert e["prev_action"][0] == -1 and e["prev_action"][1:].tolist() == g.action.tolist()[:-1]
        assert np.isfinite(e["pose"]).all() and e["K"].shape == (len(g), 3, 3)


def test_open_shard_and_load_frames_read_the_container(rendered):
    from indoornav.learning import load_frames

    d, _, _ = rendered
    sh = open_shard(d / "renders" / "Area_A" / "shard_000")
    assert sh.modalities == ["rgb", "depth", "semantic"] and len(sh) == len(sh.container)
    data = load_frames([sh.index_path], ["depth", "rgb"])
    np.testing.assert_array_equal(data.depth, sh.read_all("depth"))
    np.testing.assert_array_equal(data.rgb, sh.read_all("rgb"))
    assert math.isclose(float(sh.K()[0, 0]), (W / 2) / math.tan(math.radians(45)))
