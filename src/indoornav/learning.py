"""Imitation-learning plumbing shared by the policies of :mod:`indoornav.nav`: the rendered
frames in memory (:class:`FrameArrays`, :func:`load_frames`), the point goal and depth
encodings, deterministic and resumable checkpoints (written atomically after every epoch;
``last.pt`` of another format is set aside, not fatal), the metrics CSV and training curve.

Training is deterministic on the CPU: each epoch's shuffling and any randomness derive from
``derive_seed(seed, "train", tag, epoch)``, so resuming from ``last.pt`` reproduces an
uninterrupted run bit for bit. The models and their training are :mod:`indoornav.nav.models`
and :mod:`indoornav.nav.sequences`.
"""

from __future__ import annotations

import csv
import hashlib
import io as _io
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from .actions import BEHAVIOR_ID, BEHAVIORS, N_ACTIONS, wrap_angle
from .artifacts import atomic_path, derive_seed, versions, write_png_atomic, write_text_atomic

log = logging.getLogger(__name__)

IGNORE = -100  # target value ignored by the losses (e.g. a DAgger state without a behaviour label)
MODALITIES = ("depth", "rgb")


class LearningError(ValueError):
    """Bad input or configuration for training; the message names the file or key."""


# ----------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------

def pick_device(name: str = "auto"):
    """``learning.device``: ``auto`` (CUDA when this torch sees a device), ``cpu`` or ``cuda[:k]``.
    A CUDA device that is not there is a clear error here, not a traceback from deep in torch."""
    import torch

    from .config import ConfigError

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError) as e:
        raise ConfigError(f"config key 'learning.device': {name!r} is not a torch device ({e}); use auto, cpu or cuda[:k]") from None
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0 or (dev.index is not None and dev.index >= n):
            build = f"CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
            raise ConfigError(f"config key 'learning.device': {name!r}, but this torch {torch.__version__} ({build}) sees "
                              f"{n} CUDA device(s); use auto (CUDA when present) or cpu")
    return dev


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


METRIC_FIELDS = ("epoch", "train_loss", "train_acc", "train_bal_acc", "val_loss", "val_acc", "val_bal_acc",
                 "val_false_stop", "val_missed_stop")


def resume_from(last: Path, ident: dict, model, opt, device) -> tuple[list[dict], int]:
    """(history, first epoch to run) from ``last`` (``last.pt``) when its identity matches
    ``ident``; an unreadable file, another format or a state that does not fit the model is set
    aside as ``last.pt.unusable`` with a warning (it would block every rerun) and training
    starts from scratch; another config or dataset simply starts again."""
    if not last.is_file():
        return [], 0
    try:
        ck = load_checkpoint(last, map_location=device, required=RESUME_KEYS)
    except CheckpointError as e:  # another format or version
        _set_aside(last, str(e).split(": ", 1)[-1].split(";")[0])
        return [], 0
    if ck.get("ident") != _jsonable(ident):
        log.info("%s belongs to another config/dataset; training from scratch", last)
        return [], 0
    fresh_model = {k: v.detach().clone() for k, v in model.state_dict().items()}
    fresh_opt = opt.state_dict()
    try:
        model.load_state_dict(ck["model_state"])
        opt.load_state_dict(ck["optimizer_state"])
    except (RuntimeError, ValueError, TypeError, KeyError) as e:
        model.load_state_dict(fresh_model)
        opt.load_state_dict(fresh_opt)
        _set_aside(last, f"its state does not fit this model ({type(e).__name__}: {str(e)[:200]})")
        return [], 0
    start = int(ck["epoch"]) + 1
    log.info("resuming from %s after epoch %d", last, start - 1)
    return list(ck["metrics"]), start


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
