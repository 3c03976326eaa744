import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
# Keep BLAS / torch from oversubscribing the 2 cores when tests run side by side.
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


SMALL_SYNTHETIC = {
    "width_range": [14.0, 16.0],
    "depth_range": [11.0, 13.0],
    "density": 1200.0,
    "noise": 0.002,
}


@pytest.fixture(scope="session")
def small_area_files(tmp_path_factory):
    """One small synthetic area written in the S3DIS layout, ingested, with its floor plan."""
    from indoornav.floorplan import FloorPlanParams, build_floorplan
    from indoornav.scenes.s3dis import ingest_area
    from indoornav.scenes.synthetic import SyntheticParams, generate_area, write_area

    d = tmp_path_factory.mktemp("small_area")
    area = generate_area("Area_7", seed=3, params=SyntheticParams.from_config(SMALL_SYNTHETIC))
    write_area(area, d / "s3dis", None, seed=3)
    ingest_area(d / "s3dis" / "Area_7", d / "points.parquet", d / "rooms.csv")
    params = FloorPlanParams()
    plan = build_floorplan(d / "points.parquet", d / "rooms.csv", params)
    return {"dir": d, "area": area, "plan": plan, "params": params}


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """The tiny config run once to the end, uninterrupted: the reference of the workflow tests."""
    from workflow_utils import TINY, run_workflow, write_config

    d = tmp_path_factory.mktemp("tiny_run")
    cfg = write_config(d / "tiny.yaml", TINY)
    res = run_workflow(d, cfg, timeout=1500)
    assert res.returncode == 0, res.stderr[-4000:]
    return d, cfg


def pytest_collection_modifyitems(config, items):
    """Groups for pytest-xdist's ``--dist loadgroup`` (the Makefile's ``make test``): each test
    file stays on one worker, so its module fixtures are built once, and every test of the tiny
    reference run shares one worker, so the run is made once. No effect without xdist."""
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        group = "tiny_run" if "tiny_run" in getattr(item, "fixturenames", ()) else item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(group))
