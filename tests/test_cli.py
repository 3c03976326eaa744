"""The catalogue of user errors at the command line (issue 15): each exits 2 at start with one
line that names the argument or key and the fix, and never a traceback; JSON output is strict."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from indoornav.cli import main, strict_json
from indoornav.cli_workflow import snakemake_cmd

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """A hand-built floor plan (hallway, two offices, a storage room) under results/floorplans/Area_9."""
    from indoornav.trajectories import corridor_door_room_plan

    root = tmp_path_factory.mktemp("cli")
    corridor_door_room_plan().save(root / "results" / "floorplans" / "Area_9")
    (root / "typo.yaml").write_text("robot:\n  radus: 0.6\n")
    (root / "list.yaml").write_text("robot: [0.2]\n")
    (root / "broken.yaml").write_text("robot:\n  radius: [0.2\n")
    (root / "scalar.yaml").write_text("just a string\n")
    (root / "empty_models.yaml").write_text("models: {}\n")
    (root / "ok.yaml").write_text("seed: 3\n")
    return root


def _plan(root, *extra):
    return ["plan", "--area", "Area_9", "--results", str(root / "results"), "--start", "hallway_1",
            "--goal", "office_1", *extra]


# (id, argv builder, text the error must contain)
CATALOGUE = [
    ("yaw-nan", lambda r: _plan(r, "--yaw", "nan"), "argument --yaw: 'nan' is not a finite number"),
    ("yaw-inf", lambda r: _plan(r, "--yaw", "inf"), "argument --yaw: 'inf' is not a finite number"),
    ("yaw-word", lambda r: _plan(r, "--yaw", "north"), "argument --yaw: 'north' is not a number"),
    ("seed-negative", lambda r: _plan(r, "--seed", "-1"), "argument --seed: -1 is negative"),
    ("area-path", lambda r: ["plan", "--area", "../x", "--start", "a", "--goal", "b"],
     "argument --area: '../x' is not an area name"),
    ("area-without-plan", lambda r: ["plan", "--area", "Area_8", "--results", str(r / "results"), "--start",
                                     "a", "--goal", "b"], "--area Area_8: "),
    ("out-unwritable", lambda r: _plan(r, "--out", "/proc/no/such/dir/p"), "--out /proc/no/such/dir/p: cannot write"),
    ("out-is-folder", lambda r: _plan(r, "--out", str(r)), "is a folder; give a file prefix"),
    ("start-nan", lambda r: ["plan", "--area", "Area_9", "--results", str(r / "results"), "--start", "nan,1",
                             "--goal", "office_1"], "--start 'nan,1': coordinates must be finite numbers"),
    ("start-unknown-room", lambda r: _plan(r)[:5] + ["--start", "lobby_9", "--goal", "office_1"],
     "--start 'lobby_9': neither 'x,y'"),
    ("goal-outside", lambda r: _plan(r)[:7] + ["--goal", "1000,1000"], "is outside the map"),
    ("config-missing", lambda r: _plan(r, "--config", str(r / "nope.yaml")), "--config " + "{r}/nope.yaml: no such file"),
    ("config-typo", lambda r: _plan(r, "--config", str(r / "typo.yaml")),
     "unknown config key 'robot.radus'; did you mean 'robot.radius'?"),
    ("config-robot-list", lambda r: _plan(r, "--config", str(r / "list.yaml")), "config key 'robot': [0.2] is a list; expected a mapping of keys"),
    ("config-bad-yaml", lambda r: _plan(r, "--config", str(r / "broken.yaml")), "broken.yaml line 3: not valid YAML"),
    ("config-not-mapping", lambda r: _plan(r, "--config", str(r / "scalar.yaml")), "expected a mapping of config keys"),
    ("config-empty-models", lambda r: _plan(r, "--config", str(r / "empty_models.yaml")),
     "config key 'models' is empty (models: {{}})"),
    ("run-config-typo", lambda r: ["run", "-n", "--configfile", str(r / "typo.yaml")], "did you mean 'robot.radius'?"),
    ("run-config-missing", lambda r: ["run", "--configfile", str(r / "nope.yaml"), "all"], "--configfile " + "{r}/nope.yaml: no such file"),
    ("run-cores-zero", lambda r: ["run", "--cores", "0"], "argument --cores: 0 is not allowed"),
    ("run-profile-missing", lambda r: ["run", "--profile", str(r / "noprofile")], "noprofile: no such folder"),
    ("show-unknown-area", lambda r: ["show", "Area_77"], "area 'Area_77' is not in the config's areas"),
    ("show-other-results", lambda r: ["show", "Area_1", "--results", str(r / "elsewhere")], "previews are built only under ./results"),
    ("hash-missing", lambda r: ["hash", str(r / "nothing")], "nothing: no such file or folder"),
    ("hash-empty-folder", lambda r: ["hash", str(r / "results" / "single" / "empty")], "no files to hash"),
]


@pytest.mark.parametrize("argv,expected", [pytest.param(a, e, id=i) for i, a, e in CATALOGUE])
def test_user_error_exits_2_naming_the_argument(demo, argv, expected, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    (demo / "results" / "single" / "empty").mkdir(parents=True, exist_ok=True)
    rc = _exit_status(argv(demo))
    err = capsys.readouterr().err
    assert rc == 2, err
    assert expected.format(r=demo) in err, err
    assert "Traceback" not in err
    assert len([ln for ln in err.splitlines() if ln.startswith("indoornav")]) == 1, err


def _exit_status(argv):
    """main()'s return value, or argparse's exit status for errors it reports itself."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


def test_errors_in_a_real_process_print_no_traceback(demo):
    """Through the installed entry point, as a script calling the CLI sees it."""
    for extra in (("--yaw", "nan"), ("--config", str(demo / "list.yaml")), ("--out", "/proc/no/p")):
        res = subprocess.run([sys.executable, "-m", "indoornav.cli", *_plan(demo, *extra)], capture_output=True,
                             text=True, timeout=120, cwd=ROOT)
        assert res.returncode == 2, res.stderr
        assert "Traceback" not in res.stderr and res.stdout == ""


def test_plan_prints_strict_json(demo, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    rc = main(_plan(demo, "--out", str(demo / "out" / "p"), "--yaw", "0.5"))
    out = capsys.readouterr().out
    info = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert rc == 0 and info["status"] == "ok" and info["length_m"] > 0
    assert all(Path(f).is_file() for f in info["files"])
    # the room-level instruction: corridor_door_room_plan joins hallway_1 and office_1 by one door
    assert info["rooms"] == {"start_room": "hallway_1", "goal_room": "office_1", "route": ["hallway_1", "office_1"],
                             "doors": 1}
    seq = [b["behavior"] for b in info["behaviors"]]
    assert seq[0] == "turn_in_place" and seq[-1] == "stop" and "cross_doorway" in seq
    assert sum(b["steps"] for b in info["behaviors"]) == info["n_steps"]
    assert info["behaviors"][-1]["room"] == "office_1"
    # the goal was a room: the room-goal episode, against the plan's true geometry
    rg = info["room_goal"]
    assert rg["route"] == ["hallway_1", "office_1"] and rg["doors"] == 1
    assert [b["behavior"] for b in rg["instructions"]] == ["follow_hallway", "cross_doorway", "stop"]
    door = rg["instructions"][1]
    assert door["kind"] == "enter" and 1.5 <= door["doorway"][0] <= 2.5 and 1.7 <= door["doorway"][1] <= 2.5
    ex, ey = door["entry_point"]
    assert 0.5 + 0.18 <= ex <= 3.5 - 0.18 and 2.15 + 0.18 <= ey <= 5.5 - 0.18  # inside office_1, off its walls
    px, py = rg["room_point"]
    assert 2.15 + 0.18 <= py <= 5.5 and 0.5 <= px <= 3.5
    sx, sy = info["start"]
    # the nearest cell of the room is just through the doorway (its label starts at y = 2.15)
    assert 2.15 - sy - 0.05 <= rg["geodesic_to_room_m"] <= info["geodesic_m"]
    assert rg["text"] == "follow hallway_1, enter office_1; stop in office_1"


def test_strict_json_has_no_nan_or_infinity():
    import numpy as np

    obj = {"a": float("nan"), "b": math.inf, "c": (1.0, np.float32(2.5)), "d": np.int64(3), "e": [np.nan]}
    text = json.dumps(strict_json(obj), allow_nan=False)
    assert json.loads(text) == {"a": None, "b": None, "c": [1.0, 2.5], "d": 3, "e": [None]}


def test_plan_config_is_validated_and_used(demo, capsys, monkeypatch):
    """A typo key is refused (it used to be ignored and the default radius used); a valid radius is used."""
    monkeypatch.chdir(ROOT)
    cfg = demo / "radius.yaml"
    cfg.write_text("robot: {radius: 0.3}\n")
    assert main(_plan(demo, "--config", str(cfg), "--out", str(demo / "r" / "p"))) == 0
    import pyarrow.parquet as pq

    meta = pq.read_schema(demo / "r" / "p.parquet").metadata
    assert json.loads(meta[b"indoornav"])["robot"]["radius"] == 0.3
    capsys.readouterr()


def test_hash_of_a_file_is_its_sha256(demo, capsys):
    import hashlib

    f = demo / "results" / "floorplans" / "Area_9" / "floorplan.png"
    assert main(["hash", str(f)]) == 0
    assert capsys.readouterr().out == f"{hashlib.sha256(f.read_bytes()).hexdigest()}  floorplan.png\n"


def test_targets_come_before_configfile():
    """``--configfile`` takes several values in snakemake: targets after it would be read as config files."""
    cmd = snakemake_cmd(["results/floorplans/Area_1/preview.png"], configfile="c.yaml")
    assert cmd[1] == "results/floorplans/Area_1/preview.png"
    assert any(a.startswith("--configfile=") for a in cmd)


def test_run_with_configfile_before_the_target_dry_runs(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("seed: 3\n")
    target = "results/floorplans/Area_1/floorplan.yaml"
    for argv in (["--configfile", str(cfg), target], [target, "--configfile", str(cfg)]):
        res = subprocess.run([sys.executable, "-m", "indoornav.cli", "run", "-n", *argv], capture_output=True,
                             text=True, timeout=300, cwd=tmp_path)
        assert res.returncode == 0, res.stderr[-3000:]
        assert "floorplan" in res.stdout and "synthesize" in res.stdout
        assert "evaluate" not in res.stdout  # only the asked-for target, not the default one
