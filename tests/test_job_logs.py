"""A failed job's log file holds its error (issue 15): every adapter logs through
``indoornav.logs.setup_logging``, whose exception hook writes the exception to the rule's log."""

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "workflow" / "scripts").glob("*.py"))

_FAILING = """
import sys
from indoornav.logs import setup_logging
from indoornav.scenes.s3dis import IngestError
setup_logging(sys.argv[1])
raise IngestError("Area_1/office_1/Annotations/chair_1.txt line 7: 5 fields, expected 6")
"""


def _run(tmp_path, env=None):
    log = tmp_path / "logs" / "job.log"
    res = subprocess.run([sys.executable, "-c", _FAILING, str(log)], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(ROOT / "src"), **(env or {})))
    return res, log.read_text()


def test_the_exception_goes_into_the_log_file(tmp_path):
    res, text = _run(tmp_path)
    assert res.returncode != 0
    assert "ERROR indoornav.job: job failed: IngestError: Area_1/office_1/Annotations/chair_1.txt line 7" in text
    assert "Traceback" not in text  # the traceback is at debug level ...
    assert "Traceback" in res.stderr  # ... and on the terminal, as before


def test_debug_level_puts_the_traceback_in_the_log(tmp_path):
    res, text = _run(tmp_path, {"INDOORNAV_LOG_LEVEL": "DEBUG"})
    assert res.returncode != 0 and "job failed: IngestError" in text
    assert "Traceback (most recent call last)" in text and "indoornav.scenes.s3dis.IngestError: Area_1" in text


def test_every_adapter_logs_into_its_rule_log():
    for script in SCRIPTS:
        src = script.read_text()
        assert re.search(r"^(log = )?setup_logging\(snakemake\.log\[0\]\)$", src, re.M), script.name


def test_a_failed_rule_leaves_its_error_in_the_log(tmp_path):
    """Through Snakemake: an S3DIS area with a broken line; the ingest job's log names file and line."""
    room = tmp_path / "data" / "Area_1" / "office_1"
    (room / "Annotations").mkdir(parents=True)
    (room / "Annotations" / "floor_1.txt").write_text("1.0 2.0 0.0 10 20 30\n" * 5 + "1.0 2.0 x y\n" * 5)
    (room / "office_1.txt").write_text("")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"areas: [Area_1]\ndefault_models: []\nscenes: {{source: s3dis, root: {tmp_path / 'data'}, strict: true}}\n")
    from workflow_utils import run_workflow

    res = run_workflow(tmp_path, cfg, "results/scenes/Area_1/points.parquet", timeout=300)
    assert res.returncode != 0
    text = (tmp_path / "logs" / "scenes" / "Area_1.ingest_points.log").read_text()
    assert "job failed: IngestError" in text and "floor_1.txt" in text, text
