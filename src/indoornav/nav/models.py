"""Recurrent navigation policies.

``cnn_gru``: depth CNN + point goal + previous action -> GRU -> action (and behaviour) logits.
``map_gru`` (in the spirit of CMP, Gupta et al. 2017, and of Active Neural SLAM's split into
mapper, planner and learned local policy): the egocentric map of :mod:`indoornav.nav.mapping`
at two scales (occupied, explored, goal, relative cost-to-go) + the planner's short-term goal
on that map and the action its heading rule proposes (the classical mapping agent's choice: the
network learns from the expert when to follow it and when not) + point goal + previous action
(+ depth when ``use_depth``) -> CNN -> GRU -> logits. With ``condition: behavior`` the
behaviour command of the room-graph planner (:mod:`indoornav.nav.roomnav`) is an input too.

Both keep a recurrent state over the episode; :func:`build_model` returns a module with
``forward(batch, h) -> (action_logits, behaviour_logits, h)`` over (B, T, ...) sequences.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..actions import BEHAVIORS, N_ACTIONS

MODEL_TYPES = ("cnn_gru", "map_gru")
N_COMMANDS = 4  # the room-graph planner's behaviour commands (indoornav.nav.roomnav.COMMANDS)


def goal_features(goal: np.ndarray, goal_scale: float) -> np.ndarray:
    """(rho, phi) -> (rho / scale, cos phi, sin phi) (float32)."""
    g = np.asarray(goal, np.float64)
    return np.stack([g[..., 0] / goal_scale, np.cos(g[..., 1]), np.sin(g[..., 1])], -1).astype(np.float32)


def _conv_stack(in_ch: int, channels, hw: tuple[int, int], first_kernel: int = 5):
    from torch import nn

    layers: list[nn.Module] = []
    c = in_ch
    oh, ow = hw
    for k, co in enumerate(channels):
        ks = first_kernel if k == 0 else 3
        layers += [nn.Conv2d(c, co, ks, stride=2, padding=ks // 2), nn.ReLU(inplace=True)]
        oh, ow = (oh + 2 * (ks // 2) - ks) // 2 + 1, (ow + 2 * (ks // 2) - ks) // 2 + 1
        c = co
    ph, pw = max(1, oh // 4), max(1, ow // 4)
    if ph > 1 or pw > 1:
        layers.append(nn.AvgPool2d((ph, pw)))
        oh, ow = oh // ph, ow // pw
    layers.append(nn.Flatten())
    return nn.Sequential(*layers), c * oh * ow


def build_model(mcfg: dict[str, Any]):
    """The recurrent policy for a validated model config (see :func:`indoornav.learning.model_config`)."""
    import torch
    from torch import nn

    inputs = list(mcfg["inputs"])
    h = int(mcfg["hidden"])

    class RecurrentPolicy(nn.Module):
        def __init__(self):
            super().__init__()
            self.encoders = nn.ModuleDict()
            width = 0
            if "depth" in inputs:
                dh, dw = mcfg["depth_hw"]
                enc, n = _conv_stack(1, mcfg["encoder_channels"], (int(dh), int(dw)))
                self.encoders["depth"] = nn.Sequential(enc, nn.Linear(n, h), nn.ReLU(inplace=True))
                width += h
            if "egomap" in inputs:
                c, s = int(mcfg["map_channels"]), int(mcfg["map_size"])
                enc, n = _conv_stack(c, mcfg["map_encoder_channels"], (s, s), first_kernel=3)
                self.encoders["egomap"] = nn.Sequential(enc, nn.Linear(n, h), nn.ReLU(inplace=True))
                width += h
            n_goal = (10 if "egomap" in inputs else 3) + (N_COMMANDS if "command" in inputs else 0)
            self.goal_fc = nn.Sequential(nn.Linear(n_goal, 32), nn.ReLU(inplace=True))
            self.prev_emb = nn.Embedding(N_ACTIONS + 1, 16)
            self.fuse = nn.Sequential(nn.Linear(width + 48, h), nn.ReLU(inplace=True))
            self.gru = nn.GRU(h, h, batch_first=True)
            self.action_head = nn.Linear(2 * h, N_ACTIONS)
            self.behavior_head = nn.Linear(2 * h, len(BEHAVIORS))

        def forward(self, batch: dict, hidden=None):
            goal = batch["goal"]
            B, T = goal.shape[:2]
            parts = []
            if "depth" in self.encoders:
                x = batch["depth"]
                parts.append(self.encoders["depth"](x.reshape(B * T, *x.shape[2:])).reshape(B, T, -1))
            if "egomap" in self.encoders:
                x = batch["egomap"]
                parts.append(self.encoders["egomap"](x.reshape(B * T, *x.shape[2:])).reshape(B, T, -1))
            if "egomap" in self.encoders:
                goal = torch.cat([goal, batch["subgoal"], batch["plan_action"]], dim=-1)
            if "command" in batch:
                goal = torch.cat([goal, batch["command"]], dim=-1)
            parts.append(self.goal_fc(goal))
            parts.append(self.prev_emb(batch["prev_action"]))
            z = self.fuse(torch.cat(parts, dim=-1))
            out, hidden = self.gru(z, hidden)
            y = torch.cat([out, z], dim=-1)  # the recurrent state and the current frame
            return self.action_head(y), self.behavior_head(y), hidden

    return RecurrentPolicy()


def to_batch(arrs: dict, mcfg: dict, device=None) -> dict:
    """Numpy step arrays shaped (B, T, ...) -> model input tensors."""
    import torch

    out = {}
    g = goal_features(arrs["goal"], float(mcfg["goal_scale"]))
    out["goal"] = torch.from_numpy(g)
    pa = np.asarray(arrs["prev_action"], np.int64).copy()
    pa[pa < 0] = N_ACTIONS
    if not mcfg.get("use_prev_action", True):
        pa[:] = N_ACTIONS  # the "no previous action" token everywhere: no copy-the-last-action shortcut
    out["prev_action"] = torch.from_numpy(pa)
    if "depth" in mcfg["inputs"]:
        md = float(mcfg["max_depth"])
        d = np.asarray(arrs["depth"], np.float32) / 1000.0
        d = np.where(d <= 0, md, d)
        out["depth"] = torch.from_numpy(np.ascontiguousarray(np.clip(d, 0, md)[..., None, :, :] / md))
    if "egomap" in mcfg["inputs"]:
        out["egomap"] = torch.from_numpy(np.ascontiguousarray(np.asarray(arrs["egomap"], np.float32) / 255.0))
        out["subgoal"] = torch.from_numpy(goal_features(arrs["subgoal"], 1.0))
        out["plan_action"] = torch.from_numpy(np.eye(N_ACTIONS, dtype=np.float32)[np.asarray(arrs["plan_action"], np.int64)])
    if "command" in mcfg["inputs"]:
        cmd = np.asarray(arrs["command"], np.int64)
        onehot = np.zeros(cmd.shape + (N_COMMANDS,), np.float32)
        ok = (cmd >= 0) & (cmd < N_COMMANDS)
        onehot[ok, cmd[ok]] = 1.0  # no command (-1): all zeros
        out["command"] = torch.from_numpy(onehot)
    if device is not None:
        out = {k: v.to(device) for k, v in out.items()}
    return out


def n_parameters(model) -> int:
    return int(sum(p.numel() for p in model.parameters()))

