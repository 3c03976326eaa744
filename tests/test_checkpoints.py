"""Checkpoints across versions (issue 15): an unreadable or foreign last.pt is set aside with a
warning and training starts again; a checkpoint without the keys this version needs names them."""

import logging

import pytest

from indoornav.evaluation import network_policies
from indoornav.learning import CheckpointError, load_checkpoint
from indoornav.nav.sequences import train_sequences
from indoornav.nav.mapping import camera_from_dataset
from indoornav.nav.training import demonstrations, learning_config, model_config
from test_learning import CONFIG, FAST, TINY, make_run


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("ck_run")
    run = make_run(root, n_paths=3)
    cam = camera_from_dataset(CONFIG["datasets"]["tiny"], CONFIG["robot"])
    return demonstrations([run["frames"]], run["plans"], CONFIG, model_config(TINY), cam)[0]


def train_policy(seqs, out_dir, mcfg, lcfg, seed):
    return train_sequences(seqs, out_dir, model_config(mcfg), learning_config(lcfg), seed)


def _foreign(path, kind):
    import torch

    if kind == "garbage":
        path.write_bytes(b"\x89PNG not a checkpoint \x00\x01")
    elif kind == "list":
        torch.save([1, 2, 3], path)
    elif kind == "old-format":  # a dict of another layout (e.g. a bare state dict)
        torch.save({"state_dict": {"w": torch.zeros(2)}, "epoch": 1}, path)


@pytest.mark.parametrize("kind", ["garbage", "list", "old-format"])
def test_foreign_last_pt_is_set_aside_and_training_starts_again(data, tmp_path, caplog, kind):
    lcfg = dict(FAST, epochs=2)
    ref = train_policy(data, tmp_path / "ref", TINY, lcfg, seed=3)
    d = tmp_path / "run"
    d.mkdir()
    _foreign(d / "last.pt", kind)
    with caplog.at_level(logging.WARNING, logger="indoornav.learning"):
        ck = train_policy(data, d, TINY, lcfg, seed=3)
    assert (d / "last.pt.unusable").is_file()
    assert any("set aside as last.pt.unusable, training from scratch" in r.getMessage() for r in caplog.records)
    assert ck["metrics"] == ref["metrics"]  # a clean run, as if the file had never been there
    assert load_checkpoint(d / "last.pt")["epoch"] == 1


def test_unreadable_checkpoint_names_the_file(tmp_path):
    p = tmp_path / "checkpoint.pt"
    _foreign(p, "garbage")
    with pytest.raises(CheckpointError, match=r"checkpoint.pt: unreadable checkpoint .*delete it and rerun"):
        load_checkpoint(p)
    _foreign(p, "list")
    with pytest.raises(CheckpointError, match=r"checkpoint.pt: not an indoornav checkpoint \(a list"):
        load_checkpoint(p)


def test_checkpoint_without_required_keys_names_them(data, tmp_path):
    import torch

    ck = train_policy(data, tmp_path, TINY, dict(FAST, epochs=1), seed=3)
    old = {k: v for k, v in ck.items() if k not in ("model_config", "optimizer_state")}
    old["versions"] = {"indoornav": "0.0.9"}
    p = tmp_path / "old.pt"
    torch.save(old, p)
    with pytest.raises(CheckpointError, match=r"old.pt: checkpoint lacks model_config \(written by indoornav 0.0.9"):
        network_policies({"old": p}, {"collision_aware": True}, CONFIG, CONFIG["datasets"]["tiny"], "cpu")
    with pytest.raises(CheckpointError, match=r"lacks optimizer_state"):
        load_checkpoint(p, required=("model_state", "optimizer_state"))
