"""The rendered dataset as users load it.

A render of one dataset variant is ``results/renders/{dataset}/{area}/{shard}/`` holding

* ``frames.zarr.zip``: the images, one zarr v3 array per modality, frame-major, chunked and
  Blosc-compressed (:mod:`indoornav.data.container`);
* ``frames.parquet``: one row per frame: ``frame`` (its index in the arrays), ``area``,
  ``shard``, ``path_id``, ``step``, pose ``x, y, yaw, camera_z``, ``action``, ``prev_action``,
  ``behavior``, ``room``, ``room_name``, ``goal_x, goal_y``, intrinsics ``fx, fy, cx, cy`` and
  the 12 floats ``world_to_camera`` ([R|t] row-major, OpenCV camera axes).

PyTorch (``torch.utils.data.Dataset``, lazy: a shard's chunks are decoded on first use and a
few are cached per worker; the zip is memory-mapped and reopened in each DataLoader worker)::

    from indoornav.data import RenderedFrames, RenderedEpisodes
    ds = RenderedFrames("results/renders/rgbd64", modalities=("depth", "rgb"), areas=["Area_1"])
    item = ds[0]   # depth (H, W) float32 m, rgb (H, W, 3) uint8, action, point_goal, pose, K, ...
    eps = RenderedEpisodes("results/renders/rgbd64")   # one item per expert path, (T, ...) arrays

Without torch: :func:`open_shard` gives a :class:`Shard` (its frames table and ``read``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .container import CONTAINER_NAME, STORED, ContainerError, ShardContainer, ShardWriter

__all__ = [
    "CONTAINER_NAME",
    "STORED",
    "ContainerError",
    "ShardContainer",
    "ShardWriter",
    "Shard",
    "open_shard",
    "find_shards",
    "RenderedFrames",
    "RenderedEpisodes",
]

_LEGACY_PNG = {"rgb", "depth", "semantic", "instance", "room"}


def find_shards(paths: str | os.PathLike | Iterable[str | os.PathLike]) -> list[Path]:
    """``frames.parquet`` files from files, shard folders or any folder above them (sorted)."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_file():
            out.append(p)
        elif (p / "frames.parquet").is_file():
            out.append(p / "frames.parquet")
        elif p.is_dir():
            found = sorted(p.rglob("frames.parquet"))
            if not found:
                raise FileNotFoundError(f"{p}: no frames.parquet below it (render the dataset first)")
            out += found
        else:
            raise FileNotFoundError(f"{p}: no such frames index or folder (run the renders stage first)")
    return sorted(set(out))


class Shard:
    """One rendered shard: ``frames`` (pandas, one row per frame), ``meta`` (its provenance),
    ``modalities`` and :meth:`read`. Reads shards of the earlier PNG layout too (a file-name
    column per modality)."""

    def __init__(self, index_path: str | os.PathLike, cache_chunks: int = 4) -> None:
        import pandas as pd

        from ..artifacts import read_parquet_metadata

        self.index_path = Path(index_path)
        if not self.index_path.is_file():
            raise FileNotFoundError(f"{self.index_path}: frames index missing (run the renders stage first)")
        self.dir = self.index_path.parent
        self.meta = read_parquet_metadata(self.index_path)
        self.frames = pd.read_parquet(self.index_path)
        name = self.meta.get("container")
        self.container: ShardContainer | None = None
        if name:
            self.container = ShardContainer(self.dir / name, cache_chunks=cache_chunks)
            self.modalities = list(self.container.arrays)
            if len(self.container) != len(self.frames):
                raise ContainerError(f"{self.dir / name}: {len(self.container)} frames, but {self.index_path} lists "
                                     f"{len(self.frames)}; re-render the shard")
        else:
            self.modalities = [m for m in self.frames.columns
                               if m in _LEGACY_PNG and pd.api.types.is_string_dtype(self.frames[m].dtype)]
        if "frame" not in self.frames.columns:
            self.frames["frame"] = np.arange(len(self.frames), dtype=np.int32)

    def __len__(self) -> int:
        return len(self.frames)

    def read(self, modality: str, frames) -> np.ndarray:
        """Images of the given ``frame`` indices in the stored dtypes (see :data:`STORED`)."""
        if modality not in self.modalities:
            raise ContainerError(f"{self.index_path}: modality {modality!r} not rendered; it holds {self.modalities}")
        if self.container is not None:
            return self.container.read(modality, frames)
        from ..artifacts import read_png

        idx = np.atleast_1d(np.asarray(frames, np.int64))
        names = self.frames[modality].to_numpy()
        imgs = []
        for i in idx:
            im = read_png(self.dir / names[i])
            if modality == "instance":
                im = np.where(im == 65535, -1, im.astype(np.int32)).astype(np.int32)
            elif modality == "room":
                im = im.astype(np.int32)
            imgs.append(im)
        want = STORED[modality][0]
        for im in imgs:
            if im.dtype != np.dtype(want) and modality in ("rgb", "depth", "semantic"):
                raise ContainerError(f"{self.index_path}: {modality} PNGs must be {np.dtype(want).name}, got {im.dtype}")
        out = np.stack(imgs) if imgs else np.zeros((0,), want)
        return out[0] if np.ndim(frames) == 0 else out

    def read_all(self, modality: str) -> np.ndarray:
        if self.container is not None and modality in self.modalities:
            return self.container.read_all(modality)
        return self.read(modality, np.arange(len(self)))

    def close(self) -> None:
        if self.container is not None:
            self.container.close()

    def __enter__(self) -> "Shard":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def K(self) -> np.ndarray:
        cam = self.meta.get("camera") or {}
        if "K" in cam:
            return np.asarray(cam["K"], np.float64)
        r = self.frames.iloc[0]
        return np.array([[r.fx, 0, r.cx], [0, r.fy, r.cy], [0, 0, 1.0]])


def open_shard(index_path: str | os.PathLike, cache_chunks: int = 4) -> Shard:
    """A :class:`Shard` from its ``frames.parquet`` (or its folder)."""
    p = Path(index_path)
    return Shard(p / "frames.parquet" if p.is_dir() else p, cache_chunks=cache_chunks)


def point_goal(x, y, yaw, goal_x, goal_y) -> tuple[np.ndarray, np.ndarray]:
    """Habitat PointGoal (GPS+compass): distance rho and bearing phi (counter-clockwise from
    straight ahead, wrapped to [-pi, pi)) of the goal from the pose."""
    dx = np.asarray(goal_x, np.float64) - np.asarray(x, np.float64)
    dy = np.asarray(goal_y, np.float64) - np.asarray(y, np.float64)
    phi = (np.arctan2(dy, dx) - np.asarray(yaw, np.float64) + np.pi) % (2 * np.pi) - np.pi
    return np.hypot(dx, dy), phi


def __getattr__(name: str):
    # The torch Datasets load torch only when asked for.
    if name in ("RenderedFrames", "RenderedEpisodes"):
        from . import dataset

        return getattr(dataset, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_arrays(index_paths: Sequence[str | os.PathLike], modalities: Sequence[str]):
    """(frames table, {modality: stacked stored arrays}) of many shards, in index order, rows
    sorted by (path_id, step) within each shard; for in-memory training."""
    import pandas as pd

    tables, arrays = [], {m: [] for m in modalities}
    for p in sorted(str(p) for p in index_paths):
        sh = open_shard(p)
        df = sh.frames.sort_values(["path_id", "step"], kind="stable").reset_index(drop=True)
        if len(df) == 0:
            continue
        for m in modalities:
            if m not in sh.modalities:
                raise ContainerError(f"{p}: modality {m!r} missing; the shard holds {sh.modalities} "
                                     f"(render the dataset with modalities including {m!r})")
            full = sh.read_all(m)
            f = df["frame"].to_numpy()
            arrays[m].append(full if np.array_equal(f, np.arange(len(full))) else full[f])
        tables.append(df)
    if not tables:
        return pd.DataFrame(), {m: None for m in modalities}
    return pd.concat(tables, ignore_index=True), {m: np.concatenate(v) for m, v in arrays.items()}
