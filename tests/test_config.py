"""One validation at start (issue 15): the cross-key checks of the config, each naming the key
and the fix, and the config files as the CLI reads them (merged like Snakemake does)."""

import copy
import re
import tomllib
from pathlib import Path

import pytest
import yaml

from indoornav.config import ConfigError, check_user_file, load_config_files, merge_config, validate_config

# (id, config, text the error must contain)
CATALOGUE = [
    ("width-range-reversed", {"scenes": {"synthetic": {"width_range": [14, 13]}}},
     "'scenes.synthetic.width_range' = [14, 13]: the minimum is above the maximum; write it [min, max], e.g. [13, 14]"),
    ("door-width-reversed", {"scenes": {"synthetic": {"door_width": [1.2, 0.9]}}}, "'scenes.synthetic.door_width'"),
    ("default-dataset-undefined", {"default_datasets": ["rgbd32"]},
     "'default_datasets' names 'rgbd32' (did you mean 'rgbd64'?), which is not defined under 'datasets'"),
    ("default-model-undefined", {"default_models": ["cnn"]}, "'default_models' names 'cnn'"),
    ("datasets-empty", {"datasets": {}}, "config key 'datasets' is empty but 'default_datasets' lists 'rgbd64'"),
    ("models-empty", {"models": {}}, "config key 'models' is empty but 'default_models' lists 'cnn_gru'"),
    ("default-datasets-twice", {"default_datasets": ["rgbd64", "rgbd64"]}, "'default_datasets' lists a variant twice"),
    ("paths-per-area-zero", {"trajectories": {"paths_per_area": 0}},
     "'trajectories.paths_per_area' = 0 leaves shard_000 of trajectories.n_shards = 2 without a path"),
    ("paths-leave-last-shard-empty", {"trajectories": {"paths_per_area": 5, "n_shards": 4}}, "leaves shard_003"),
    ("geodesic-range-reversed", {"trajectories": {"min_geodesic_m": 10.0, "max_geodesic_m": 5.0}},
     "'trajectories.min_geodesic_m' = 10.0 is not below trajectories.max_geodesic_m = 5.0"),
    ("eval-geodesic-range", {"evaluation": {"min_geodesic_m": 40.0}}, "'evaluation.min_geodesic_m' = 40.0"),
    ("resolution-coarser-than-robot", {"floorplan": {"resolution": 5.0}},
     "'floorplan.resolution' = 5.0 m per pixel is coarser than robot.radius = 0.18 m"),
    ("train-areas-empty", {"learning": {"train_areas": []}}, "config key 'learning.train_areas' is empty"),
    ("test-areas-empty", {"learning": {"test_areas": []}}, "config key 'learning.test_areas' is empty"),
    ("test-area-unknown", {"learning": {"test_areas": ["Area_4"]}},
     "'learning.test_areas' names 'Area_4' (did you mean 'Area_3'?), which is not in 'areas'"),
    ("train-test-overlap", {"learning": {"train_areas": ["Area_1", "Area_3"], "test_areas": ["Area_3"]}}, "overlap"),
    ("areas-twice", {"areas": ["Area_1", "Area_1"]}, "'areas' lists an area twice"),
    ("per-area-unknown", {"scenes": {"per_area": {"Area_4": {"source": "s3dis"}}}}, "'scenes.per_area.Area_4' names an area"),
    ("camera-above-robot", {"robot": {"height": 0.5, "camera_height": 0.8}}, "robot.camera_height (0.8) is above robot.height"),
    ("robot-as-list", {"robot": [0.2]}, "config key 'robot': [0.2] is a list; expected a mapping of keys"),
    ("typo", {"robot": {"radus": 0.6}}, "unknown config key 'robot.radus'; did you mean 'robot.radius'?"),
    ("paths-negative", {"trajectories": {"paths_per_area": -1}}, "config key 'trajectories.paths_per_area'"),
]


@pytest.mark.parametrize("cfg,expected", [pytest.param(c, e, id=i) for i, c, e in CATALOGUE])
def test_cross_key_errors_name_the_key(cfg, expected):
    with pytest.raises(ConfigError) as e:
        validate_config(copy.deepcopy(cfg))
    assert expected in str(e.value)


def test_the_default_config_is_valid(repo_root):
    cfg = yaml.safe_load((repo_root / "config" / "config.yaml").read_text())
    validate_config(cfg)
    assert cfg["default_models"] == ["map_gru"] and cfg["models"]["map_gru"]["type"] == "map_gru"


def test_equal_range_ends_are_a_fixed_value():
    cfg = validate_config({"scenes": {"synthetic": {"width_range": [14.0, 14.0]}}})
    assert cfg["scenes"]["synthetic"]["width_range"] == [14.0, 14.0]


def test_a_floorplan_only_config_runs_what_it_can():
    """Areas that exclude every learning area: no training in the default target, no error."""
    cfg = validate_config({"areas": ["Area_9"]})
    assert cfg["default_models"] == []
    # a run without training may name no learning areas at all
    validate_config({"areas": ["Area_9"], "default_models": [], "learning": {"train_areas": [], "test_areas": []}})


def test_empty_variant_section_in_a_user_file_is_refused(tmp_path):
    """Snakemake merges a --configfile key by key: `datasets: {}` would keep (and build) the defaults."""
    f = tmp_path / "c.yaml"
    f.write_text("datasets: {}\n")
    with pytest.raises(ConfigError, match=r"c.yaml: config key 'datasets' is empty .* set 'default_datasets: \[\]'"):
        check_user_file(f)
    with pytest.raises(ConfigError, match="is empty"):
        validate_config({}, user_files=[f])


def test_merge_is_snakemakes(tmp_path):
    from snakemake.utils import update_config

    base = {"a": {"b": 1, "c": [1, 2]}, "d": {"x": 1}, "e": 5}
    over = {"a": {"c": [3]}, "d": {}, "e": {"f": 1}, "g": None}
    ours = merge_config(copy.deepcopy(base), over)
    theirs = copy.deepcopy(base)
    update_config(theirs, over)
    assert ours == theirs


def test_files_merge_over_defaults(tmp_path):
    d = tmp_path / "defaults.yaml"
    d.write_text("seed: 1\nrobot: {radius: 0.2, height: 1.0}\n")
    u = tmp_path / "user.yaml"
    u.write_text("robot: {radius: 0.25}\n")
    cfg = load_config_files([u], defaults=d)
    assert cfg["seed"] == 1 and cfg["robot"]["radius"] == 0.25 and cfg["robot"]["height"] == 1.0
    u.write_text("robot: {radius: 0.25\n")
    with pytest.raises(ConfigError, match=r"user.yaml line 2: not valid YAML"):
        load_config_files([u], defaults=d)


def test_schema_ships_inside_the_package(repo_root):
    import indoornav.config as c

    pkg = Path(c.__file__).resolve().parent / "schemas" / "config.schema.yaml"
    assert pkg.is_file() and c.SCHEMA_PATH == pkg
    assert pkg.read_bytes() == (repo_root / "workflow" / "schemas" / "config.schema.yaml").read_bytes()
    meta = tomllib.loads((repo_root / "pyproject.toml").read_text())
    assert "schemas/*.yaml" in meta["tool"]["setuptools"]["package-data"]["indoornav"]


def test_ranges_in_pyproject_exact_versions_in_constraints(repo_root):
    """pip install . into a lab's environment keeps its torch; make setup installs the tested versions."""
    meta = tomllib.loads((repo_root / "pyproject.toml").read_text())
    reqs = meta["project"]["dependencies"] + [r for extra in meta["project"]["optional-dependencies"].values()
                                               for r in extra]
    assert not [r for r in reqs if "==" in r], reqs
    pins = dict(line.split("==", 1) for line in (repo_root / "constraints.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    assert pins["torch"] == "2.13.0"
    names = {re.split(r"[<>=!~ \[]", r, maxsplit=1)[0].lower() for r in reqs}
    assert names <= {n.lower() for n in pins}, names - {n.lower() for n in pins}
    make = (repo_root / "Makefile").read_text()
    assert make.count("-c constraints.txt") == 2


def test_extra_synthetic_floors_join_areas_and_training(repo_root):
    cfg = yaml.safe_load((repo_root / "config" / "config.yaml").read_text())
    cfg["learning"]["extra_synthetic_floors"] = 3
    validate_config(cfg)
    assert cfg["areas"] == ["Area_1", "Area_2", "Area_3", "Area_4", "Area_5", "Area_6"]
    assert cfg["learning"]["train_areas"] == ["Area_1", "Area_2", "Area_4", "Area_5", "Area_6"]
    assert "Area_3" not in cfg["learning"]["train_areas"] and cfg["learning"]["test_areas"] == ["Area_3"]
