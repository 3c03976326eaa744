"""Params carry exactly what a rule reads (issue 15): the rerun table.

For each config edit, the rules whose jobs Snakemake reruns after a finished run. Snakemake
reruns a job whose params (``non_derived_params``, compared by ``repr``) or input files
changed, and everything downstream of a job that reruns. The fast table builds the dry-run DAG
of the default config before and after the edit and applies exactly those triggers
(:func:`reruns`); the slow tests check rows on the finished tiny run with ``snakemake
--dry-run`` itself. Rules of the learning and evaluation stages are checked separately (their
params are being rewritten; see :data:`LEARNING_TABLE`).
"""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from workflow_utils import ROOT, TINY, dry_run, planned_jobs, write_config

LEARNING_RULES = {"train", "dagger", "evaluate", "eval_table", "evaluate_rooms", "rooms_table"}
_BUILTIN = (type(None), int, float, bool, str, complex, range, list, tuple, dict, set, frozenset, bytes, bytearray)


def dag_jobs(workdir: Path, configfile: Path) -> dict[tuple, dict]:
    """Every job of the default target's DAG: its params as Snakemake records them, its input
    files, and the jobs it depends on."""

    def key(job):
        return job.rule.name, tuple(sorted(job.wildcards_dict.items()))

    def visit(dag):
        return {
            key(j): {
                "params": sorted(repr(v) for v in j.non_derived_params if isinstance(v, _BUILTIN)),
                "input": sorted(str(f) for f in j.input),
                "upstream": {key(d) for d in dag.dependencies[j]},
            }
            for j in dag.jobs
        }

    return dry_run(workdir, configfile, visit)


def reruns(before: dict, after: dict) -> set[tuple]:
    """Jobs of ``after`` that rerun once ``before`` has run: new jobs, changed params or inputs,
    and everything downstream of those."""
    rerun = {k for k, j in after.items() if k not in before or j["params"] != before[k]["params"]
             or j["input"] != before[k]["input"]}
    grew = True
    while grew:
        new = {k for k, j in after.items() if k not in rerun and j["upstream"] & rerun}
        rerun |= new
        grew = bool(new)
    return {k for k in rerun if k[0] != "all"}


def _edit(cfg: dict, dotted: str, value) -> dict:
    cfg = copy.deepcopy(cfg)
    node = cfg
    *path, last = dotted.split(".")
    for p in path:
        node = node.setdefault(p, {})
    node[last] = value
    return cfg


# config key -> the rules of the scene, floor-plan, trajectory and render stages that rerun
# (on the default config: three synthetic areas, two shards, rgbd64 built, rgbd128 defined only).
RENDERS = {"render", "render_summary", "render_strip"}
TRAJ = {"trajectories", "trajectories_preview"} | RENDERS
PLAN = {"floorplan", "floorplan_preview", "floorplan_check"} | TRAJ
SCENE = {"synthesize", "ingest_points", "ingest_mesh"} | PLAN
TABLE = [
    ("floorplan.preview_scale", 3, {"floorplan_preview"}),
    ("trajectories.preview_paths", 3, {"trajectories_preview"}),
    ("datasets.rgbd128.width", 100, set()),  # a variant the default target does not build
    ("datasets.rgbd64.width", 40, RENDERS),
    ("robot.camera_height", 0.7, RENDERS),
    ("robot.radius", 0.2, PLAN),  # the room graph's view points keep the radius from walls
    ("actions.forward_step", 0.3, TRAJ),
    ("trajectories.paths_per_area", 8, TRAJ),
    ("robot.height", 1.1, PLAN),
    ("floorplan.resolution", 0.04, PLAN),
    ("floorplan.max_cells", 100000000, PLAN),
    ("scenes.synthetic.density", 1500, SCENE),
    ("seed", 43, SCENE),
    ("learning.epochs", 2, set()),
    ("learning.dagger.rounds", 4, set()),
    ("evaluation.episodes_per_area", 5, set()),
    ("evaluation.rooms.episodes_per_area", 5, set()),
]

# The same edits for the learning and evaluation rules, as the issue asks for them (the BC
# model reads models.<m> and learning's training keys, DAgger also learning.dagger and the
# training floors, evaluation the evaluation keys and the checkpoints).
LEARNING_TABLE = [
    ("floorplan.preview_scale", set()),
    ("trajectories.preview_paths", set()),
    ("datasets.rgbd128.width", set()),
    ("datasets.rgbd64.width", LEARNING_RULES),
    ("learning.epochs", LEARNING_RULES),
    ("evaluation.episodes_per_area", {"evaluate", "eval_table"}),
    ("learning.dagger.rounds", {"dagger", "evaluate", "eval_table"}),  # BC is not retrained (nor the room goals)
    ("evaluation.rooms.episodes_per_area", {"evaluate_rooms", "rooms_table"}),
]
VALUES = {k: v for k, v, _ in TABLE}


@pytest.fixture(scope="module")
def base_jobs(tmp_path_factory):
    d = tmp_path_factory.mktemp("reruns")
    return d, dag_jobs(d / "wd", write_config(d / "base.yaml", {}))


_AFTER: dict[tuple, set] = {}


def _rules_after(base_jobs, key, value):
    """The jobs (and their rules) rerun after ``key: value``; one dry-run DAG per edit."""
    d, before = base_jobs
    if (key, repr(value)) not in _AFTER:
        cfg = write_config(d / f"{key}.yaml", _edit({}, key, value))
        _AFTER[key, repr(value)] = reruns(before, dag_jobs(d / "wd", cfg))
    rerun = _AFTER[key, repr(value)]
    return rerun, {r for r, _ in rerun}


@pytest.mark.parametrize("key,value,expected", [pytest.param(k, v, e, id=k) for k, v, e in TABLE])
def test_rerun_table(base_jobs, key, value, expected):
    _, rules = _rules_after(base_jobs, key, value)
    assert rules - LEARNING_RULES == expected


def test_editing_a_variant_reruns_only_that_variant(base_jobs):
    rerun, _ = _rules_after(base_jobs, "datasets.rgbd64.width", 40)
    assert {dict(w).get("dataset") for r, w in rerun if r in RENDERS} == {"rgbd64"}


@pytest.mark.parametrize("key,expected", [pytest.param(k, e, id=k) for k, e in LEARNING_TABLE])
def test_rerun_table_learning(base_jobs, key, expected):
    _, rules = _rules_after(base_jobs, key, VALUES[key])
    assert rules & LEARNING_RULES == expected


def rerun_table() -> list[tuple[str, list[str]]]:
    """(key, rules rerun) for every row of both tables: ``python tests/test_reruns.py`` prints it."""
    import tempfile

    d = Path(tempfile.mkdtemp())
    before = dag_jobs(d / "wd", write_config(d / "base.yaml", {}))
    rows = []
    for key, value, _ in TABLE:
        after = dag_jobs(d / "wd", write_config(d / "e.yaml", _edit({}, key, value)))
        rows.append((f"{key}: {value}", sorted({r for r, _ in reruns(before, after)})))
    return rows


# -- the same, checked with snakemake --dry-run on the finished tiny run --------------------


@pytest.mark.slow
@pytest.mark.parametrize("key,value,expected", [
    ("floorplan.preview_scale", 3, {"floorplan_preview"}),
    ("trajectories.preview_paths", 2, {"trajectories_preview"}),
    ("datasets.rgbd128.width", 100, set()),
    ("robot.camera_height", 0.7, RENDERS),
])
def test_rerun_rows_on_a_finished_run(tiny_run, tmp_path, key, value, expected):
    d, _ = tiny_run
    cfg = write_config(tmp_path / "edited.yaml", _edit(copy.deepcopy(TINY), key, value))
    rules = {r for r, _ in planned_jobs(d, cfg)} - {"all"}
    assert rules - LEARNING_RULES == expected


if __name__ == "__main__":  # pragma: no cover
    import sys

    sys.path.insert(0, str(ROOT / "src"))
    for k, rules in rerun_table():
        print(f"| `{k}` | {', '.join(rules) or '(nothing)'} |")


def test_reordered_keys_rerun_nothing(tmp_path):
    """Snakemake compares params by repr: the validated config has its keys sorted, so a config
    file whose keys were only reordered (a YAML dump with sort_keys) reruns nothing."""
    # keys that config/config.yaml does not set, so the merge keeps the order of the user's file
    a = {"scenes": {"synthetic": {"width_range": [14, 16], "depth_range": [11, 13]}}, "floorplan": {"margin": 0.4}}
    b = {"floorplan": {"margin": 0.4}, "scenes": {"synthetic": {"depth_range": [11, 13], "width_range": [14, 16]}}}
    before = dag_jobs(tmp_path / "wd", write_config(tmp_path / "a.yaml", a))
    assert reruns(before, dag_jobs(tmp_path / "wd", write_config(tmp_path / "b.yaml", b))) == set()
