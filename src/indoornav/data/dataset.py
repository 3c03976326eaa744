"""PyTorch Datasets over rendered shards: frames (:class:`RenderedFrames`) or whole expert paths
(:class:`RenderedEpisodes`). Lazy: only the frames table is read up front; images are decoded
chunk by chunk when asked for and the last few chunks of each shard are cached. The shard files
are opened in the process that reads them, so DataLoader workers (fork or spawn) each open
their own memory map."""

from __future__ import annotations

from typing import Callable, Iterable, Sequence

import numpy as np
import torch.utils.data

from . import Shard, find_shards, point_goal

ITEM_KEYS = ("action", "prev_action", "point_goal", "pose", "K", "world_to_camera", "behavior", "path_id", "step")


def _item_arrays(df) -> dict[str, np.ndarray]:
    """Per-frame label arrays of a frames table (rows in its order)."""
    from ..actions import BEHAVIOR_ID

    n = len(df)
    nan = np.full(n, np.nan)
    col = lambda c: df[c].to_numpy(np.float64) if c in df.columns else nan  # noqa: E731 (tables of the PNG layout may lack K)
    rho, phi = point_goal(df["x"], df["y"], df["yaw"], df["goal_x"], df["goal_y"])
    K = np.zeros((n, 3, 3), np.float32)
    K[:, 0, 0], K[:, 1, 1] = col("fx"), col("fy")
    K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = col("cx"), col("cy"), 1.0
    w2c = (np.stack(df["world_to_camera"].to_numpy()).reshape(n, 3, 4) if n and "world_to_camera" in df.columns
           else np.full((n, 3, 4), np.nan))
    return {
        "action": df["action"].to_numpy(np.int64),
        "prev_action": df["prev_action"].to_numpy(np.int64),
        "point_goal": np.stack([rho, phi], 1).astype(np.float32),
        "pose": np.stack([col("x"), col("y"), col("camera_z"), col("yaw")], 1).astype(np.float32),
        "K": K,
        "world_to_camera": w2c.astype(np.float32),
        "behavior": df["behavior"].astype(str).map(lambda b: BEHAVIOR_ID.get(b, -100)).to_numpy(np.int64),
        "path_id": df["path_id"].to_numpy(np.int64),
        "step": df["step"].to_numpy(np.int64),
    }


def _image(modality: str, a: np.ndarray) -> np.ndarray:
    """Stored dtype -> what a model takes: depth float32 metres (0 = no hit), the rest as stored
    (uint8 rgb (.., H, W, 3), uint8 semantic, int32 instance / room)."""
    if modality == "depth":
        return a.astype(np.float32) * np.float32(0.001)
    return np.ascontiguousarray(a)


class _Base(torch.utils.data.Dataset):
    def __init__(self, paths, modalities: Sequence[str] = ("rgb", "depth"), areas: Iterable[str] | None = None,
                 transform: Callable[[dict], dict] | None = None, cache_chunks: int = 8) -> None:
        import pandas as pd

        self.index_paths = find_shards(paths)
        self.modalities = tuple(modalities)
        self.transform = transform
        self.shards: list[Shard] = []
        tables = []
        keep_areas = None if areas is None else set(areas)
        for p in self.index_paths:
            sh = Shard(p, cache_chunks=cache_chunks)
            missing = [m for m in self.modalities if m not in sh.modalities]
            if missing:
                raise ValueError(f"{p}: modalities {missing} not rendered (it holds {sh.modalities}); "
                                 "pick modalities= from those or render the dataset with them")
            df = sh.frames
            if keep_areas is not None:
                df = df[df["area"].astype(str).isin(keep_areas)]
            if len(df) == 0:
                continue
            df = df.sort_values(["path_id", "step"], kind="stable").reset_index(drop=True)
            df["_shard"] = len(self.shards)
            self.shards.append(sh)
            tables.append(df)
        if not tables:
            raise ValueError(f"no frames in {[str(p) for p in self.index_paths]}"
                             + (f" for areas {sorted(keep_areas)}" if keep_areas is not None else ""))
        self.table = pd.concat(tables, ignore_index=True)
        self._labels = _item_arrays(self.table)
        self._shard = self.table["_shard"].to_numpy()
        self._frame = self.table["frame"].to_numpy(np.int64)

    def _images(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        out = {}
        s = int(self._shard[rows[0]])
        for m in self.modalities:
            out[m] = _image(m, self.shards[s].read(m, self._frame[rows]))
        return out

    def _finish(self, item: dict) -> dict:
        return self.transform(item) if self.transform is not None else item


class RenderedFrames(_Base):
    """One item per rendered frame: ``{modality: image, action, prev_action, point_goal (rho,
    phi), pose (x, y, z, yaw), K (3, 3), world_to_camera (3, 4), behavior (-100 unknown),
    path_id, step}`` as numpy arrays (the default collate makes tensors of them).

    ``paths``: ``frames.parquet`` files, shard folders or any folder above them (a dataset
    variant ``results/renders/rgbd64``); ``areas`` keeps only those areas."""

    def __len__(self) -> int:
        return len(self.table)

    def __getitem__(self, i: int) -> dict:
        return self.__getitems__([i])[0]

    def __getitems__(self, indices) -> list[dict]:
        """Many frames at once (the DataLoader's batched fetch): one read per shard and chunk."""
        idx = np.asarray(indices, np.int64).reshape(-1)
        n = len(self)
        if idx.size and (idx.min() < -n or idx.max() >= n):
            raise IndexError(f"frame index out of range 0..{n - 1}")
        idx = np.where(idx < 0, idx + n, idx)
        imgs: dict[str, list] = {m: [None] * len(idx) for m in self.modalities}
        shard = self._shard[idx]
        for s in np.unique(shard):
            sel = np.flatnonzero(shard == s)
            for m in self.modalities:
                block = _image(m, self.shards[int(s)].read(m, self._frame[idx[sel]]))
                for j, a in zip(sel, block):
                    imgs[m][j] = a
        items = []
        for j, i in enumerate(idx):
            item = {m: imgs[m][j] for m in self.modalities}
            item.update({k: v[i] for k, v in self._labels.items()})
            items.append(self._finish(item))
        return items


class RenderedEpisodes(_Base):
    """One item per expert path (all its rendered frames in step order): the keys of
    :class:`RenderedFrames` with a leading time axis T, plus ``area`` and ``shard``. Paths have
    different lengths: use ``batch_size=1`` or a collate that pads."""

    def __init__(self, *args, **kw) -> None:
        super().__init__(*args, **kw)
        key = self._shard.astype(np.int64) * (1 << 32) + self.table["path_id"].to_numpy(np.int64)
        bounds = np.flatnonzero(np.r_[True, key[1:] != key[:-1], True])
        self._spans = list(zip(bounds[:-1], bounds[1:]))

    def __len__(self) -> int:
        return len(self._spans)

    def __getitem__(self, i: int) -> dict:
        a, b = self._spans[i]
        rows = np.arange(a, b)
        item = self._images(rows)
        item.update({k: v[a:b] for k, v in self._labels.items()})
        item["area"] = str(self.table["area"].iat[a])
        item["shard"] = str(self.table["shard"].iat[a])
        return self._finish(item)


def loader_throughput(ds, workers: int, batch_size: int = 64, max_batches: int | None = None) -> float:
    """Frames per second that a shuffled DataLoader over ``ds`` delivers (for the README figures)."""
    import time

    g = torch.Generator().manual_seed(0)
    dl = torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=True, num_workers=workers, generator=g,
                                     persistent_workers=False)
    t = time.perf_counter()
    n = 0
    for k, batch in enumerate(dl):
        n += len(batch["action"])
        if max_batches is not None and k + 1 >= max_batches:
            break
    return n / (time.perf_counter() - t)

