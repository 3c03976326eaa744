"""The workflow as users drive it: dry-run DAGs through snakemake's API and a tiny real run."""

import json

import pytest

from workflow_utils import TINY, planned_jobs, run_workflow, write_config

STAGE_RULES = {"synthesize", "ingest_points", "floorplan", "floorplan_check", "all"}


def test_dry_run_of_default_config_lists_the_stages(tmp_path, repo_root):
    cfg = write_config(tmp_path / "c.yaml", {})
    jobs = planned_jobs(tmp_path, cfg)
    rules = {r for r, _ in jobs}
    assert STAGE_RULES <= rules
    per_area = [w["area"] for r, w in jobs if r == "floorplan"]
    assert sorted(per_area) == ["Area_1", "Area_2", "Area_3"]


def test_config_typo_is_rejected_with_suggestion(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", {"floorplan": {"resolutoin": 0.05}})
    res = run_workflow(tmp_path, cfg, "-n")
    assert res.returncode != 0
    assert "unknown config key 'floorplan.resolutoin'; did you mean 'floorplan.resolution'?" in res.stdout + res.stderr


@pytest.mark.slow
def test_tiny_end_to_end_run_then_nothing_to_do(tiny_run):
    d, cfg = tiny_run
    for area in TINY["areas"]:
        check = json.loads((d / f"results/floorplans/{area}/ground_truth_check.json").read_text())
        assert check["iou"] >= 0.95
        assert (d / f"logs/floorplans/{area}.log").stat().st_size > 0
    summary = json.loads((d / "results/eval/rgbd64/cnn_gru/summary.json").read_text())
    assert summary
    rooms = json.loads((d / "results/eval/rgbd64/rooms/summary.json").read_text())
    assert set(rooms["test"]["policies"]) == set(TINY["evaluation"]["rooms"]["policies"])
    assert rooms["test"]["policies"]["expert"]["success"] == 1.0  # the expert reaches every goal room
    assert (d / "results/eval/rgbd64/rooms/summary.csv").read_text().count("\n") > 2
    # A rerun with nothing changed plans no job.
    assert planned_jobs(d, cfg) == []


@pytest.mark.slow
def test_changing_one_variant_reruns_only_its_jobs(tiny_run, tmp_path):
    """A new image size of the dataset variant re-plans its renders, training and evaluation only."""
    import copy

    d, _ = tiny_run
    cfg = copy.deepcopy(TINY)
    cfg["datasets"]["rgbd64"]["width"] = 40
    changed = write_config(tmp_path / "changed.yaml", cfg)
    rules = sorted({r for r, _ in planned_jobs(d, changed)})
    assert set(rules) <= {"render", "render_summary", "render_strip", "train", "dagger", "evaluate", "eval_table",
                          "evaluate_rooms", "rooms_table", "all"}
    assert {"render", "train", "evaluate"} <= set(rules)
    # Nothing upstream of the renders moves.
    assert not {"synthesize", "ingest_points", "floorplan", "trajectories"} & set(rules)
