"""Imitation learning: the frames dataset, the policy network and behaviour-cloning training.

Observation (Habitat PointNav with GPS+compass): the chosen image modalities (depth in metres
clipped to ``max_depth`` and scaled to [0, 1], RGB scaled to [0, 1]), the point goal relative
to the current pose as (rho, phi) (encoded as rho / goal_scale, cos phi, sin phi) and the
previous action (``-1`` at the first step, embedded as a fifth token). Targets: the expert
action (Habitat ids, :mod:`indoornav.actions`) and the behaviour label (auxiliary head).

The policy is frame-level: CNN(images) + point goal + previous action -> MLP -> action logits
and behaviour logits. Keyframe datasets skip steps, and DAgger adds isolated states, so a GRU
over a path's frames would see gaps and states the expert never visited in sequence; the
previous action plus the exact point goal carry the short-term context the policy needs.

Training is deterministic on the CPU: each epoch's shuffling and any randomness derive from
``derive_seed(seed, "train", epoch)``, so resuming from ``last.pt`` (written atomically after
every epoch) reproduces an uninterrupted run bit for bit.
"""

from __future__ import annotations

import csv
import hashlib
import io as _io
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .actions import BEHAVIOR_ID, BEHAVIORS, N_ACTIONS, wrap_angle
from .artifacts import atomic_path, derive_seed, read_png, versions, write_png_atomic, write_text_atomic

log = logging.getLogger(__name__)

IGNORE = -100  # target value ignored by the losses (e.g. a DAgger state without a behaviour label)
MODALITIES = ("depth", "rgb")


class LearningError(ValueError):
    """Bad input or configuration for training; the message names the file or key."""


# ----------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------

MODEL_DEFAULTS: dict[str, Any] = {
    "modalities": ["depth"],
    "encoder_channels": [32, 64, 64],
    "hidden": 128,
    "aux_weight": 0.2,
    "max_depth": 10.0,
    "goal_scale": 5.0,
}

LEARNING_DEFAULTS: dict[str, Any] = {
    "train_areas": ["Area_1", "Area_2"],
    "test_areas": ["Area_3"],
    "val_fraction": 0.15,
    "epochs": 12,
    "batch_size": 128,
    "lr": 1e-3,
    "weight_decay": 1e-5,
    "device": "auto",
    "num_threads": 0,
    "dagger": {"enabled": False, "rounds": 2, "episodes_per_round": 40, "beta": 0.5, "epochs": 4, "max_steps": 300,
               "min_geodesic_m": 1.0},
}


def model_config(cfg: dict | None, where: str = "models.<name>") -> dict[str, Any]:
    """The model config with defaults filled in, validated."""
    out = dict(MODEL_DEFAULTS)
    out.update(cfg or {})
    mods = out["modalities"]
    if isinstance(mods, str):
        mods = [mods]
    mods = list(mods)
    if not mods or any(m not in MODALITIES for m in mods):
        raise LearningError(f"{where}.modalities = {out['modalities']!r}: expected a non-empty list of {MODALITIES}")
    out["modalities"] = [m for m in MODALITIES if m in mods]  # canonical order: depth then rgb
    if out.get("input_hw") is not None:
        out["input_hw"] = [int(v) for v in out["input_hw"]]
    ch = out["encoder_channels"]
    if not isinstance(ch, (list, tuple)) or not ch or any(int(c) < 1 for c in ch):
        raise LearningError(f"{where}.encoder_channels = {ch!r}: expected a list of positive ints, e.g. [32, 64, 64]")
    out["encoder_channels"] = [int(c) for c in ch]
    for key in ("hidden",):
        if int(out[key]) < 1:
            raise LearningError(f"{where}.{key} = {out[key]!r}: must be a positive int")
        out[key] = int(out[key])
    for key in ("aux_weight", "max_depth", "goal_scale"):
        v = float(out[key])
        if not math.isfinite(v) or v < 0 or (key != "aux_weight" and v == 0):
            raise LearningError(f"{where}.{key} = {out[key]!r}: must be a finite number >= 0 (> 0 for {key})")
        out[key] = v
    return out


def learning_config(cfg: dict | None, where: str = "learning") -> dict[str, Any]:
    out = json.loads(json.dumps(LEARNING_DEFAULTS))
    cfg = dict(cfg or {})
    dag = cfg.pop("dagger", None) or {}
    out.update(cfg)
    out["dagger"].update(dag)
    if not 0.0 <= float(out["val_fraction"]) < 1.0:
        raise LearningError(f"{where}.val_fraction = {out['val_fraction']!r}: must be in [0, 1)")
    for key in ("epochs", "batch_size"):
        if int(out[key]) < 1:
            raise LearningError(f"{where}.{key} = {out[key]!r}: must be a positive int")
        out[key] = int(out[key])
    if float(out["lr"]) <= 0:
        raise LearningError(f"{where}.lr = {out['lr']!r}: must be > 0")
    if str(out["device"]) not in ("auto", "cpu", "cuda") and not str(out["device"]).startswith("cuda:"):
        raise LearningError(f"{where}.device = {out['device']!r}: expected auto, cpu or cuda[:N]")
    b = float(out["dagger"]["beta"])
    if not 0.0 <= b <= 1.0:
        raise LearningError(f"{where}.dagger.beta = {b!r}: must be in [0, 1] (probability of executing the expert action)")
    return out


def pick_device(name: str = "auto"):
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


# ----------------------------------------------------------------------------------------
# Observations
# ----------------------------------------------------------------------------------------


def point_goal(x, y, yaw, goal_x, goal_y) -> tuple[np.ndarray, np.ndarray]:
    """Habitat PointGoal with GPS+compass: (rho, phi) of the goal relative to the pose.

    rho is the euclidean distance; phi the bearing of the goal in the robot frame
    (0 = straight ahead, positive = to the left, counter-clockwise), wrapped to [-pi, pi).
    """
    dx = np.asarray(goal_x, np.float64) - np.asarray(x, np.float64)
    dy = np.asarray(goal_y, np.float64) - np.asarray(y, np.float64)
    rho = np.hypot(dx, dy)
    phi = wrap_angle(np.arctan2(dy, dx) - np.asarray(yaw, np.float64))
    return rho, phi


def goal_features(rho, phi, goal_scale: float) -> np.ndarray:
    rho = np.asarray(rho, np.float64)
    phi = np.asarray(phi, np.float64)
    return np.stack([rho / goal_scale, np.cos(phi), np.sin(phi)], axis=-1).astype(np.float32)


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Float metres (0 / inf / nan = no hit) -> uint16 millimetres as stored in depth PNGs (0 = no hit)."""
    d = np.asarray(depth_m, np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


@dataclass
class FrameArrays:
    """Observations and targets of many frames, in memory."""

    goal: np.ndarray  # (N, 2) float64 rho, phi
    prev_action: np.ndarray  # (N,) int64, -1 = none
    action: np.ndarray  # (N,) int64
    behavior: np.ndarray  # (N,) int64, IGNORE where unknown
    path_key: np.ndarray  # (N,) object "area/shard/path_id"
    area: np.ndarray  # (N,) object
    depth: np.ndarray | None = None  # (N, H, W) uint16 mm
    rgb: np.ndarray | None = None  # (N, H, W, 3) uint8
    pose: np.ndarray | None = None  # (N, 3) x, y, yaw (sequence models replay maps from it)
    step: np.ndarray | None = None  # (N,) step index within the path

    def __len__(self) -> int:
        return len(self.action)

    def subset(self, idx) -> "FrameArrays":
        idx = np.asarray(idx)
        return FrameArrays(
            goal=self.goal[idx],
            prev_action=self.prev_action[idx],
            action=self.action[idx],
            behavior=self.behavior[idx],
            path_key=self.path_key[idx],
            area=self.area[idx],
            depth=None if self.depth is None else self.depth[idx],
            rgb=None if self.rgb is None else self.rgb[idx],
            pose=None if self.pose is None else self.pose[idx],
            step=None if self.step is None else self.step[idx],
        )

    @staticmethod
    def concatenate(parts: Sequence["FrameArrays"]) -> "FrameArrays":
        parts = [p for p in parts if len(p)]
        if not parts:
            raise LearningError("no frames to concatenate")

        def cat(name):
            vals = [getattr(p, name) for p in parts]
            if any(v is None for v in vals):
                return None
            return np.concatenate(vals)

        return FrameArrays(**{k: cat(k) for k in ("goal", "prev_action", "action", "behavior", "path_key", "area", "depth", "rgb",
                                                   "pose", "step")})

    def content_hash(self) -> str:
        h = hashlib.sha256()
        for name in ("goal", "prev_action", "action", "behavior", "depth", "rgb"):
            v = getattr(self, name)
            if v is not None:
                h.update(name.encode())
                h.update(np.ascontiguousarray(v).tobytes())
        h.update("\n".join(map(str, self.path_key)).encode())
        return h.hexdigest()


FRAME_COLUMNS = ("area", "shard", "path_id", "step", "x", "y", "yaw", "action", "prev_action", "behavior", "goal_x", "goal_y")


def load_frames(index_paths: Sequence[str | os.PathLike], modalities: Sequence[str]) -> FrameArrays:
    """Read rendered shards (their ``frames.parquet`` and the ``frames.zarr.zip`` beside it, or
    PNG files of the earlier layout) into memory (uint8 / uint16 arrays), via :mod:`indoornav.data`."""
    from .data import ContainerError, open_shard

    parts = []
    for p in sorted(str(p) for p in index_paths):
        p = Path(p)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: frames index missing (run the renders stage first)")
        sh = open_shard(p)
        df = sh.frames
        missing = [c for c in FRAME_COLUMNS if c not in df.columns] + [m for m in modalities if m not in sh.modalities]
        if missing:
            raise LearningError(
                f"{p}: columns {missing} missing; a frames.parquet needs {list(FRAME_COLUMNS)} plus, per modality "
                f"used ({list(modalities)}), an array in its container (or a PNG file-name column)"
            )
        if len(df) == 0:
            continue
        df = df.sort_values(["path_id", "step"], kind="stable").reset_index(drop=True)
        bad = sorted(set(df["behavior"].astype(str)) - set(BEHAVIORS) - {""})
        if bad:
            raise LearningError(f"{p}: unknown behaviour labels {bad}; expected one of {BEHAVIORS}")
        acts = df["action"].to_numpy(np.int64)
        if acts.min() < 0 or acts.max() >= N_ACTIONS:
            raise LearningError(f"{p}: column 'action' holds ids outside 0..{N_ACTIONS - 1} (Habitat ids)")
        rho, phi = point_goal(df["x"], df["y"], df["yaw"], df["goal_x"], df["goal_y"])
        arr = FrameArrays(
            goal=np.stack([rho, phi], axis=1),
            prev_action=df["prev_action"].to_numpy(np.int64),
            action=acts,
            behavior=df["behavior"].astype(str).map(lambda b: BEHAVIOR_ID.get(b, IGNORE)).to_numpy(np.int64),
            path_key=(df["area"].astype(str) + "/" + df["shard"].astype(str) + "/" + df["path_id"].astype(str)).to_numpy(object),
            area=df["area"].astype(str).to_numpy(object),
            pose=df[["x", "y", "yaw"]].to_numpy(np.float64),
            step=df["step"].to_numpy(np.int64),
        )
        frames = df["frame"].to_numpy()
        for m, dtype, ndim in (("depth", np.uint16, 3), ("rgb", np.uint8, 4)):
            if m not in modalities:
                continue
            try:
                imgs = sh.read_all(m) if np.array_equal(frames, np.arange(len(sh))) else sh.read(m, frames)
            except ContainerError as e:
                raise LearningError(str(e)) from e
            if imgs.dtype != dtype or imgs.ndim != ndim:
                raise LearningError(f"{p}: {m} images must be {np.dtype(dtype).name} "
                                    f"({'millimetres' if m == 'depth' else '3 channels'}), got {imgs.dtype} {imgs.shape[1:]}")
            setattr(arr, m, imgs)
        parts.append(arr)
    if not parts:
        raise LearningError(f"no frames in {list(map(str, index_paths))}")
    return FrameArrays.concatenate(parts)


def split_by_path(data: FrameArrays, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (train, val): a seeded fraction of the *paths* is held out for validation."""
    keys = np.array(sorted(set(data.path_key)), dtype=object)
    rng = np.random.default_rng(derive_seed(seed, "val_split"))
    n_val = int(round(val_fraction * len(keys)))
    if val_fraction > 0 and len(keys) > 1:
        n_val = min(max(n_val, 1), len(keys) - 1)
    else:
        n_val = 0
    val_keys = set(rng.permutation(keys)[:n_val].tolist())
    is_val = np.array([k in val_keys for k in data.path_key], dtype=bool)
    return np.nonzero(~is_val)[0], np.nonzero(is_val)[0]


def make_inputs(data: FrameArrays, idx, mcfg: dict, device=None) -> dict:
    """Model input tensors for the frames ``idx``."""
    import torch

    idx = np.asarray(idx)
    chans = []
    if "depth" in mcfg["modalities"]:
        if data.depth is None:
            raise LearningError("model uses depth but the data holds no depth images")
        d = data.depth[idx].astype(np.float32) / 1000.0
        d = np.where(d <= 0, mcfg["max_depth"], d)  # no hit = far away
        chans.append(np.clip(d, 0, mcfg["max_depth"])[:, None] / mcfg["max_depth"])
    if "rgb" in mcfg["modalities"]:
        if data.rgb is None:
            raise LearningError("model uses rgb but the data holds no rgb images")
        chans.append(data.rgb[idx].transpose(0, 3, 1, 2).astype(np.float32) / 255.0)
    img = np.concatenate(chans, axis=1)
    g = goal_features(data.goal[idx, 0], data.goal[idx, 1], mcfg["goal_scale"])
    pa = data.prev_action[idx].copy()
    pa[pa < 0] = N_ACTIONS  # "no previous action" token
    out = {
        "image": torch.from_numpy(np.ascontiguousarray(img)),
        "goal": torch.from_numpy(g),
        "prev_action": torch.from_numpy(pa.astype(np.int64)),
    }
    if device is not None:
        out = {k: v.to(device) for k, v in out.items()}
    return out


def _torch_dataset_cls():
    import torch

    class FrameDataset(torch.utils.data.Dataset):
        """A torch Dataset over in-memory frames: item = (inputs dict, action, behaviour)."""

        def __init__(self, data: FrameArrays, mcfg: dict, indices=None):
            self.data = data
            self.mcfg = model_config(mcfg)
            self.indices = np.arange(len(data)) if indices is None else np.asarray(indices)

        def __len__(self):
            return len(self.indices)

        def __getitem__(self, i):
            j = self.indices[i : i + 1]
            x = {k: v[0] for k, v in make_inputs(self.data, j, self.mcfg).items()}
            return x, int(self.data.action[j[0]]), int(self.data.behavior[j[0]])

    return FrameDataset


def FrameDataset(data: FrameArrays, mcfg: dict, indices=None):
    """torch Dataset over in-memory frames (see :func:`load_frames`)."""
    return _torch_dataset_cls()(data, mcfg, indices)


# ----------------------------------------------------------------------------------------
# Model
# ----------------------------------------------------------------------------------------


def build_model(mcfg: dict, input_hw: tuple[int, int] | None = None):
    """The policy network; ``input_hw`` (image height, width) defaults to ``mcfg["input_hw"]``."""
    import torch
    from torch import nn

    mcfg = model_config(mcfg)
    hw = input_hw or mcfg.get("input_hw")
    if hw is None:
        raise LearningError("build_model needs the image size (input_hw), e.g. (64, 64)")
    fh, fw = int(hw[0]), int(hw[1])
    in_ch = (1 if "depth" in mcfg["modalities"] else 0) + (3 if "rgb" in mcfg["modalities"] else 0)

    class NavPolicy(nn.Module):
        def __init__(self):
            super().__init__()
            layers: list[nn.Module] = []
            c = in_ch
            for k, co in enumerate(mcfg["encoder_channels"]):
                ks = 5 if k == 0 else 3
                layers += [nn.Conv2d(c, co, ks, stride=2, padding=ks // 2), nn.ReLU(inplace=True)]
                c = co
            oh, ow = fh, fw
            for k in range(len(mcfg["encoder_channels"])):
                ks = 5 if k == 0 else 3
                oh, ow = (oh + 2 * (ks // 2) - ks) // 2 + 1, (ow + 2 * (ks // 2) - ks) // 2 + 1
            # pool down to at most 4 x 4 cells (a fixed window: cheaper than adaptive pooling)
            ph, pw = max(1, oh // 4), max(1, ow // 4)
            if ph > 1 or pw > 1:
                layers.append(nn.AvgPool2d((ph, pw)))
                oh, ow = oh // ph, ow // pw
            layers.append(nn.Flatten())
            self.encoder = nn.Sequential(*layers)
            h = mcfg["hidden"]
            self.img_fc = nn.Sequential(nn.Linear(c * oh * ow, h), nn.ReLU(inplace=True))
            self.goal_fc = nn.Sequential(nn.Linear(3, 32), nn.ReLU(inplace=True))
            self.prev_emb = nn.Embedding(N_ACTIONS + 1, 16)
            self.core = nn.Sequential(nn.Linear(h + 48, h), nn.ReLU(inplace=True), nn.Linear(h, h), nn.ReLU(inplace=True))
            self.action_head = nn.Linear(h, N_ACTIONS)
            self.behavior_head = nn.Linear(h, len(BEHAVIORS))

        def forward(self, image, goal, prev_action):
            z = torch.cat([self.img_fc(self.encoder(image)), self.goal_fc(goal), self.prev_emb(prev_action)], dim=1)
            z = self.core(z)
            return self.action_head(z), self.behavior_head(z)

    return NavPolicy()


def class_weights(labels: np.ndarray, n_classes: int) -> np.ndarray:
    """Inverse-frequency weights N / (K * n_k) over the classes present (0 for absent ones)."""
    lab = labels[labels >= 0]
    counts = np.bincount(lab, minlength=n_classes).astype(np.float64)
    present = counts > 0
    w = np.zeros(n_classes)
    w[present] = counts.sum() / (present.sum() * counts[present])
    return w.astype(np.float32)


# ----------------------------------------------------------------------------------------
# Training
# ----------------------------------------------------------------------------------------


def _set_determinism(threads: int = 0) -> None:
    import torch

    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True, warn_only=True)
    if threads and threads > 0:
        torch.set_num_threads(int(threads))


def _canonical(obj):
    """A copy whose serialisation depends only on its values: fresh containers, interned
    strings, tensors cloned into storages of their own. (Pickle memoises shared objects, so an
    object graph rebuilt by a resumed run would otherwise give other bytes for equal content.)"""
    import sys

    import torch

    if torch.is_tensor(obj):
        return obj.detach().clone().contiguous()
    if isinstance(obj, dict):
        return {(sys.intern(k) if isinstance(k, str) else k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_canonical(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_canonical(v) for v in obj)
    if isinstance(obj, str):
        return sys.intern(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _save_torch_atomic(obj, path: Path) -> None:
    import torch

    buf = _io.BytesIO()
    torch.save(_canonical(obj), buf)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())


class CheckpointError(LearningError):
    """A checkpoint this version cannot use (unreadable, foreign, or lacking keys); the message says which."""


# What a policy checkpoint must hold (LearnedPolicy, DAgger), and what resuming from last.pt needs.
CHECKPOINT_KEYS = ("model_config", "model_state", "metrics")
RESUME_KEYS = ("ident", "model_state", "optimizer_state", "epoch", "metrics")


def load_checkpoint(path: str | os.PathLike, map_location="cpu", required: Sequence[str] = CHECKPOINT_KEYS) -> dict:
    """The checkpoint dict at ``path``; CheckpointError names the file and what is wrong when it
    cannot be read, is not an indoornav checkpoint, or lacks one of the ``required`` keys."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint missing (run the train rule first)")
    try:
        ck = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:  # torch raises many types for a damaged or foreign file
        raise CheckpointError(f"{path}: unreadable checkpoint ({type(e).__name__}: {' '.join(str(e).split())}); delete it and rerun "
                              "the train rule") from None
    if not isinstance(ck, dict):
        raise CheckpointError(f"{path}: not an indoornav checkpoint (a {type(ck).__name__}, expected a dict with "
                              f"{', '.join(required)}); delete it and rerun the train rule")
    missing = [k for k in required if k not in ck]
    if missing:
        written = (ck.get("versions") or {}).get("indoornav", "an unknown version") if isinstance(
            ck.get("versions"), dict) else "an unknown version"
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)} (written by indoornav {written}; this "
                              "version needs them); delete it and rerun the train rule to retrain")
    return ck


def _set_aside(path: Path, why: str) -> None:
    """Move an unusable last.pt out of the way (kept for inspection) so training starts again."""
    dest = path.with_name(path.name + ".unusable")
    os.replace(path, dest)
    log.warning("%s: %s; set aside as %s, training from scratch", path, why, dest.name)


def _run_epoch(model, data, idx, mcfg, aw, bw, device, batch_size, optimizer=None, gen=None):
    """One pass; returns (loss, acc, balanced acc). Trains when ``optimizer`` is given."""
    import torch
    import torch.nn.functional as F

    train = optimizer is not None
    model.train(train)
    if train:
        order = idx[torch.randperm(len(idx), generator=gen).numpy()]
    else:
        order = idx
    tot_loss = 0.0
    n = 0
    correct = np.zeros(N_ACTIONS)
    count = np.zeros(N_ACTIONS)
    aux = mcfg["aux_weight"]
    with torch.set_grad_enabled(train):
        for s in range(0, len(order), batch_size):
            b = order[s : s + batch_size]
            x = make_inputs(data, b, mcfg, device)
            ya = torch.from_numpy(data.action[b]).to(device)
            yb = torch.from_numpy(data.behavior[b]).to(device)
            la, lb = model(**x)
            loss = F.cross_entropy(la, ya, weight=aw)
            if aux > 0 and bool((yb >= 0).any()):
                loss = loss + aux * F.cross_entropy(lb, yb, weight=bw, ignore_index=IGNORE)
            if train:
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
            tot_loss += float(loss.detach()) * len(b)
            n += len(b)
            pred = la.argmax(1).cpu().numpy()
            t = data.action[b]
            np.add.at(count, t, 1)
            np.add.at(correct, t, pred == t)
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    acc = correct.sum() / count.sum()
    present = count > 0
    bal = float(np.mean(correct[present] / count[present]))
    return tot_loss / n, float(acc), bal


METRIC_FIELDS = ("epoch", "train_loss", "train_acc", "train_bal_acc", "val_loss", "val_acc", "val_bal_acc")


def train_policy(
    data: FrameArrays,
    out_dir: str | os.PathLike,
    mcfg: dict,
    lcfg: dict,
    seed: int,
    *,
    epochs: int | None = None,
    init_state: dict | None = None,
    tag: str = "bc",
    extra_meta: dict | None = None,
    stop_after_epoch: int | None = None,
) -> dict:
    """Behaviour cloning on ``data``; writes ``last.pt`` after every epoch and returns the final checkpoint dict.

    Resumes from ``out_dir/last.pt`` when its config, seed and dataset hash match. ``init_state``
    (a model state dict) starts from given weights (DAgger fine-tuning). ``stop_after_epoch``
    returns early (tests of interruption).
    """
    import torch

    mcfg = model_config(mcfg)
    lcfg = learning_config(lcfg)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _set_determinism(int(lcfg.get("num_threads") or 0))
    device = pick_device(str(lcfg["device"]))
    epochs = int(epochs if epochs is not None else lcfg["epochs"])
    bs = int(lcfg["batch_size"])
    dhash = data.content_hash()
    tr, va = split_by_path(data, float(lcfg["val_fraction"]), seed)
    if len(tr) == 0:
        raise LearningError("no training frames after the validation split; lower learning.val_fraction")
    aw_np = class_weights(data.action[tr], N_ACTIONS)
    bw_np = class_weights(data.behavior[tr], len(BEHAVIORS))
    aw = torch.from_numpy(aw_np).to(device)
    bw = torch.from_numpy(bw_np).to(device)

    img = data.depth if data.depth is not None else data.rgb
    mcfg = dict(mcfg, input_hw=[int(img.shape[1]), int(img.shape[2])])
    torch.manual_seed(derive_seed(seed, "init", tag))
    model = build_model(mcfg).to(device)
    if init_state is not None:
        model.load_state_dict(init_state)
    opt = torch.optim.Adam(model.parameters(), lr=float(lcfg["lr"]), weight_decay=float(lcfg["weight_decay"]))
    ident = {
        "model_config": mcfg,
        "train_config": {k: lcfg[k] for k in ("val_fraction", "batch_size", "lr", "weight_decay")} | {"epochs": epochs},
        "seed": int(seed),
        "dataset_hash": dhash,
        "tag": tag,
        "init_hash": _state_hash(init_state) if init_state is not None else None,
    }
    history: list[dict] = []
    start = 0
    last = out_dir / "last.pt"
    if last.is_file():
        try:
            ck = load_checkpoint(last, map_location=device, required=RESUME_KEYS)
        except CheckpointError as e:  # another format or version: it would block every rerun
            _set_aside(last, str(e).split(": ", 1)[-1].split(";")[0])
            ck = None
        if ck is not None and ck.get("ident") == _jsonable(ident):
            fresh_model = {k: v.detach().clone() for k, v in model.state_dict().items()}
            fresh_opt = opt.state_dict()
            try:
                model.load_state_dict(ck["model_state"])
                opt.load_state_dict(ck["optimizer_state"])
                history = list(ck["metrics"])
                start = int(ck["epoch"]) + 1
                log.info("resuming from %s after epoch %d", last, start - 1)
            except (RuntimeError, ValueError, TypeError, KeyError) as e:
                model.load_state_dict(fresh_model)
                opt.load_state_dict(fresh_opt)
                history, start = [], 0
                _set_aside(last, f"its state does not fit this model ({type(e).__name__}: {str(e)[:200]})")
        elif ck is not None:
            log.info("%s belongs to another config/dataset; training from scratch", last)
    for epoch in range(start, epochs):
        torch.manual_seed(derive_seed(seed, "train", tag, epoch))
        gen = torch.Generator().manual_seed(derive_seed(seed, "shuffle", tag, epoch))
        tl, ta, tb = _run_epoch(model, data, tr, mcfg, aw, bw, device, bs, opt, gen)
        vl, vacc, vb = _run_epoch(model, data, va, mcfg, aw, bw, device, bs) if len(va) else (float("nan"),) * 3
        row = dict(zip(METRIC_FIELDS, (epoch, tl, ta, tb, vl, vacc, vb)))
        history.append(row)
        log.info("%s epoch %d: train loss %.4f acc %.3f | val loss %.4f acc %.3f bal %.3f", tag, epoch, tl, ta, vl, vacc, vb)
        ck = _checkpoint_dict(model, opt, ident, epoch, history, aw_np, len(tr), len(va), extra_meta)
        _save_torch_atomic(ck, last)
        if stop_after_epoch is not None and epoch >= stop_after_epoch:
            return ck
    if start >= epochs:  # nothing left to do: the loaded state is final
        ck = _checkpoint_dict(model, opt, ident, epochs - 1, history, aw_np, len(tr), len(va), extra_meta)
    return ck


def _jsonable(o):
    return json.loads(json.dumps(o, sort_keys=True, default=str))


def _state_hash(state: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].detach().cpu().numpy().tobytes())
    return h.hexdigest()


def _checkpoint_dict(model, opt, ident, epoch, history, aw_np, n_train, n_val, extra_meta):
    return {
        "ident": _jsonable(ident),
        "model_config": ident["model_config"],
        "model_state": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "optimizer_state": opt.state_dict(),
        "epoch": int(epoch),
        "metrics": list(history),
        "seed": ident["seed"],
        "dataset_hash": ident["dataset_hash"],
        "action_weights": aw_np.tolist(),
        "n_train": int(n_train),
        "n_val": int(n_val),
        "versions": versions(),
        "meta": dict(extra_meta or {}),
    }


def finish_outputs(ck: dict, out_dir: str | os.PathLike, checkpoint_path: str | os.PathLike | None = None) -> dict[str, Path]:
    """Write checkpoint.pt, metrics.csv and curve.png for a finished training."""
    out_dir = Path(out_dir)
    paths = {
        "checkpoint": Path(checkpoint_path) if checkpoint_path else out_dir / "checkpoint.pt",
        "metrics": out_dir / "metrics.csv",
        "curve": out_dir / "curve.png",
    }
    _save_torch_atomic(ck, paths["checkpoint"])
    write_metrics_csv(ck["metrics"], paths["metrics"])
    write_png_atomic(paths["curve"], draw_curve(ck["metrics"]))
    return paths


def write_metrics_csv(history: list[dict], path: str | os.PathLike) -> None:
    buf = _io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(METRIC_FIELDS) + [k for k in (history[0] if history else {}) if k not in METRIC_FIELDS], lineterminator="\n")
    w.writeheader()
    for r in history:
        w.writerow({k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())


def draw_curve(history: list[dict], width: int = 640, height: int = 360) -> np.ndarray:
    """Training curve (loss left axis, accuracy right) drawn with cv2: train solid, val thin."""
    import cv2

    img = np.full((height, width, 3), 255, np.uint8)
    L, R, T, B = 50, 50, 30, 40
    cv2.rectangle(img, (L, T), (width - R, height - B), (0, 0, 0), 1)
    n = len(history)
    if n == 0:
        return img
    ep = np.array([r["epoch"] for r in history], float)
    x0, x1 = ep.min(), max(ep.max(), ep.min() + 1)

    def px(e):
        return int(round(L + (e - x0) / (x1 - x0) * (width - L - R)))

    losses = np.array([[r["train_loss"], r["val_loss"]] for r in history], float)
    lmax = np.nanmax(losses) if np.isfinite(losses).any() else 1.0
    lmax = lmax if lmax > 0 else 1.0

    def py(v, vmax):
        return int(round(height - B - v / vmax * (height - T - B)))

    series = [
        ("train_loss", lmax, (200, 40, 40), 2),
        ("val_loss", lmax, (240, 140, 140), 1),
        ("train_acc", 1.0, (40, 40, 200), 2),
        ("val_acc", 1.0, (140, 140, 240), 1),
    ]
    for key, vmax, col, th in series:
        pts = [(px(r["epoch"]), py(r[key], vmax)) for r in history if np.isfinite(r[key])]
        if len(pts) >= 2:
            cv2.polylines(img, [np.array(pts, np.int32).reshape(-1, 1, 2)], False, col, th, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, p, 2, col, -1)
    f = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, f"loss (max {lmax:.2f})", (5, 20), f, 0.45, (200, 40, 40), 1, cv2.LINE_AA)
    cv2.putText(img, "accuracy (0-1)", (width - 140, 20), f, 0.45, (40, 40, 200), 1, cv2.LINE_AA)
    cv2.putText(img, "epoch", (width // 2 - 20, height - 10), f, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{int(x0)}", (L - 5, height - B + 15), f, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{int(x1)}", (width - R - 10, height - B + 15), f, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "solid: train  thin: val", (L + 5, T + 15), f, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    return img


# ----------------------------------------------------------------------------------------
# Inference
# ----------------------------------------------------------------------------------------


class LearnedPolicy:
    """A trained network as a closed-loop policy (greedy argmax over action logits)."""

    needs_obs = True

    def __init__(self, ck: dict, device: str = "auto"):
        import torch

        self.mcfg = model_config(ck["model_config"])
        self.device = pick_device(device)
        self.model = build_model(self.mcfg).to(self.device)
        self.model.load_state_dict(ck["model_state"])
        self.model.eval()
        self.modalities = tuple(self.mcfg["modalities"])
        self._torch = torch

    @staticmethod
    def from_checkpoint(path, device: str = "auto") -> "LearnedPolicy":
        return LearnedPolicy(load_checkpoint(path), device)

    def logits(self, data: FrameArrays, idx=None) -> np.ndarray:
        idx = np.arange(len(data)) if idx is None else np.asarray(idx)
        out = []
        with self._torch.no_grad():
            for s in range(0, len(idx), 512):
                x = make_inputs(data, idx[s : s + 512], self.mcfg, self.device)
                la, _ = self.model(**x)
                out.append(la.cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, N_ACTIONS), np.float32)

    def act_batch(self, goal_rho_phi, prev_action, depth_mm=None, rgb=None) -> np.ndarray:
        return self.logits_batch(goal_rho_phi, prev_action, depth_mm, rgb).argmax(1).astype(np.int64)

    def logits_batch(self, goal_rho_phi, prev_action, depth_mm=None, rgb=None) -> np.ndarray:
        """Action logits for (rho, phi) goals, previous actions and encoded images (uint16 mm / uint8)."""
        n = len(prev_action)
        fa = FrameArrays(
            goal=np.asarray(goal_rho_phi, np.float64).reshape(n, 2),
            prev_action=np.asarray(prev_action, np.int64),
            action=np.zeros(n, np.int64),
            behavior=np.zeros(n, np.int64),
            path_key=np.zeros(n, object),
            area=np.zeros(n, object),
            depth=depth_mm,
            rgb=rgb,
        )
        return self.logits(fa)


# ----------------------------------------------------------------------------------------
# Stage entry point
# ----------------------------------------------------------------------------------------


def train_stage(
    frames: Sequence[str | os.PathLike],
    checkpoint_path: str | os.PathLike,
    model_cfg: dict,
    learning_cfg: dict,
    seed: int,
    dataset: str = "",
    model_name: str = "",
    stop_after_epoch: int | None = None,
) -> dict:
    """The ``train`` rule: behaviour cloning on the frames of the training areas.

    Frames whose area is not in ``learning.train_areas`` are rejected (the test area must
    stay unseen).
    """
    mcfg = model_config(model_cfg, f"models.{model_name or '<name>'}")
    lcfg = learning_config(learning_cfg)
    checkpoint_path = Path(checkpoint_path)
    data = load_frames(frames, mcfg["modalities"])
    leak = sorted(set(data.area) & set(lcfg["test_areas"]))
    if leak:
        raise LearningError(
            f"training frames include test areas {leak} (learning.test_areas); the train rule must only get "
            f"frames of learning.train_areas = {lcfg['train_areas']}"
        )
    meta = {"dataset": dataset, "model": model_name, "areas": sorted(set(data.area)), "n_frames": len(data), "variant": "bc"}
    ck = train_policy(data, checkpoint_path.parent, mcfg, lcfg, seed, tag="bc", extra_meta=meta, stop_after_epoch=stop_after_epoch)
    if stop_after_epoch is not None and ck["epoch"] < lcfg["epochs"] - 1:
        return ck
    finish_outputs(ck, checkpoint_path.parent, checkpoint_path)
    return ck
