"""The workflow through the slurm profile on a real one-node Slurm cluster (Debian's slurm-wlm).

tests/slurm/start_cluster.sh installs slurm-wlm + munge when missing and starts munged,
slurmctld and slurmd on this host (see docs/cluster.md). The tiny config then runs twice, once
locally and once with `--profile workflow/profiles/slurm` (every non-local job an sbatch job),
side by side; the test checks that every job went through Slurm, on the partition the profile
maps its rule to, and that both runs wrote byte-identical outputs.
"""

from __future__ import annotations

import copy
import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml

from workflow_utils import ROOT, SNAKEMAKE, TINY, planned_jobs, write_config

START = ROOT / "tests" / "slurm" / "start_cluster.sh"
PROFILE = ROOT / "workflow" / "profiles" / "slurm"
APT_UNAVAILABLE = 3  # start_cluster.sh: apt-get missing / cannot install / not root
# Per-run products that are not outputs: logs and benchmarks carry timings, .snakemake is
# snakemake's own bookkeeping (and the Slurm job logs).
NOT_OUTPUTS = {".snakemake", "logs", "benchmarks"}


def _deep_update(base: dict, over: dict) -> dict:
    for k, v in over.items():
        base[k] = _deep_update(dict(base.get(k) or {}), v) if isinstance(v, dict) else v
    return base


def slurm_tiny_config() -> dict:
    """TINY cut to the fewest Slurm jobs that still run every stage: two areas (one to train
    on, one to test in), one shard of 4 paths each, one epoch, 2 evaluation episodes."""
    cfg = copy.deepcopy(TINY)
    areas = list(cfg["areas"])[:2]
    return _deep_update(cfg, {
        "areas": areas,
        "trajectories": {"paths_per_area": 4, "n_shards": 1},
        "learning": {"train_areas": areas[:-1], "test_areas": areas[-1:], "epochs": 1, "batch_size": 32,
                     "num_threads": 1},
        "models": {"cnn_gru": {"encoder_channels": [8, 16], "hidden": 32}},
        "default_models": ["cnn_gru"],
        "evaluation": {"episodes_per_area": 2, "max_steps": 60, "baselines": ["expert"]},
    })


def _script(action: str, timeout: int) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(START), action], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def slurm_cluster():
    """A running one-node cluster; stopped again afterwards if this fixture started it."""
    was_up = _script("status", 60).returncode == 0
    t0 = time.monotonic()
    res = _script("start", 900)
    if res.returncode == APT_UNAVAILABLE:
        pytest.skip("cannot set up Slurm here: " + (res.stderr.strip().splitlines() or ["?"])[-1])
    assert res.returncode == 0, (
        f"tests/slurm/start_cluster.sh start failed (exit {res.returncode}):\n"
        f"{res.stdout[-2000:]}\n{res.stderr[-6000:]}")
    print(f"cluster start: {time.monotonic() - t0:.1f}s (was already up: {was_up})")
    yield
    if not was_up:
        _script("stop", 120)


def _snakemake(workdir: Path, configfile: Path, *extra: str) -> list[str]:
    return [SNAKEMAKE, "-s", str(ROOT / "Snakefile"), "-d", str(workdir), "--configfile",
            str(configfile), *extra]


def _popen(cmd: list[str], cwd: Path, logfile: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    cwd.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                            stdout=logfile.open("w"), stderr=subprocess.STDOUT, text=True)


def _outputs(workdir: Path, include_all: bool = False) -> dict[str, str]:
    """sha256 of every file the workflow wrote (results/ and the synthetic scenes under
    resources/), through indoornav.hashing: with include_all=False the files that hold
    wall-clock times by design (*.timings.parquet) are left out."""
    from indoornav.hashing import hash_tree

    out = {}
    for top in sorted(p for p in workdir.iterdir() if p.is_dir() and p.name not in NOT_OUTPUTS):
        out.update({f"{top.name}/{rel}": h for rel, h in hash_tree(top, include_all=include_all)})
    return out


def _squeue_jobs(run_id: str) -> list[dict]:
    """Every Slurm job of a snakemake run (job name = run id), finished ones included."""
    res = subprocess.run(["squeue", "--states=all", "--noheader", "--name", run_id,
                          "--format=%i|%T|%P|%k"], capture_output=True, text=True, check=True)
    jobs = []
    for line in res.stdout.splitlines():
        jobid, state, partition, comment = line.strip().split("|", 3)
        rule = comment.removeprefix("rule_").split("_wildcards_")[0]
        jobs.append({"jobid": jobid, "state": state, "partition": partition, "rule": rule})
    return jobs


def _expected_partition(profile: dict, rule: str) -> str:
    over = (profile.get("set-resources") or {}).get(rule, {})
    return over.get("slurm_partition", profile["default-resources"]["slurm_partition"])


def _slurm_logs(workdir: Path) -> str:
    logs = sorted((workdir / ".snakemake" / "slurm_logs").rglob("*.log"))
    return "\n".join(f"--- {p}\n{p.read_text(errors='replace')[-3000:]}" for p in logs[-6:])


@pytest.mark.slow
def test_tiny_workflow_through_slurm_matches_local_run(slurm_cluster, tmp_path):
    cfg = write_config(tmp_path / "tiny.yaml", slurm_tiny_config())
    local_dir, slurm_dir = tmp_path / "local", tmp_path / "slurm"
    profile = yaml.safe_load((PROFILE / "config.yaml").read_text())
    cpus = os.cpu_count() or 2

    # Both runs side by side: the Slurm run mostly waits (submission, status polls, job start).
    t0 = time.monotonic()
    local = _popen(_snakemake(local_dir, cfg, "--cores", "2"), local_dir, tmp_path / "local.log")
    slurm = _popen(_snakemake(
        slurm_dir, cfg, "--profile", str(PROFILE),
        # no accounting database on the test cluster: poll squeue, soon and often
        "--slurm-status-command", "squeue", "--slurm-init-seconds-before-status-checks", "1",
        "--slurm-keep-successful-logs",
        # a failure must fail the test, not be retried away; no rule may ask for more CPUs
        # than the single node has (the local run caps them the same way with --cores)
        "--retries", "0", "--max-threads", str(min(cpus, 2)), "--jobs", "4"),
        slurm_dir, tmp_path / "slurm.log")
    ended: dict[str, float] = {}
    try:
        while len(ended) < 2 and time.monotonic() - t0 < 600:
            for name, p in (("slurm", slurm), ("local", local)):
                if name not in ended and p.poll() is not None:
                    ended[name] = time.monotonic() - t0
            time.sleep(0.5)
    finally:
        for p in (slurm, local):
            if p.poll() is None:  # timed out (or the test was interrupted)
                p.send_signal(signal.SIGINT)  # snakemake cancels its Slurm jobs on SIGINT
                try:
                    p.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    print(f"side by side: local run {ended.get('local', float('nan')):.1f}s, "
          f"slurm run {ended.get('slurm', float('nan')):.1f}s")
    slurm_rc, local_rc = slurm.returncode, local.returncode
    local_log = (tmp_path / "local.log").read_text()
    slurm_log = (tmp_path / "slurm.log").read_text()
    assert local_rc == 0, f"local run failed:\n{local_log[-6000:]}"
    assert slurm_rc == 0, f"slurm run failed:\n{slurm_log[-8000:]}\n{_slurm_logs(slurm_dir)}"

    # Every job that is not a local rule went through sbatch, and finished COMPLETED there.
    m = re.search(r"SLURM run ID: (\S+)", slurm_log)
    assert m, f"no 'SLURM run ID' in the slurm run's output:\n{slurm_log[:3000]}"
    jobs = _squeue_jobs(m.group(1))
    local_rules = set(re.findall(r"^localrule (\w+):", slurm_log, flags=re.M))
    (tmp_path / "fresh").mkdir()
    planned = Counter(r for r, _ in planned_jobs(tmp_path / "fresh", cfg) if r not in local_rules)
    assert planned, "the tiny config plans no job to submit"
    assert Counter(j["rule"] for j in jobs) == planned, (jobs, planned)
    assert all(j["state"] == "COMPLETED" for j in jobs), jobs
    # ... on the partition the profile maps its rule to (gpu for training, cpu otherwise).
    for j in jobs:
        assert j["partition"] == _expected_partition(profile, j["rule"]), j
    for j in jobs:
        if (profile.get("set-resources") or {}).get(j["rule"], {}).get("gpu"):
            show = subprocess.run(["scontrol", "show", "job", j["jobid"]], capture_output=True, text=True)
            assert "gpu" in show.stdout, show.stdout

    # Same config + seed -> same bytes, wherever the jobs ran.
    assert sorted(_outputs(slurm_dir, include_all=True)) == sorted(_outputs(local_dir, include_all=True))
    local_hashes, slurm_hashes = _outputs(local_dir), _outputs(slurm_dir)
    assert any(k.startswith("results/eval/") for k in local_hashes), sorted(local_hashes)[:20]
    differ = [k for k in local_hashes if local_hashes[k] != slurm_hashes[k]]
    assert not differ, f"{len(differ)} of {len(local_hashes)} outputs differ: {differ[:20]}"


def test_profile_is_valid_for_the_installed_plugin(tmp_path):
    """A dry run through the profile: snakemake and the slurm plugin accept every key, and the
    resources of the planned jobs carry the profile's partition mapping."""
    pytest.importorskip("snakemake_executor_plugin_slurm")
    cfg = write_config(tmp_path / "tiny.yaml", copy.deepcopy(TINY))
    res = subprocess.run(_snakemake(tmp_path, cfg, "--profile", str(PROFILE), "-n"),
                         capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
                         env=dict(os.environ, PYTHONPATH=str(ROOT / "src")), cwd=tmp_path)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-6000:]
    profile = yaml.safe_load((PROFILE / "config.yaml").read_text())
    # Each planned rule's resource line names the partition the profile maps it to.
    blocks = re.findall(r"^rule (\w+):\n(.*?)(?=^\S|\Z)", out, flags=re.M | re.S)
    assert blocks, out[-3000:]
    for rule, body in blocks:
        want = _expected_partition(profile, rule)
        assert f"slurm_partition={want}" in body, (rule, body)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v", "-s"]))
