"""``indoornav serve``: the single-path page. API tests in process (Flask's test client), one
browser test (headless Chromium driven by Selenium) over a real server on a free port.

Ground truth: the planner and the renderer themselves -- a path planned through the page is
byte-identical to ``indoornav plan`` with the same arguments, an invalid point gets the CLI's
message, a view equals what ``render_shard`` writes into a dataset for the same step.

For the timings on the default areas, point the browser test at a finished run:
``INDOORNAV_SERVE_RESULTS=results INDOORNAV_SERVE_AREA=Area_1 .venv/bin/python -m pytest
tests/test_serve.py -k browser -s`` (``INDOORNAV_SCREENSHOT=docs/images/serve.png`` keeps the
screenshot).
"""

from __future__ import annotations

import http.client
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

AREA = "Area_7"
CORRIDOR = "Corridor_1"
CONFIG = {
    "seed": 11,
    "robot": {"radius": 0.18, "height": 1.0, "camera_height": 0.8},
    "datasets": {"rgbd64": {"width": 32, "height": 24, "fov_deg": 90, "modalities": ["rgb", "depth", "semantic"],
                            "keyframes": {"mode": "distance_angle", "distance_m": 0.5, "angle_deg": 30}}},
    "default_datasets": ["rgbd64"],
}


@pytest.fixture(scope="module")
def run_dir(small_area_files, tmp_path_factory):
    """A tiny run: the small synthetic area (floor plan + mesh) and a hand-built plan without mesh."""
    import yaml

    from indoornav.mesh import save_mesh
    from indoornav.scenes.synthetic import area_mesh
    from indoornav.trajectories import corridor_door_room_plan

    d = tmp_path_factory.mktemp("serve_run")
    res = d / "results"
    small_area_files["plan"].save(res / "floorplans" / AREA)
    mesh, _ = area_mesh(small_area_files["area"])
    save_mesh(mesh, res / "scenes" / AREA / "mesh.ply", res / "scenes" / AREA / "mesh_labels.parquet")
    corridor_door_room_plan().save(res / "floorplans" / CORRIDOR)
    (d / "config.yaml").write_text(yaml.safe_dump(CONFIG))
    return d


@pytest.fixture()
def in_run(run_dir, monkeypatch):
    """cwd = the run folder (so `results` and the CLI's config defaults are the run's)."""
    monkeypatch.chdir(run_dir)
    return run_dir


def make_app(run_dir: Path, **kw):
    from indoornav.web import create_app
    from indoornav.web.cli import plan_config

    cfg = plan_config(str(run_dir / "config.yaml"))
    return create_app(run_dir / "results", cfg, config_path=str(run_dir / "config.yaml"), **kw)


@pytest.fixture()
def client(in_run):
    return make_app(in_run).test_client()


def area_cmap(run_dir: Path, area: str = AREA):
    from indoornav.floorplan import FloorPlan
    from indoornav.planning import ClearanceMap

    return ClearanceMap.from_floorplan(FloorPlan.load(run_dir / "results" / "floorplans" / area), 0.18, 0.05)


def two_rooms_far_apart(cmap):
    """The most open points of the two rooms farthest apart in one connected region (valid points)."""
    from indoornav.trajectories import resolve_point

    pts = {}
    for name in cmap.plan.room_names.values():
        try:
            pts[name] = resolve_point(name, cmap)
        except Exception:
            continue
    names = sorted(pts)
    best = None
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if cmap.component_at(*pts[a]) != cmap.component_at(*pts[b]):
                continue
            d = np.hypot(pts[a][0] - pts[b][0], pts[a][1] - pts[b][1])
            if best is None or d > best[0]:
                best = (d, pts[a], pts[b])
    return best[1], best[2]


def wall_point(cmap):
    """A busy cell inside the map with a valid point within 1 m (a wall, not the outside)."""
    from scipy import ndimage

    plan = cmap.plan
    near = ndimage.binary_dilation(cmap.valid, iterations=int(round(0.6 / plan.resolution)))
    r, c = np.nonzero(~plan.free & near)
    k = len(r) // 2
    x, y = plan.pixel_to_world(r[k], c[k])
    return float(x), float(y)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    from indoornav import cli

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 2
            err.write(str(e.code))
    return rc, out.getvalue(), err.getvalue()


# ----------------------------------------------------------------------------------------
# API (in process)
# ----------------------------------------------------------------------------------------


def test_areas_meta_and_floorplan_image(client, in_run):
    from indoornav.floorplan import FloorPlan, render_preview
    from indoornav.artifacts import read_png

    doc = client.get("/api/areas").get_json()
    assert [a["area"] for a in doc["areas"]] == [AREA, CORRIDOR]
    assert doc["areas"][0]["has_mesh"] and not doc["areas"][1]["has_mesh"]
    page = client.get(f"/area/{AREA}")
    assert page.status_code == 200 and b"/static/area.js" in page.data
    # no CDN: every script and stylesheet of the pages is served from /static
    for html in (client.get("/").data.decode(), page.data.decode()):
        for url in re.findall(r'(?:src|href)="([^"]+)"', html):
            assert url.startswith("/"), url
    assert "script-src 'self'" in page.headers["Content-Security-Policy"]
    plan = FloorPlan.load(in_run / "results" / "floorplans" / AREA)
    meta = client.get(f"/api/area/{AREA}").get_json()
    assert (meta["height"], meta["width"]) == plan.shape
    assert meta["resolution"] == plan.resolution and tuple(meta["origin"]) == plan.origin
    assert sorted(r["name"] for r in meta["rooms"]) == sorted(set(plan.room_names.values()) & {
        plan.room_names[int(i)] for i in np.unique(plan.rooms[plan.rooms > 0])})
    png = client.get(f"/api/area/{AREA}/floorplan.png?scale=2")
    assert png.status_code == 200
    p = in_run / "fp.png"
    p.write_bytes(png.data)
    assert np.array_equal(read_png(p), render_preview(plan, scale=2))


def test_plan_is_the_cli_path(client, in_run):
    """Same arguments -> the same files, byte for byte, as `indoornav plan`; the response is those files."""
    import pandas as pd

    cmap = area_cmap(in_run)
    (sx, sy), (gx, gy) = two_rooms_far_apart(cmap)
    r = client.post(f"/api/area/{AREA}/plan", json={"start": {"x": sx, "y": sy}, "goal": {"x": gx, "y": gy},
                                                   "yaw_deg": 30})
    assert r.status_code == 200, r.get_json()
    doc = r.get_json()
    assert doc["status"] == "ok" and doc["n_steps"] > 0
    # the drawn path starts at the start and ends at the goal (0.1 mm: the spec's precision)
    assert np.allclose(doc["path"][0], [sx, sy], atol=1e-4) and np.allclose(doc["path"][-1], [gx, gy], atol=1e-4)
    assert abs(doc["start_yaw"] - np.radians(30)) < 1e-12
    prefix = in_run / "results" / "single" / AREA / doc["key"]
    steps = pd.read_parquet(f"{prefix}.parquet")
    from indoornav.trajectories import STEP_COLUMNS

    assert tuple(steps.columns) == STEP_COLUMNS  # the batch shards' columns
    assert [s["step"] for s in doc["steps"]] == steps["step"].tolist()
    paths = pd.read_parquet(f"{prefix}.paths.parquet").iloc[0]
    assert doc["length_m"] == pytest.approx(paths["length_m"]) and doc["geodesic_m"] == pytest.approx(paths["geodesic_m"])
    assert doc["rooms"] == list(paths["rooms"]) and len(doc["rooms"]) >= 2
    assert doc["keyframes"][0] == 0 and doc["keyframes"][-1] == doc["n_steps"] - 1
    # the command line the page shows gives the same bytes
    argv = shlex.split(doc["cli"])[1:]
    k = argv.index("--out")
    argv[k + 1] = str(in_run / "cli_path")
    # a fresh process, as a user runs it (OMPL takes its seed once per process)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    res = subprocess.run([sys.executable, "-m", "indoornav.cli", *argv], cwd=in_run, capture_output=True, text=True,
                         env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    for suffix in (".parquet", ".paths.parquet", ".dense.parquet", ".png"):
        assert Path(f"{prefix}{suffix}").read_bytes() == Path(f"{in_run / 'cli_path'}{suffix}").read_bytes(), suffix
    # downloads: the files themselves, the JSON as the CLI printed it (but for the file names)
    assert client.get(doc["downloads"]["parquet"]).data == Path(f"{prefix}.parquet").read_bytes()
    got = json.loads(client.get(doc["downloads"]["json"]).data)
    want = json.loads(out)
    wall_clock = ("files", "plan_time_s")  # the file names and the wall-clock planning time differ
    assert {k: v for k, v in got.items() if k not in wall_clock} == {k: v for k, v in want.items() if k not in wall_clock}


def test_rooms_by_name(client):
    r = client.post(f"/api/area/{CORRIDOR}/plan", json={"start": {"room": "office_1"}, "goal": {"room": "office_2"}})
    doc = r.get_json()
    assert r.status_code == 200 and doc["status"] == "ok"
    assert doc["rooms"] == ["office_1", "hallway_1", "office_2"]
    assert doc["frames"] is False  # no mesh for this area: no views, said so


def test_invalid_points_get_the_cli_message(client, in_run):
    cmap = area_cmap(in_run)
    x, y = wall_point(cmap)
    (sx, sy), _ = two_rooms_far_apart(cmap)
    r = client.post(f"/api/area/{AREA}/check", json={"what": "start", "point": {"x": x, "y": y}})
    assert r.status_code == 422
    doc = r.get_json()
    spec = doc["spec"]
    rc, _, err = run_cli(["plan", "--area", AREA, f"--start={spec}", f"--goal={sx},{sy}", "--config",
                          str(in_run / "config.yaml"), "--out", str(in_run / "bad")])
    assert rc == 2 and err.strip() == f"indoornav plan: {doc['error']}"
    xs, ys = (float(v) for v in spec.split(","))
    assert doc["error"] == cmap.explain_invalid(xs, ys, "--start")
    nx, ny, nr, nc, dist = cmap.nearest_valid(xs, ys)
    assert (doc["nearest"]["x"], doc["nearest"]["y"], doc["nearest"]["row"], doc["nearest"]["col"]) == (nx, ny, nr, nc)
    # the plan request says which point is bad, with the same message
    r = client.post(f"/api/area/{AREA}/plan", json={"start": {"x": sx, "y": sy}, "goal": {"x": x, "y": y}})
    assert r.status_code == 422 and r.get_json()["what"] == "goal"
    assert r.get_json()["error"] == cmap.explain_invalid(xs, ys, "--goal")
    # outside the map
    r = client.post(f"/api/area/{AREA}/check", json={"what": "goal", "point": {"x": -1e3, "y": 5.0}})
    assert r.status_code == 422 and "outside the map" in r.get_json()["error"]
    # an unknown cell (no scan there)
    unknown = cmap.plan.unknown
    assert unknown is not None and unknown.any()
    rr, cc = np.nonzero(unknown)
    ux, uy = (float(v) for v in cmap.plan.pixel_to_world(rr[len(rr) // 2], cc[len(cc) // 2]))
    r = client.post(f"/api/area/{AREA}/check", json={"what": "goal", "point": {"x": ux, "y": uy}})
    spec = r.get_json()["spec"]
    xs, ys = (float(v) for v in spec.split(","))
    assert r.status_code == 422 and r.get_json()["error"] == cmap.explain_invalid(xs, ys, "--goal")


def test_unreachable_goal_marks_the_nearest_reachable_point(client, in_run):
    r = client.post(f"/api/area/{CORRIDOR}/plan", json={"start": {"room": "office_1"}, "goal": {"room": "storage_1"}})
    doc = r.get_json()
    assert r.status_code == 200 and doc["status"] == "unreachable" and doc["geodesic_m"] is None
    rc, out, _ = run_cli(["plan", "--area", CORRIDOR, "--start", "office_1", "--goal", "storage_1", "--config",
                          str(in_run / "config.yaml"), "--out", str(in_run / "unreach")])
    assert rc == 1 and json.loads(out)["message"] == doc["message"]
    cmap = area_cmap(in_run, CORRIDOR)
    n = doc["nearest"]
    assert cmap.is_valid(n["x"], n["y"]) and cmap.component_at(n["x"], n["y"]) == cmap.component_at(*doc["start"])
    # storage_1 is walled off at x in [3.65, 4.35]: the nearest reachable point is just outside it
    assert 3.0 < n["x"] < 5.0 and n["distance_m"] < 1.0


def test_views_are_the_dataset_renderer(client, in_run):
    """A raw view from the page equals the frame render_shard writes for the same step."""
    from indoornav.artifacts import read_png
    from indoornav.rendering import DatasetSpec, frame_file, render_shard

    cmap = area_cmap(in_run)
    (sx, sy), (gx, gy) = two_rooms_far_apart(cmap)
    doc = client.post(f"/api/area/{AREA}/plan", json={"start": {"x": sx, "y": sy}, "goal": {"x": gx, "y": gy}}).get_json()
    res = in_run / "results"
    spec = DatasetSpec.from_config("rgbd64", CONFIG["datasets"]["rgbd64"])
    out = in_run / "render_check"
    render_shard(res / "single" / AREA / f"{doc['key']}.parquet", res / "scenes" / AREA / "mesh.ply",
                 res / "scenes" / AREA / "mesh_labels.parquet", res / "floorplans" / AREA, out, spec,
                 camera_height=CONFIG["robot"]["camera_height"], nthreads=1)
    import pandas as pd

    frames = pd.read_parquet(out / "frames.parquet")
    assert frames["step"].tolist() == doc["keyframes"]  # the page's keyframes are the dataset's
    try:  # the dataset's reader (container or PNG layout) when there is one
        from indoornav.data import open_shard

        shard = open_shard(out)
        dataset_view = lambda m, i: shard.read(m, i)  # noqa: E731
    except ImportError:
        dataset_view = lambda m, i: read_png(out / frame_file(m, 0, int(frames["step"][i])))  # noqa: E731
    for i in (0, len(frames) // 2, len(frames) - 1):
        step = int(frames["step"][i])
        for m in ("rgb", "depth", "semantic"):
            r = client.get(f"/api/area/{AREA}/frame/{doc['key']}/{step}/{m}.png?raw=1")
            assert r.status_code == 200
            p = in_run / f"view_{m}.png"
            p.write_bytes(r.data)
            want = dataset_view(m, i)
            assert want.any() and np.array_equal(read_png(p), want), (m, step)
        assert client.get(f"/api/area/{AREA}/frame/{doc['key']}/{step}/depth.png").status_code == 200
    assert client.get(f"/api/area/{AREA}/frame/{doc['key']}/99999/rgb.png").status_code == 404
    assert client.get(f"/api/area/{AREA}/frame/{doc['key']}/0/instance.png").status_code == 404


def test_mesh_for_the_3d_view(client, in_run):
    """The 3D view's mesh is the area's mesh without its ceiling faces, in the plan-centred frame."""
    from indoornav.classes import CLASS_ID
    from indoornav.mesh import load_mesh

    res = in_run / "results"
    mesh = load_mesh(res / "scenes" / AREA / "mesh.ply", res / "scenes" / AREA / "mesh_labels.parquet")
    r = client.get(f"/api/area/{AREA}/mesh.bin")
    assert r.status_code == 200
    data = r.data
    assert data[:4] == b"INM1"
    nv, ni, total = np.frombuffer(data[4:16], "<u4")
    assert total == mesh.n_faces
    pos = np.frombuffer(data[16:16 + 12 * nv], "<f4").reshape(-1, 3)
    idx = np.frombuffer(data[16 + 16 * nv:16 + 16 * nv + 4 * ni], "<u4").reshape(-1, 3)
    keep = mesh.face_cls != CLASS_ID["ceiling"]
    assert len(idx) == keep.sum() and keep.sum() < mesh.n_faces
    offset = np.array(client.get(f"/api/area/{AREA}").get_json()["mesh_offset"])
    want = mesh.vertices[mesh.triangles[keep]].astype(np.float64)
    assert np.allclose(pos[idx].astype(np.float64) + offset, want, atol=1e-4)
    assert client.get(f"/api/area/{CORRIDOR}/mesh.bin").status_code == 404  # no mesh: said so


def _tree(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


def test_bad_requests_get_4xx_and_touch_nothing(in_run):
    app = make_app(in_run, plan_rate=(3, 60.0))
    c = app.test_client()
    before = _tree(in_run)
    for url in ("/area/Nope", "/api/area/Nope", "/api/area/..%2F..%2Fetc%2Fpasswd", "/area/../../etc/passwd",
                "/static/../../../../etc/passwd", "/static/..%2F..%2Fapp.py", f"/api/area/{AREA}/single/passwd",
                f"/api/area/{AREA}/single/..%2F..%2Ffloorplans%2F{AREA}%2Ffloorplan.yaml",
                f"/api/area/{AREA}/single/web_0123456789abcdef.json", f"/api/area/{AREA}/frame/web_x/0/rgb.png"):
        assert c.get(url).status_code == 404, url
    page = c.get("/area/Nope")
    assert page.mimetype == "text/html" and b"unknown area" in page.data and b'href="/"' in page.data
    assert c.get(f"/area/{AREA}%3Cscript%3E").data.count(b"<script") == 0  # echoed names are escaped
    assert c.get(f"/api/area/{AREA}/floorplan.png?scale=100000").status_code == 400
    assert c.get(f"/api/area/{AREA}/floorplan.png?scale=abc").status_code == 400
    post = lambda body, **kw: c.post(f"/api/area/{AREA}/plan", **({"json": body} if body is not None else kw))
    assert post({"start": {"x": "abc", "y": 1}, "goal": {"x": 1, "y": 1}}).status_code == 400
    assert post({"start": {"x": float("nan"), "y": 1}, "goal": {"x": 1, "y": 1}}).status_code == 400
    assert post({"start": "3,4"}).status_code == 400
    assert post({"start": {"room": "x" * 500}, "goal": {"room": "office_1"}}).status_code == 400
    assert post({"start": {"room": "nowhere_1"}, "goal": {"room": "office_1"}}).status_code == 422
    assert post(None, data="not json", content_type="application/json").status_code == 400
    assert post(None, data="x" * 100_000, content_type="application/json").status_code == 413
    assert c.get(f"/api/area/{AREA}/plan").status_code == 405
    assert c.get("/", headers={"Host": "evil.example:8765"}).status_code == 400  # DNS rebinding
    assert _tree(in_run) == before  # nothing written, nothing touched
    # a flood: past the rate, 429; the server answers the rest as before
    cmap = area_cmap(in_run)
    (sx, sy), (gx, gy) = two_rooms_far_apart(cmap)
    codes = [post({"start": {"x": sx, "y": sy}, "goal": {"x": gx, "y": gy}}).status_code for _ in range(6)]
    assert codes == [200] * 3 + [429] * 3
    assert c.get("/api/areas").status_code == 200
    # the plans wrote under results/single/ only
    changed = {k for k, v in _tree(in_run).items() if before.get(k) != v}
    assert changed and all(k.startswith("results/single/") for k in changed), changed


def test_concurrent_flood_on_a_live_server(in_run):
    """Many plan requests at once on the real threaded server: 200 or 429, never a crash."""
    from indoornav.web.app import make_server

    app = make_app(in_run, plan_rate=(1000, 1.0), max_pending=1, max_saved=2)
    srv = make_server(app, "127.0.0.1", 0)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    codes = []

    def one(i):
        conn = http.client.HTTPConnection("127.0.0.1", srv.server_port, timeout=60)
        body = json.dumps({"start": {"room": "office_1"}, "goal": {"room": "office_2"}, "yaw_deg": i})
        conn.request("POST", f"/api/area/{CORRIDOR}/plan", body, {"Content-Type": "application/json"})
        codes.append(conn.getresponse().status)
        conn.close()

    try:
        ts = [threading.Thread(target=one, args=(i,)) for i in range(12)]
        for t in ts:
            t.start()
        for t in ts:
            t.join(60)
        assert sorted(set(codes)) == [200, 429] and len(codes) == 12
        # raw, un-normalised traversal on the socket
        conn = http.client.HTTPConnection("127.0.0.1", srv.server_port, timeout=10)
        for path in ("/static/../../../../../etc/passwd", "/area/../../etc/passwd", "/api/area/../../../etc/passwd"):
            conn.request("GET", path)
            resp = conn.getresponse()
            assert resp.status == 404 and b"root:" not in resp.read(), path
        conn.close()
        # pruning keeps the newest max_saved paths of the area
        assert len(list((in_run / "results" / "single" / CORRIDOR).glob("web_*.json"))) <= 2 + 1
        one(99)
        assert codes[-1] == 200
    finally:
        srv.shutdown()
        srv.server_close()


def test_serve_command_line(in_run):
    rc, _, err = run_cli(["serve", "--results", str(in_run / "results"), "--area", "Nope", "--port", "0"])
    assert rc == 2 and err.startswith("indoornav serve: --area Nope") and AREA in err
    rc, _, err = run_cli(["serve", "--results", str(in_run / "nowhere"), "--port", "0"])
    assert rc == 2 and "floorplans" in err and "Traceback" not in err
    import socket

    with socket.socket() as busy:  # a port in use: one line, exit 2
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        rc, _, err = run_cli(["serve", "--results", str(in_run / "results"), "--port", str(busy.getsockname()[1])])
    assert rc == 2 and "pick another --port" in err
    from indoornav.cli import build_parser

    with pytest.raises(SystemExit), redirect_stderr(io.StringIO()):
        build_parser().parse_args(["serve", "--port", "99999"])
    args = build_parser().parse_args(["serve"])
    assert (args.host, args.port, args.results) == ("127.0.0.1", 8765, "results")


# ----------------------------------------------------------------------------------------
# Browser
# ----------------------------------------------------------------------------------------


def _chromium():
    for b, d in (("/usr/bin/chromium", "/usr/bin/chromedriver"),):
        if Path(b).exists() and Path(d).exists():
            return b, d
    return None


@pytest.fixture()
def server(run_dir):
    """`indoornav serve` in a subprocess on a free port (over INDOORNAV_SERVE_RESULTS when set)."""
    results = os.environ.get("INDOORNAV_SERVE_RESULTS")
    area = os.environ.get("INDOORNAV_SERVE_AREA", AREA)
    root = Path(results).resolve().parent if results else run_dir
    cmd = [sys.executable, "-m", "indoornav.cli", "serve", "--results", str(Path(results).resolve()) if results
           else str(run_dir / "results"), "--port", "0", "--area", area]
    if not results:
        cmd += ["--config", str(run_dir / "config.yaml")]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    proc = subprocess.Popen(cmd, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline()
    m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
    if not m:
        proc.kill()
        pytest.fail(f"no URL printed: {line!r} {proc.stderr.read()[-2000:]}")
    yield {"url": f"http://127.0.0.1:{m.group(1)}", "results": Path(results).resolve() if results else run_dir / "results",
           "area": area, "proc": proc}
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
    # no planning process (or its fork server) outlives the server
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _processes_mentioning(str(root)):
        time.sleep(0.2)
    assert not _processes_mentioning(str(root))


def _processes_mentioning(text: str) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                if text in (d / "cmdline").read_bytes().decode(errors="replace"):
                    out.append(int(d.name))
            except OSError:
                pass
    return out


@pytest.mark.slow
def test_browser_click_start_goal_frames_and_wall(server, tmp_path):
    pytest.importorskip("selenium")
    found = _chromium()
    if found is None:
        pytest.skip("chromium / chromium-driver not installed (make system-deps installs them)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.actions.action_builder import ActionBuilder
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    from indoornav.floorplan import FloorPlan
    from indoornav.planning import ClearanceMap

    area = server["area"]
    plan = FloorPlan.load(server["results"] / "floorplans" / area)
    cmap = ClearanceMap.from_floorplan(plan, 0.18, 0.05)
    (sx, sy), (gx, gy) = two_rooms_far_apart(cmap)
    wx, wy = wall_point(cmap)

    # the server loads the area's mesh and renderer at start: wait for it, so that the timings
    # below are those of a click on a page that is up (not of the start-up)
    import urllib.request

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        with urllib.request.urlopen(f"{server['url']}/api/area/{area}", timeout=30) as resp:
            if json.loads(resp.read())["views_ready"]:
                break
        time.sleep(0.25)
    opts = webdriver.ChromeOptions()
    opts.binary_location = found[0]
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1500,1650",
              "--force-device-scale-factor=1"):
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(found[1]), options=opts)
    try:
        driver.get(f"{server['url']}/area/{area}")
        wait = WebDriverWait(driver, 30)
        wait.until(lambda d: d.execute_script("return document.body.dataset.ready === '1'"))
        svg = driver.find_element(By.ID, "overlay")
        meta = driver.execute_script("return state.meta")
        rect = driver.execute_script("const r = arguments[0].getBoundingClientRect();"
                                     "return [r.left, r.top, r.width, r.height];", svg)
        ratio = rect[2] / (meta["width"] * meta["scale"])

        def client_xy(x, y):  # world metres -> integer pixel offset from the overlay's top-left corner
            px = (x - meta["origin"][0]) / meta["resolution"] * meta["scale"]
            py = (meta["height"] - (y - meta["origin"][1]) / meta["resolution"]) * meta["scale"]
            return int(round(px * ratio)), int(round(py * ratio))

        def click(ox, oy):
            """Click at an offset from the overlay's corner; returns the offset actually clicked (the
            pointer takes whole viewport pixels)."""
            # the point in the middle of the viewport, then a move in viewport coordinates (an
            # element origin would mean the centre of its *visible* part)
            r = driver.execute_script("window.scrollBy(0, arguments[0].getBoundingClientRect().top + arguments[1]"
                                      " - window.innerHeight / 2); const r = arguments[0].getBoundingClientRect();"
                                      "return [r.left, r.top, r.width];", svg, oy)
            vx, vy = int(round(r[0] + ox)), int(round(r[1] + oy))
            ab = ActionBuilder(driver)
            ab.pointer_action.move_to_location(vx, vy)
            ab.pointer_action.click()
            ab.perform()
            k = meta["width"] * meta["scale"] / r[2]  # CSS pixels -> floor-plan image pixels
            return (vx - r[0]) * k, (vy - r[1]) * k

        s_click = click(*client_xy(sx, sy))
        wait.until(lambda d: d.find_element(By.ID, "start").get_attribute("visibility") == "visible")
        g_click = click(*client_xy(gx, gy))
        wait.until(lambda d: d.find_element(By.ID, "path").get_attribute("points"))
        ends = driver.execute_script(  # the drawn end points, in floor-plan image pixels
            "const p = $('path').points, a = p.getItem(0), b = p.getItem(p.numberOfItems - 1);"
            "return [[a.x, a.y], [b.x, b.y]];")
        # the path starts where the start was clicked and ends where the goal was (sub-pixel)
        assert np.hypot(ends[0][0] - s_click[0], ends[0][1] - s_click[1]) <= 1.0, (ends, s_click)
        assert np.hypot(ends[1][0] - g_click[0], ends[1][1] - g_click[1]) <= 1.0, (ends, g_click)
        assert driver.find_element(By.ID, "status").text == "ok"
        wait.until(lambda d: d.execute_script(
            "return ['view-rgb', 'view-depth', 'view-semantic'].every(id => $(id).complete && $(id).naturalWidth > 0)"
            " && window.indoornavTimings.frames_ms !== undefined"))
        timings = driver.execute_script("return window.indoornavTimings")
        ds = meta["dataset"]
        assert driver.execute_script("return $('view-depth').naturalWidth") == ds["width"]
        caption0 = driver.find_element(By.ID, "frame-caption").text
        slider = driver.find_element(By.ID, "slider")
        slider.send_keys(Keys.END)
        wait.until(lambda d: d.find_element(By.ID, "frame-caption").text != caption0)
        assert "STOP" in driver.find_element(By.ID, "frame-caption").text  # the last keyframe: the expert stops
        slider.send_keys(Keys.HOME)
        for _ in range(3):
            slider.send_keys(Keys.RIGHT)
        wait.until(lambda d: d.execute_script("return !state.loading && state.frame === 3"))
        shot = tmp_path / "serve.png"
        driver.execute_script("window.scrollTo(0, 0)")
        driver.save_screenshot(str(shot))
        keep = os.environ.get("INDOORNAV_SCREENSHOT")
        if keep:
            shutil.copyfile(shot, keep)
        print(f"\nserve timings on {area} ({plan.shape[1]}x{plan.shape[0]} cells): click -> path drawn "
              f"{timings['path_ms']:.0f} ms (server {timings['server_s'] * 1000:.0f} ms), -> first frames "
              f"{timings['frames_ms']:.0f} ms; screenshot {shot}")

        # the 3D view: the mesh, the path (red) and the camera (orange) drawn
        driver.find_element(By.ID, "show3d").click()
        wait.until(lambda d: d.execute_script("return window.indoornav3d.ready || window.indoornav3d.error"))
        assert driver.execute_script("return window.indoornav3d.error") is None
        counts = driver.execute_script(
            "const v = window.indoornav3d, gl = v.gl, w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;"
            "const px = new Uint8Array(w * h * 4); gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);"
            "let mesh = 0, red = 0, orange = 0;"
            "for (let i = 0; i < px.length; i += 4) { const r = px[i], g = px[i + 1], b = px[i + 2];"
            "  if (Math.abs(r - 245) > 6 || Math.abs(g - 245) > 6 || Math.abs(b - 242) > 6) mesh++;"
            "  if (r > 190 && g < 60 && b < 60) red++; if (r > 230 && g > 120 && g < 190 && b < 40) orange++; }"
            "return [mesh / (w * h), red, orange];")
        assert counts[0] > 0.2 and counts[1] > 50 and counts[2] > 5, counts
        driver.execute_script("window.scrollTo(0, 0)")
        driver.save_screenshot(str(shot))
        if keep:
            shutil.copyfile(shot, keep)

        # a click inside a wall: the CLI's message, the nearest valid point marked, the path kept
        click(*client_xy(wx, wy))
        box = driver.find_element(By.ID, "message")
        wait.until(lambda d: box.is_displayed() and box.text)
        spec = box.get_attribute("data-spec")
        xs, ys = (float(v) for v in spec.split(","))
        assert box.text == cmap.explain_invalid(xs, ys, "--start")
        assert driver.find_element(By.ID, "nearest").get_attribute("visibility") == "visible"
        nx, ny, *_ = cmap.nearest_valid(xs, ys)
        assert np.allclose([float(driver.find_element(By.ID, "nearest").get_attribute("data-x")),
                            float(driver.find_element(By.ID, "nearest").get_attribute("data-y"))], [nx, ny])
        assert driver.find_element(By.ID, "rejected").get_attribute("visibility") == "visible"
        assert driver.find_element(By.ID, "path").get_attribute("points")  # the last path stays
        driver.execute_script("window.scrollTo(0, 0)")
        driver.save_screenshot(str(tmp_path / "serve_wall.png"))
        if keep:
            shutil.copyfile(tmp_path / "serve_wall.png", str(Path(keep).with_name(Path(keep).stem + "_wall.png")))
        logs = driver.get_log("browser")
        # no script error (the 422 of the wall click is a network entry, as it should be)
        assert not [e for e in logs if e["level"] == "SEVERE" and e.get("source") != "network"], logs
        assert not [e for e in logs if "favicon" in e["message"]], logs
    finally:
        driver.quit()
    assert server["proc"].poll() is None  # still up
