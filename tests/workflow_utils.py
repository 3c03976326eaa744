"""Helpers for the workflow tests: dry runs through snakemake's Python API, and real runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).parent / "snakemake")

# A tiny but complete run: three small synthetic floors (train on two, test on the third),
# a few paths, 32x32 renders, a small network, a few evaluation episodes.
TINY = {
    "seed": 7,
    "areas": ["Area_1", "Area_2", "Area_3"],
    "scenes": {"synthetic": {"width_range": [13.0, 14.0], "depth_range": [10.0, 11.0], "density": 900}},
    "trajectories": {"paths_per_area": 6, "n_shards": 2, "min_geodesic_m": 2.0, "max_geodesic_m": 10.0},
    "datasets": {"rgbd64": {"width": 32, "height": 32, "modalities": ["rgb", "depth"]}},
    "models": {"cnn_gru": {"encoder_channels": [8, 16], "hidden": 32}},
    "default_models": ["cnn_gru"],
    "learning": {"epochs": 3, "batch_size": 64},
    "evaluation": {"episodes_per_area": 4, "max_steps": 150, "baselines": ["expert", "random"],
                   "rooms": {"episodes_per_area": 3, "policies": ["expert", "cnn_gru+rooms"]}},
}


def write_config(path: Path, cfg: dict) -> Path:
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def dry_run(workdir: Path, configfile: Path, visit, targets: list[str] | None = None):
    """Build the DAG of a dry run through snakemake's Python API and return ``visit(dag)``."""
    from snakemake.api import ConfigSettings, DAGSettings, OutputSettings, ResourceSettings, SnakemakeApi, StorageSettings
    from snakemake.settings.enums import Quietness

    Path(workdir).mkdir(parents=True, exist_ok=True)
    cwd = os.getcwd()
    try:
        with SnakemakeApi(OutputSettings(quiet={Quietness.ALL})) as api:
            wf = api.workflow(
                snakefile=ROOT / "Snakefile",
                workdir=Path(workdir),
                config_settings=ConfigSettings(configfiles=[Path(configfile).resolve()]),
                resource_settings=ResourceSettings(cores=2),
                storage_settings=StorageSettings(),
            )
            dag_api = wf.dag(DAGSettings(targets=set(targets or [])))
            dag_api.execute_workflow(executor="dryrun")
            return visit(dag_api.workflow_api._workflow.dag)
    finally:
        os.chdir(cwd)


def planned_jobs(workdir: Path, configfile: Path, targets: list[str] | None = None) -> list[tuple[str, dict]]:
    """(rule, wildcards) of every job a dry run plans."""
    jobs = dry_run(workdir, configfile,
                   lambda dag: [(j.rule.name, dict(j.wildcards_dict)) for j in dag.jobs if dag.needrun(j)], targets)
    return sorted(jobs, key=lambda j: (j[0], sorted(j[1].items())))


def run_workflow(workdir: Path, configfile: Path, *extra: str, timeout: int = 900) -> subprocess.CompletedProcess:
    cmd = [SNAKEMAKE, "-s", str(ROOT / "Snakefile"), "-d", str(workdir), "--configfile", str(configfile),
           "--cores", "2", *extra]
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def unlock(workdir: Path, configfile: Path) -> None:
    run_workflow(workdir, configfile, "--unlock", timeout=120)
