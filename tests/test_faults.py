"""Faults lose nothing: SIGKILL the workflow in the middle of the render stage and in the middle
of training, rerun, and get the same bytes as the uninterrupted run (which also shows that two
runs from scratch give identical outputs)."""

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from indoornav.hashing import hash_tree
from workflow_utils import ROOT, SNAKEMAKE, TINY, run_workflow, unlock, write_config


def _start(workdir: Path, cfg: Path) -> subprocess.Popen:
    cmd = [SNAKEMAKE, "-s", str(ROOT / "Snakefile"), "-d", str(workdir), "--configfile", str(cfg), "--cores", "2",
           "--rerun-incomplete"]
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, env=env)


def _kill_when(proc: subprocess.Popen, ready, timeout: float = 900) -> bool:
    """SIGKILL the whole process group as soon as ``ready()``; False if the run ended first."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        if ready():
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    raise AssertionError("the stage to interrupt never started")


def _render_running(d: Path):
    def ready():
        logs = list((d / "logs" / "renders").rglob("shard_*.log")) if (d / "logs" / "renders").exists() else []
        done = list((d / "results" / "renders").rglob("frames.parquet")) if (d / "results" / "renders").exists() else []
        return any("frames/s" in p.read_text() for p in logs) and len(done) < 6
    return ready


def _training_running(d: Path):
    def ready():
        log = d / "logs" / "train" / "rgbd64" / "cnn_gru.log"
        ckpt = d / "results" / "models" / "rgbd64" / "cnn_gru" / "checkpoint.pt"
        return log.exists() and "epoch 0" in log.read_text() and not ckpt.exists()
    return ready


@pytest.mark.slow
def test_kill_during_render_and_training_then_rerun_gives_the_same_bytes(tiny_run, tmp_path):
    ref_dir, _ = tiny_run
    cfg = write_config(tmp_path / "tiny.yaml", TINY)
    killed_render = _kill_when(_start(tmp_path, cfg), _render_running(tmp_path))
    assert killed_render, "the run finished before it could be killed in the render stage"
    unlock(tmp_path, cfg)
    killed_train = _kill_when(_start(tmp_path, cfg), _training_running(tmp_path))
    assert killed_train, "the run finished before it could be killed during training"
    unlock(tmp_path, cfg)
    res = run_workflow(tmp_path, cfg, "--rerun-incomplete", timeout=1500)
    assert res.returncode == 0, res.stderr[-4000:]
    ref = dict(hash_tree(ref_dir / "results"))
    got = dict(hash_tree(tmp_path / "results"))
    assert set(ref) == set(got), sorted(set(ref) ^ set(got))[:20]
    differ = sorted(k for k in ref if ref[k] != got[k])
    assert not differ, differ[:20]
