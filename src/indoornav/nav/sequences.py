"""Episodes as sequences, and recurrent training by truncated back-propagation through time.

:class:`Sequences` holds many episodes' steps back to back (``offsets`` mark the episodes):
the point goal (rho, phi), the previous action, the expert's action and its tie mask (the
actions as good as it, :meth:`indoornav.nav.expert.PathExpert.action_set`), the behaviour
label, the pose and the observations the model reads (depth uint16 mm, egocentric map
uint8). Demonstrations come from the rendered dataset (:func:`from_frames`, relabelled with
the one expert); DAgger adds the policy's own episodes, labelled by the same expert.

Training (:func:`train_sequences`): each epoch shuffles the episodes (seeded), batches
``batch_episodes`` of them, and runs the GRU over chunks of ``bptt`` steps, carrying the
hidden state across chunks but not the gradient. The loss is the negative log of the
probability mass on the tied expert actions (soft targets), optionally weighted per expert
action (inverse frequency capped at ``learning.action_weight_cap``; the default 1 weighs every
step alike: capped at 10, DAgger's closed-loop success on the unseen Area_3 fell from 0.33 to
0.0), plus an auxiliary behaviour loss.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..actions import N_ACTIONS, STOP

log = logging.getLogger(__name__)
IGNORE = -100


@dataclass
class Sequences:
    offsets: np.ndarray  # (E + 1,) int64
    key: np.ndarray  # (E,) object
    area: np.ndarray  # (E,) object
    goal: np.ndarray  # (N, 2) rho, phi
    prev_action: np.ndarray  # (N,) int64, -1 at the first step
    action: np.ndarray  # (N,) int64 expert action
    ties: np.ndarray  # (N, 4) bool
    behavior: np.ndarray  # (N,) int64, IGNORE where unknown
    pose: np.ndarray  # (N, 3)
    depth: np.ndarray | None = None  # (N, H, W) uint16 mm
    egomap: np.ndarray | None = None  # (N, C, S, S) uint8
    subgoal: np.ndarray | None = None  # (N, 2) short-term goal of the map's planner (rho, phi)
    plan_action: np.ndarray | None = None  # (N,) the action the map's planner proposes (heading rule)
    command: np.ndarray | None = None  # (N,) behaviour command (roomnav.COMMANDS) of a behaviour-conditioned policy

    @property
    def n_episodes(self) -> int:
        return len(self.key)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def episode(self, i: int) -> slice:
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def select(self, episodes) -> "Sequences":
        episodes = np.asarray(episodes, np.int64)
        idx = np.concatenate([np.arange(self.offsets[i], self.offsets[i + 1]) for i in episodes]) if len(episodes) else np.zeros(0, np.int64)
        lens = np.diff(self.offsets)[episodes]
        return Sequences(
            offsets=np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
            key=self.key[episodes], area=self.area[episodes],
            **{f.name: (None if getattr(self, f.name) is None else getattr(self, f.name)[idx])
               for f in fields(self) if f.name not in ("offsets", "key", "area")},
        )

    @staticmethod
    def concatenate(parts: Sequence["Sequences"]) -> "Sequences":
        parts = [p for p in parts if p.n_episodes]
        if not parts:
            raise ValueError("no episodes to concatenate")
        lens = np.concatenate([np.diff(p.offsets) for p in parts])
        out: dict[str, Any] = {"offsets": np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)}
        for f in fields(Sequences):
            if f.name == "offsets":
                continue
            vals = [getattr(p, f.name) for p in parts]
            out[f.name] = None if any(v is None for v in vals) else np.concatenate(vals)
        return Sequences(**out)

    def content_hash(self) -> str:
        h = hashlib.sha256()
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            h.update(f.name.encode())
            if v.dtype == object:
                h.update("\n".join(map(str, v)).encode())
            else:
                h.update(np.ascontiguousarray(v).tobytes())
        return h.hexdigest()


class SequenceBuilder:
    """Accumulates steps of many episodes (in any interleaving) into :class:`Sequences`."""

    def __init__(self):
        self.eps: dict[Any, dict[str, list]] = {}
        self.meta: dict[Any, tuple[str, str]] = {}

    def add(self, ep, key: str, area: str, **step) -> None:
        d = self.eps.setdefault(ep, {})
        self.meta.setdefault(ep, (key, area))
        for k, v in step.items():
            d.setdefault(k, []).append(v)

    def build(self) -> Sequences:
        order = sorted(self.eps, key=lambda e: self.meta[e][0])
        lens = [len(self.eps[e]["action"]) for e in order]
        out: dict[str, Any] = {
            "offsets": np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
            "key": np.array([self.meta[e][0] for e in order], dtype=object),
            "area": np.array([self.meta[e][1] for e in order], dtype=object),
        }
        dtypes = {"goal": np.float64, "prev_action": np.int64, "action": np.int64, "ties": bool, "behavior": np.int64,
                  "pose": np.float64, "depth": np.uint16, "egomap": np.uint8, "subgoal": np.float64,
                  "plan_action": np.int64, "command": np.int64}
        for name, dt in dtypes.items():
            if order and name in self.eps[order[0]]:
                out[name] = np.concatenate([np.asarray(self.eps[e][name], dt).reshape(len(self.eps[e][name]), *np.shape(self.eps[e][name][0])) for e in order])
            else:
                out[name] = None
        if out["behavior"] is None:
            out["behavior"] = np.full(int(out["offsets"][-1]), IGNORE, np.int64)
        return Sequences(**out)


# ----------------------------------------------------------------------------------------
# Training
# ----------------------------------------------------------------------------------------


def split_episodes(seqs: Sequences, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    from ..artifacts import derive_seed

    keys = np.array(sorted(set(seqs.key)), dtype=object)
    rng = np.random.default_rng(derive_seed(seed, "val_split"))
    n_val = int(round(val_fraction * len(keys)))
    n_val = min(max(n_val, 1), len(keys) - 1) if val_fraction > 0 and len(keys) > 1 else 0
    val = set(rng.permutation(keys)[:n_val].tolist())
    is_val = np.array([k in val for k in seqs.key])
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def action_weights(seqs: Sequences, episodes, cap: float = 10.0) -> np.ndarray:
    idx = np.concatenate([np.arange(seqs.offsets[i], seqs.offsets[i + 1]) for i in episodes]) if len(episodes) else []
    counts = np.bincount(seqs.action[idx], minlength=N_ACTIONS).astype(np.float64) if len(idx) else np.ones(N_ACTIONS)
    present = counts > 0
    w = np.zeros(N_ACTIONS)
    w[present] = counts.sum() / (present.sum() * counts[present])
    w = np.minimum(w / max(w[present].min(), 1e-12), cap)
    return w.astype(np.float32)


def _padded(seqs: Sequences, episodes, t0: int, T: int, mcfg: dict) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps t0 .. t0+T of the given episodes, padded: (arrays, mask, action, ties, behaviour)."""
    B = len(episodes)
    idx = np.zeros((B, T), np.int64)
    mask = np.zeros((B, T), bool)
    for b, e in enumerate(episodes):
        s, n = int(seqs.offsets[e]), int(seqs.offsets[e + 1] - seqs.offsets[e])
        k = max(0, min(T, n - t0))
        if k:
            idx[b, :k] = np.arange(s + t0, s + t0 + k)
            mask[b, :k] = True
        if k < T:
            idx[b, k:] = s  # any valid row; masked out
    arrs = {"goal": seqs.goal[idx], "prev_action": seqs.prev_action[idx]}
    if "depth" in mcfg["inputs"]:
        arrs["depth"] = seqs.depth[idx]
    if "egomap" in mcfg["inputs"]:
        arrs["egomap"] = seqs.egomap[idx]
        arrs["subgoal"] = seqs.subgoal[idx]
        arrs["plan_action"] = seqs.plan_action[idx]
    if "command" in mcfg["inputs"]:
        arrs["command"] = seqs.command[idx]
    return arrs, mask, seqs.action[idx], seqs.ties[idx], seqs.behavior[idx]


def run_epoch(model, seqs: Sequences, episodes, mcfg: dict, lcfg: dict, aw, device, optimizer=None, gen=None) -> dict:
    """One pass over ``episodes`` (training when ``optimizer``); returns loss, accuracy (argmax
    in the tie set), balanced accuracy and the learned-STOP error rates."""
    import torch

    from .models import to_batch

    train = optimizer is not None
    model.train(train)
    episodes = np.asarray(episodes, np.int64)
    if train:
        episodes = episodes[torch.randperm(len(episodes), generator=gen).numpy()]
    else:  # evaluation: longest first, fewer padded steps
        lens = np.diff(seqs.offsets)[episodes]
        episodes = episodes[np.argsort(-lens, kind="stable")]
    B = int(lcfg["batch_episodes"])
    T = int(lcfg["bptt"])
    aux = float(mcfg["aux_weight"])
    tot, n = 0.0, 0
    correct = np.zeros(N_ACTIONS)
    count = np.zeros(N_ACTIONS)
    false_stop = far = missed_stop = stops = 0
    with torch.set_grad_enabled(train):
        for s in range(0, len(episodes), B):
            eb = episodes[s : s + B]
            L = int(np.diff(seqs.offsets)[eb].max())
            h = None
            for t0 in range(0, L, T):
                arrs, mask, act, ties, beh = _padded(seqs, eb, t0, T, mcfg)
                x = to_batch(arrs, mcfg, device)
                la, lb, h = model(x, h)
                m = torch.from_numpy(mask).to(device)
                tmask = torch.from_numpy(ties).to(device)
                logp = torch.log_softmax(la, dim=-1)
                nll = -torch.logsumexp(logp.masked_fill(~tmask, -1e9), dim=-1)
                w = aw[torch.from_numpy(act).to(device)]
                loss = (nll * w * m).sum() / torch.clamp((w * m).sum(), min=1e-6)
                yb = torch.from_numpy(beh).to(device)
                bm = m & (yb >= 0)
                if aux > 0 and bool(bm.any()):
                    ce = torch.nn.functional.cross_entropy(lb.reshape(-1, lb.shape[-1]), torch.clamp(yb, min=0).reshape(-1),
                                                           reduction="none").reshape(yb.shape)
                    loss = loss + aux * (ce * bm).sum() / bm.sum()
                if train:
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
                    optimizer.step()
                    h = h.detach()
                k = int(mask.sum())
                tot += float(loss.detach()) * k
                n += k
                pred = la.argmax(-1).cpu().numpy()
                ok = np.take_along_axis(ties, pred[..., None], -1)[..., 0]
                a = act[mask]
                np.add.at(count, a, 1)
                np.add.at(correct, a, ok[mask])
                rho = arrs["goal"][..., 0][mask]
                p = pred[mask]
                far_m = rho > 0.3
                far += int(far_m.sum())
                false_stop += int(((p == STOP) & far_m).sum())
                stops += int((a == STOP).sum())
                missed_stop += int(((a == STOP) & (p != STOP)).sum())
    if n == 0:
        return {"loss": float("nan"), "acc": float("nan"), "bal_acc": float("nan"), "false_stop": float("nan"),
                "missed_stop": float("nan")}
    present = count > 0
    return {
        "loss": tot / n,
        "acc": float(correct.sum() / count.sum()),
        "bal_acc": float(np.mean(correct[present] / count[present])),
        "false_stop": float(false_stop / max(far, 1)),
        "missed_stop": float(missed_stop / max(stops, 1)),
    }


def train_sequences(seqs: Sequences, out_dir: str | os.PathLike, mcfg: dict, lcfg: dict, seed: int, *,
                    epochs: int | None = None, init_state: dict | None = None, tag: str = "bc",
                    extra_meta: dict | None = None, stop_after_epoch: int | None = None) -> dict:
    """Train (or fine-tune from ``init_state``) a recurrent policy; ``last.pt`` after every
    epoch, resumed when its identity (config, seed, data hash, init) matches."""
    import torch

    from .. import learning as L
    from ..artifacts import derive_seed
    from .models import build_model

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    L._set_determinism(int(lcfg.get("num_threads") or 0))
    device = L.pick_device(str(lcfg["device"]))
    epochs = int(epochs if epochs is not None else lcfg["epochs"])
    tr, va = split_episodes(seqs, float(lcfg["val_fraction"]), seed)
    if len(tr) == 0:
        raise L.LearningError("no training episodes after the validation split; lower learning.val_fraction")
    aw_np = action_weights(seqs, tr, float(lcfg.get("action_weight_cap", 1.0)))
    aw = torch.from_numpy(aw_np).to(device)
    mcfg = dict(mcfg)
    if seqs.depth is not None:
        mcfg["depth_hw"] = [int(seqs.depth.shape[1]), int(seqs.depth.shape[2])]
    if seqs.egomap is not None:
        mcfg["map_channels"], mcfg["map_size"] = int(seqs.egomap.shape[1]), int(seqs.egomap.shape[2])
    torch.manual_seed(derive_seed(seed, "init", tag))
    model = build_model(mcfg).to(device)
    if init_state is not None:
        model.load_state_dict(init_state)
    opt = torch.optim.Adam(model.parameters(), lr=float(lcfg["lr"]), weight_decay=float(lcfg["weight_decay"]))
    ident = {
        "model_config": mcfg,
        "train_config": {k: lcfg[k] for k in ("val_fraction", "batch_episodes", "bptt", "lr", "weight_decay")} | {"epochs": epochs},
        "seed": int(seed), "dataset_hash": seqs.content_hash(), "tag": tag,
        "init_hash": L._state_hash(init_state) if init_state is not None else None,
    }
    history, start = L.resume_from(out_dir / "last.pt", ident, model, opt, device)
    last = out_dir / "last.pt"
    ck = None
    for epoch in range(start, epochs):
        torch.manual_seed(derive_seed(seed, "train", tag, epoch))
        gen = torch.Generator().manual_seed(derive_seed(seed, "shuffle", tag, epoch))
        t = run_epoch(model, seqs, tr, mcfg, lcfg, aw, device, opt, gen)
        v = run_epoch(model, seqs, va, mcfg, lcfg, aw, device) if len(va) else {k: float("nan") for k in t}
        row = {"epoch": epoch, "train_loss": t["loss"], "train_acc": t["acc"], "train_bal_acc": t["bal_acc"],
               "val_loss": v["loss"], "val_acc": v["acc"], "val_bal_acc": v["bal_acc"],
               "val_false_stop": v["false_stop"], "val_missed_stop": v["missed_stop"]}
        history.append(row)
        log.info("%s epoch %d: train loss %.4f acc %.3f | val loss %.4f acc %.3f bal %.3f false-STOP %.4f",
                 tag, epoch, t["loss"], t["acc"], v["loss"], v["acc"], v["bal_acc"], v["false_stop"])
        ck = L._checkpoint_dict(model, opt, ident, epoch, history, aw_np, len(tr), len(va), extra_meta)
        L._save_torch_atomic(ck, last)
        if stop_after_epoch is not None and epoch >= stop_after_epoch:
            return ck
    if ck is None:
        ck = L._checkpoint_dict(model, opt, ident, max(epochs - 1, 0), history, aw_np, len(tr), len(va), extra_meta)
    return ck

