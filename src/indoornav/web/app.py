"""The ``indoornav serve`` web app: click a start and a goal, get the expert's path and views.

Library: Flask (on Werkzeug's threaded WSGI server). It is already installed with open3d (a
dependency of ours), it is small and well kept, and its synchronous handlers fit work that is
CPU-bound numpy / OMPL / Embree calls; an async framework would add packages (starlette,
pydantic, anyio, uvicorn) and buy nothing here.

Routes (``<area>`` is checked against the run's areas, ``<key>`` against ``web_<16 hex>``;
anything else is a 404 that touches nothing):

* ``GET /`` the areas with floor plans; ``GET /area/<area>`` the page of one area;
* ``GET /api/areas``, ``GET /api/area/<area>`` (the map transform, rooms, camera, keyframes);
* ``GET /api/area/<area>/floorplan.png[?scale=1..4]`` the preview (rooms tinted and named,
  doors), as ``results/floorplans/<area>/preview.png``;
* ``POST /api/area/<area>/check`` ``{"point": {"x":, "y":} | {"room":} | "x,y", "what":
  "start"|"goal"}``: the CLI's check of one point (422 with its message and the nearest valid
  point when invalid);
* ``POST /api/area/<area>/plan`` ``{"start":, "goal":, "yaw_deg": optional}``: plans with
  :func:`indoornav.trajectories.plan_single` (the function behind ``indoornav plan``, in a
  fresh process as the CLI: see :class:`PlanPool`) into ``results/single/<area>/web_<key>.*``
  and answers the path, the steps, the keyframes and the statistics (and the ``indoornav
  plan`` command that gives the same files); a flood gets 429;
* ``GET /api/area/<area>/frame/<key>/<step>/<modality>.png[?raw=1]``: the view at one step,
  rendered on request with the dataset's renderer and camera (``raw=1``: the dataset's PNG
  encoding, e.g. uint16 millimetres for depth; otherwise colourised for the eye);
* ``GET /api/area/<area>/mesh.bin``: the area's mesh without ceilings for the page's 3D view
  (see :meth:`AreaCache.mesh_bytes`);
* ``GET /api/area/<area>/single/<key>.<ext>``: downloads (``parquet`` steps with the batch
  shards' columns, ``paths.parquet``, ``dense.parquet``, ``json`` as printed by the CLI, ``png``).

The server writes only under ``results/single/`` (the files of ``plan_single`` and the CLI's
JSON beside them; the oldest web paths are pruned past ``max_saved`` per area) and holds no
state beyond a cache per area (floor plan, clearance map, preview, renderer, recent views).
"""

from __future__ import annotations

import collections
import json
import logging
import math
import re
import shlex
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

STATIC = Path(__file__).resolve().parent / "static"
AREA_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
KEY_RE = re.compile(r"^web_[0-9a-f]{16}$")
DOWNLOADS = {"parquet": ".parquet", "paths.parquet": ".paths.parquet", "dense.parquet": ".dense.parquet",
             "json": ".json", "png": ".png"}
ACTION_NAMES = {0: "STOP", 1: "MOVE_FORWARD", 2: "TURN_LEFT", 3: "TURN_RIGHT"}
MAX_SPEC_CHARS = 100
MAX_3D_FACES = 600_000  # the 3D view shows at most this many faces (every k-th beyond; ~30 MB)
MESH_MAGIC = b"INM1"
LOOPBACK = ("127.0.0.1", "localhost", "::1")


class ServeError(ValueError):
    """The server cannot start (bad results folder, area, config); the message says why."""


class BadRequest(ValueError):
    def __init__(self, message: str, status: int = 400, **extra: Any) -> None:
        super().__init__(message)
        self.status = status
        self.extra = extra


def _finite_or_none(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating,)):
        return _finite_or_none(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, dict):
        return {k: _finite_or_none(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite_or_none(x) for x in v]
    return v


class RateLimiter:
    """At most ``n`` events per ``window_s`` seconds per client (a sliding window)."""

    def __init__(self, n: int, window_s: float) -> None:
        self.n, self.window_s = int(n), float(window_s)
        self._hits: dict[str, collections.deque] = {}
        self._lock = threading.Lock()

    def allow(self, client: str) -> bool:
        now = time.monotonic()
        with self._lock:
            if len(self._hits) > 1024:  # forget idle clients; the table stays small
                self._hits = {c: q for c, q in self._hits.items() if q and now - q[-1] < self.window_s}
            q = self._hits.setdefault(client, collections.deque())
            while q and now - q[0] >= self.window_s:
                q.popleft()
            if len(q) >= self.n:
                return False
            q.append(now)
            return True


@dataclass
class RunSettings:
    results: Path
    config: dict[str, Any]
    area: str | None
    dataset: Any  # DatasetSpec
    camera_height: float
    seed: int
    radius: float
    margin: float
    keyframes: Any  # KeyframeSpec
    config_path: str | None = None
    max_saved: int = 200
    frame_cache: int = 512


class AreaCache:
    """What one area needs, computed once: floor plan, clearance map, previews, renderer, views."""

    def __init__(self, settings: RunSettings, area: str) -> None:
        from ..floorplan import FloorPlan
        from ..planning import ClearanceMap

        self.settings = settings
        self.area = area
        self.plan_dir = settings.results / "floorplans" / area
        self.plan = FloorPlan.load(self.plan_dir)
        self.cmap = ClearanceMap.from_floorplan(self.plan, settings.radius, settings.margin)
        h, w = self.plan.shape
        self.scale = int(min(4, max(1, round(900 / max(h, w)))))
        self.mesh_ply = settings.results / "scenes" / area / "mesh.ply"
        self.mesh_labels = settings.results / "scenes" / area / "mesh_labels.parquet"
        self._png: dict[int, bytes] = {}
        self._renderer = None
        self._lock = threading.Lock()
        self._build_lock = threading.Lock()
        self._render_lock = threading.Lock()
        self._views: collections.OrderedDict = collections.OrderedDict()
        self.views_ready = False  # renderer built and one view rendered
        self.rooms = self._rooms()
        if self.mesh_ply.is_file() and self.mesh_labels.is_file():
            # load the mesh and build the Embree scene while the user picks the points
            threading.Thread(target=self._warm, name=f"warm-{area}", daemon=True).start()

    def _warm(self) -> None:
        try:
            r = self.renderer()
            rr, cc = np.nonzero(self.cmap.valid)
            if rr.size:  # one view: compiled kernels are compiled now, not on the first click
                x, y = self.plan.pixel_to_world(rr[0], cc[0])
                with self._render_lock:
                    r.render(np.array([[float(x), float(y), 0.0]]), self.settings.dataset.modalities)
            self.views_ready = True
        except Exception:  # reported on the first frame request
            log.exception("%s: building the renderer failed", self.area)

    def _rooms(self) -> list[dict[str, Any]]:
        plan = self.plan
        if plan.rooms is None or not plan.room_names:
            return []
        out = []
        ids, counts = np.unique(plan.rooms[plan.rooms > 0], return_counts=True)
        for rid, n in zip(ids.tolist(), counts.tolist()):
            name = plan.room_names.get(int(rid))
            if name:
                out.append({"id": int(rid), "name": name, "area_m2": round(n * plan.resolution**2, 2)})
        return sorted(out, key=lambda r: (re.sub(r"_\d+$", "", r["name"]), len(r["name"]), r["name"]))

    def meta(self) -> dict[str, Any]:
        plan = self.plan
        h, w = plan.shape
        ds = self.settings.dataset
        return {
            "area": self.area,
            "height": h,
            "width": w,
            "resolution": plan.resolution,
            "origin": list(plan.origin),
            "scale": self.scale,
            "extent": list(plan.extent()),
            "rooms": self.rooms,
            "robot_radius": self.settings.radius,
            "margin": self.settings.margin,
            "has_mesh": self.mesh_ply.is_file() and self.mesh_labels.is_file(),
            "dataset": {"name": ds.name, "width": int(ds.width), "height": int(ds.height),
                        "fov_deg": float(ds.fov_deg), "modalities": list(ds.modalities),
                        "camera_height": self.settings.camera_height},
            "seed": self.settings.seed,
            "mesh_offset": list(self.mesh_offset()),
            "views_ready": self.views_ready,
        }

    def preview_png(self, scale: int) -> bytes:
        from ..floorplan import render_preview

        with self._lock:
            if scale not in self._png:
                self._png[scale] = encode_png(render_preview(self.plan, scale=scale))
            return self._png[scale]

    def renderer(self):
        from ..mesh import load_mesh
        from ..rendering import Renderer

        with self._build_lock:
            if self._renderer is None:
                if not (self.mesh_ply.is_file() and self.mesh_labels.is_file()):
                    raise BadRequest(f"{self.mesh_ply} or {self.mesh_labels.name} missing: run the scenes stage "
                                     f"for {self.area} (make run) to see the camera views", 404)
                floor_z = self.plan.meta.get("floor_z")
                mesh = load_mesh(self.mesh_ply, self.mesh_labels)
                cam = self.settings.dataset.camera(self.settings.camera_height)
                # as render_shard: the camera is camera_height above the floor plan's floor
                self._renderer = Renderer(mesh, cam, nthreads=1, floor_z=None if floor_z is None else float(floor_z))
            return self._renderer

    def mesh_bytes(self) -> bytes:
        """The mesh for the 3D view, ceilings left out so that one looks in from above.

        Layout (little-endian): ``INM1``, uint32 vertices, uint32 indices, uint32 faces of the
        full mesh; float32 x, y, z per vertex relative to :meth:`mesh_offset`; uint8 r, g, b, a
        per vertex; uint32 triangle indices.
        """
        from ..classes import CLASS_ID

        with self._lock:
            cached = getattr(self, "_mesh_bytes", None)
        if cached is not None:
            return cached
        mesh = self.renderer().mesh
        keep = np.flatnonzero(mesh.face_cls != CLASS_ID["ceiling"])
        if len(keep) > MAX_3D_FACES:
            keep = keep[:: int(math.ceil(len(keep) / MAX_3D_FACES))]
        tri = mesh.triangles[keep]
        used, inv = np.unique(tri.reshape(-1), return_inverse=True)
        ox, oy, oz = self.mesh_offset()
        pos = (mesh.vertices[used].astype(np.float64) - (ox, oy, oz)).astype("<f4")
        rgba = np.concatenate([mesh.vertex_colors[used], np.full((len(used), 1), 255, np.uint8)], axis=1)
        head = MESH_MAGIC + np.array([len(used), inv.size, mesh.n_faces], "<u4").tobytes()
        data = head + pos.tobytes() + rgba.astype(np.uint8).tobytes() + inv.astype("<u4").tobytes()
        with self._lock:
            self._mesh_bytes = data
        return data

    def mesh_offset(self) -> tuple[float, float, float]:
        """World point subtracted from the 3D view's vertices: the plan's centre on the floor."""
        xmin, xmax, ymin, ymax = self.plan.extent()
        return (round((xmin + xmax) / 2, 3), round((ymin + ymax) / 2, 3),
                round(float(self.plan.meta.get("floor_z", 0.0) or 0.0), 3))

    def views(self, key: str, step: int, pose: np.ndarray) -> dict[str, np.ndarray]:
        ck = (key, step)
        with self._lock:
            if ck in self._views:
                self._views.move_to_end(ck)
                return self._views[ck]
        import inspect

        from ..rendering import depth_to_png

        r = self.renderer()
        mods = self.settings.dataset.modalities
        with self._render_lock:
            if "stored" in inspect.signature(r.render).parameters:
                out = r.render(pose[None], mods, stored=True)  # depth as the dataset stores it (uint16 mm)
            else:
                out = r.render(pose[None], mods)
        views = {m: v[0] for m, v in out.items()}
        if "depth" in views and views["depth"].dtype != np.uint16:
            views["depth"] = depth_to_png(views["depth"])
        with self._lock:
            self._views[ck] = views
            while len(self._views) > self.settings.frame_cache:
                self._views.popitem(last=False)
        return views


def encode_png(img: np.ndarray) -> bytes:
    import cv2

    a = np.ascontiguousarray(img)
    if a.ndim == 3 and a.shape[2] == 3:
        a = a[:, :, ::-1]
    ok, buf = cv2.imencode(".png", a, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:  # pragma: no cover
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _point_spec(obj: Any, what: str) -> str:
    """A start/goal of a request as the CLI's spec string ('x,y' metres or a room name)."""
    if isinstance(obj, dict) and set(obj) == {"room"}:
        room = obj["room"]
        if not isinstance(room, str) or not 0 < len(room) <= MAX_SPEC_CHARS:
            raise BadRequest(f"{what}.room = {room!r}: expected a room name (a string of 1..{MAX_SPEC_CHARS} characters)")
        return room
    if isinstance(obj, dict) and set(obj) == {"x", "y"}:
        vals = []
        for k in ("x", "y"):
            v = obj[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or abs(v) > 1e7:
                raise BadRequest(f"{what}.{k} = {v!r}: expected a finite number of metres")
            vals.append(float(v))
        # 0.1 mm: the string is short enough to paste into `indoornav plan --start=...`
        return f"{vals[0]:.4f},{vals[1]:.4f}"
    if isinstance(obj, str) and 0 < len(obj) <= MAX_SPEC_CHARS:
        return obj.strip()
    raise BadRequest(f"{what}: expected {{\"x\": metres, \"y\": metres}}, {{\"room\": name}} or the CLI's "
                     f"'x,y' / room-name string; got {str(obj)[:80]!r}")


def _nearest(cmap, x: float, y: float, component: int | None = None) -> dict[str, Any]:
    """The valid cell nearest to (x, y) (within one connected component when given)."""
    valid = cmap.valid if component is None else (cmap.components() == component) & cmap.valid
    rr, cc = np.nonzero(valid)
    if rr.size == 0:
        return {}
    xs, ys = cmap.plan.pixel_to_world(rr, cc)
    k = int(np.argmin((xs - x) ** 2 + (ys - y) ** 2))
    return {"x": float(xs[k]), "y": float(ys[k]), "row": int(rr[k]), "col": int(cc[k]),
            "distance_m": float(math.hypot(xs[k] - x, ys[k] - y))}


def _xy_of_spec(spec: str) -> tuple[float, float] | None:
    parts = spec.split(",")
    if len(parts) != 2:
        return None
    try:
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        return None
    return (x, y) if math.isfinite(x) and math.isfinite(y) else None


def load_settings(results: str | Path, config: dict[str, Any] | None, area: str | None = None,
                  dataset: str | None = None, config_path: str | None = None) -> RunSettings:
    from ..keyframes import KeyframeError, KeyframeSpec
    from ..planning import PlanningError
    from ..rendering import DatasetSpec, RenderError
    from ..trajectories import TrajectoryParams, _actions, _robot

    cfg = dict(config or {})
    res = Path(results)
    if not (res / "floorplans").is_dir():
        raise ServeError(f"{res}/floorplans: no such folder; run the workflow first (make run) or pass --results")
    try:
        params = TrajectoryParams.from_config(cfg.get("trajectories"))
        radius = _robot(cfg.get("robot"))
        _actions(cfg.get("actions"))
    except PlanningError as e:
        raise ServeError(f"config: {e}") from None
    datasets = cfg.get("datasets") or {}
    name = dataset or (list(cfg.get("default_datasets") or []) or ["rgbd64"])[0]
    if dataset and dataset not in datasets:
        raise ServeError(f"--dataset {dataset}: not in the config's datasets ({', '.join(datasets) or 'none'})")
    try:
        spec = DatasetSpec.from_config(name, datasets[name]) if name in datasets else DatasetSpec(name)
        kspec = KeyframeSpec.from_config(spec.keyframes, f"datasets.{name}.keyframes")
    except (RenderError, KeyframeError) as e:
        raise ServeError(f"config: {e}") from None
    cam_h = (cfg.get("robot") or {}).get("camera_height", 0.8)
    if not isinstance(cam_h, (int, float)) or not cam_h > 0:
        raise ServeError(f"config: robot.camera_height = {cam_h!r}: expected metres > 0")
    s = RunSettings(results=res, config=cfg, area=area, dataset=spec, camera_height=float(cam_h),
                    seed=int(cfg.get("seed", 42)), radius=radius, margin=params.margin, keyframes=kspec,
                    config_path=config_path)
    if area is not None:
        names = _area_names(s, only=False)
        if area not in names:
            raise ServeError(f"--area {area}: no {res}/floorplans/{area}/floorplan.yaml; areas with floor plans: "
                             f"{', '.join(names) or '(none)'}")
    return s


def _area_names(s: RunSettings, only: bool = True) -> list[str]:
    """The run's areas with a floor plan (only ``--area`` when given and ``only``)."""
    d = s.results / "floorplans"
    try:
        names = sorted(p.name for p in d.iterdir()
                       if AREA_RE.match(p.name) and (p / "floorplan.yaml").is_file())
    except OSError:
        return []
    return [n for n in names if not only or s.area is None or n == s.area]


def cli_command(s: RunSettings, area: str, start: str, goal: str, yaw: float | None, out: Path) -> str:
    cmd = ["indoornav", "plan", "--area", area, f"--start={start}", f"--goal={goal}"]
    if yaw is not None:
        cmd.append(f"--yaw={yaw!r}")
    if s.results != Path("results"):
        cmd += ["--results", str(s.results)]
    if s.config_path:
        cmd += ["--config", s.config_path]
    cmd += ["--out", str(out)]
    return " ".join(shlex.quote(c) for c in cmd)


def create_app(results: str | Path = "results", config: dict[str, Any] | None = None, area: str | None = None,
               dataset: str | None = None, config_path: str | None = None, host: str = "127.0.0.1",
               plan_rate: tuple[int, float] = (20, 10.0), max_pending: int = 3, max_saved: int = 200):
    """The Flask app over a results folder (``results/floorplans/<area>``, ``results/scenes/<area>``).

    ``plan_rate``: at most that many plan requests per client per window (seconds); past it,
    and when ``max_pending`` plans are running or waiting, a plan request gets 429.
    """
    from flask import Flask, Response, abort, jsonify, request, send_file

    s = load_settings(results, config, area, dataset, config_path)
    s.max_saved = int(max_saved)
    app = Flask("indoornav.web", static_folder=str(STATIC), static_url_path="/static")
    app.config["MAX_CONTENT_LENGTH"] = 16 * 1024  # a plan request is a few hundred bytes
    app.config["JSON_SORT_KEYS"] = False
    if host in LOOPBACK:
        # a page on another site cannot drive this server through DNS rebinding
        app.config["TRUSTED_HOSTS"] = ["127.0.0.1", "localhost", "::1", "[::1]"]
    caches: dict[tuple[str, int], AreaCache] = {}
    caches_lock = threading.Lock()
    planner = PlanPool()
    pending = threading.BoundedSemaphore(max(1, int(max_pending)))
    renders = threading.BoundedSemaphore(8)
    limiter = RateLimiter(*plan_rate)
    app.extensions["indoornav"] = {"settings": s, "caches": caches, "planner": planner}

    def get_area(name: str) -> AreaCache:
        if not AREA_RE.match(name) or name not in _area_names(s):
            raise BadRequest(f"unknown area {name!r}; areas: {', '.join(_area_names(s)) or '(none)'}", 404)
        mtime = (s.results / "floorplans" / name / "floorplan.yaml").stat().st_mtime_ns
        with caches_lock:
            c = caches.get((name, mtime))
            if c is None:
                for k in [k for k in caches if k[0] == name]:
                    del caches[k]
                c = caches[(name, mtime)] = AreaCache(s, name)
            return c

    app.extensions["indoornav"]["get_area"] = get_area

    def single_dir(name: str) -> Path:
        return s.results / "single" / name

    def saved(name: str, key: str, ext: str) -> Path:
        if not KEY_RE.match(key) or ext not in DOWNLOADS:
            raise BadRequest(f"no such path {key!r}.{ext}", 404)
        p = single_dir(name) / f"{key}{DOWNLOADS[ext]}"
        if not p.is_file():
            raise BadRequest(f"no such path {key}.{ext} (planned paths are kept under results/single/{name}/)", 404)
        return p

    def body_json() -> dict[str, Any]:
        doc = request.get_json(silent=True)
        if not isinstance(doc, dict):
            raise BadRequest("expected a JSON object body (Content-Type: application/json)")
        return doc

    def _page(message: str, status: int):
        """Errors of pages (not of /api/): a line of HTML for a person, with the way back."""
        import html

        body = (f"<!doctype html><meta charset=utf-8><title>indoornav: {status}</title>"
                f"<p>{html.escape(message)}</p><p><a href=\"/\">the areas of this run</a></p>")
        return Response(body, status, mimetype="text/html")

    @app.errorhandler(BadRequest)
    def _bad(e: BadRequest):
        if not request.path.startswith("/api/"):
            return _page(str(e), e.status)
        return jsonify({"error": str(e), **_finite_or_none(e.extra)}), e.status

    @app.errorhandler(404)
    def _nf(e):
        if not request.path.startswith(("/api/", "/static/")):
            return _page("not found", 404)
        return jsonify({"error": "not found"}), 404

    @app.errorhandler(405)
    def _na(e):
        return jsonify({"error": "method not allowed"}), 405

    @app.errorhandler(413)
    def _big(e):
        return jsonify({"error": f"request body over {app.config['MAX_CONTENT_LENGTH']} bytes"}), 413

    @app.errorhandler(400)
    def _b400(e):
        return jsonify({"error": getattr(e, "description", "bad request")}), 400

    @app.errorhandler(500)
    def _err(e):
        log.exception("internal error")
        return jsonify({"error": "internal error (see the server's log)"}), 500

    @app.after_request
    def _headers(resp: Response) -> Response:
        # Everything the page needs comes from this server: no CDN, no inline script.
        resp.headers["Content-Security-Policy"] = ("default-src 'self'; img-src 'self' data: blob:; "
                                                   "style-src 'self'; script-src 'self'; frame-ancestors 'none'")
        resp.headers["X-Content-Type-Options"] = "nosniff"
        resp.headers["Referrer-Policy"] = "no-referrer"
        return resp

    # -- pages ------------------------------------------------------------------------
    @app.get("/")
    def index():
        if s.area is not None:
            from flask import redirect

            return redirect(f"/area/{s.area}")
        return send_file(STATIC / "index.html", mimetype="text/html", max_age=0)

    @app.get("/area/<name>")
    def area_page(name: str):
        get_area(name)
        return send_file(STATIC / "area.html", mimetype="text/html", max_age=0)

    # -- data -------------------------------------------------------------------------
    @app.get("/api/areas")
    def api_areas():
        out = []
        for name in _area_names(s):
            plan_dir = s.results / "floorplans" / name
            out.append({"area": name, "url": f"/area/{name}",
                        "preview": f"/api/area/{name}/floorplan.png?scale=1",
                        "has_mesh": (s.results / "scenes" / name / "mesh.ply").is_file(),
                        "saved_paths": len(list(single_dir(name).glob("web_*.json"))) if single_dir(name).is_dir() else 0,
                        "floorplan": str(plan_dir / "floorplan.yaml")})
        return jsonify({"results": str(s.results), "areas": out})

    @app.get("/api/area/<name>")
    def api_area(name: str):
        return jsonify(_finite_or_none(get_area(name).meta()))

    @app.get("/api/area/<name>/floorplan.png")
    def api_floorplan(name: str):
        c = get_area(name)
        raw = request.args.get("scale", str(c.scale))
        if not raw.isdigit() or not 1 <= int(raw) <= 4:
            raise BadRequest(f"scale = {raw[:20]!r}: expected an integer 1..4 (pixels per floor-plan cell)")
        return Response(c.preview_png(int(raw)), mimetype="image/png")

    @app.post("/api/area/<name>/check")
    def api_check(name: str):
        from ..planning import PlanningError
        from ..trajectories import resolve_point

        c = get_area(name)
        doc = body_json()
        what = doc.get("what", "start")
        if what not in ("start", "goal"):
            raise BadRequest(f"what = {str(what)[:20]!r}: expected 'start' or 'goal'")
        spec = _point_spec(doc.get("point"), what)
        try:
            x, y = resolve_point(spec, c.cmap, False, what)
        except PlanningError as e:
            xy = _xy_of_spec(spec)
            raise BadRequest(str(e), 422, what=what, spec=spec,
                             nearest=_nearest(c.cmap, *xy) if xy else None) from None
        r, col = c.plan.world_to_pixel(x, y)
        return jsonify({"ok": True, "what": what, "spec": spec, "x": x, "y": y, "row": int(r), "col": int(col),
                        "room": c.plan.room_names.get(int(c.plan.room_at(x, y)), "") if c.plan.rooms is not None else ""})

    @app.post("/api/area/<name>/plan")
    def api_plan(name: str):
        import hashlib

        import pandas as pd

        from ..artifacts import write_text_atomic
        from ..planning import PlanningError
        from ..rendering import keyframe_mask, load_steps
        from ..trajectories import resolve_point
        from .cli import cli_json

        c = get_area(name)
        doc = body_json()
        start = _point_spec(doc.get("start"), "start")
        goal = _point_spec(doc.get("goal"), "goal")
        yaw = doc.get("yaw_deg")
        if yaw is not None:
            if isinstance(yaw, bool) or not isinstance(yaw, (int, float)) or not math.isfinite(yaw) or abs(yaw) > 360:
                raise BadRequest(f"yaw_deg = {str(yaw)[:20]!r}: expected degrees in [-360, 360] or null (seeded)")
            yaw = math.radians(float(yaw))
        # the CLI's checks first (on the cached map: a bad point costs no planning)
        for spec, what in ((start, "start"), (goal, "goal")):
            try:
                resolve_point(spec, c.cmap, False, what)
            except PlanningError as e:
                xy = _xy_of_spec(spec)
                raise BadRequest(str(e), 422, what=what, spec=spec,
                                 nearest=_nearest(c.cmap, *xy) if xy else None) from None
        client = request.remote_addr or "?"
        if not limiter.allow(client):
            raise BadRequest(f"too many plan requests (at most {limiter.n} per {limiter.window_s:g} s); retry shortly",
                             429)
        if not pending.acquire(blocking=False):
            raise BadRequest(f"{max_pending} plans already running or waiting; retry shortly", 429)
        try:
            key = "web_" + hashlib.sha256(json.dumps([start, goal, yaw, s.seed]).encode()).hexdigest()[:16]
            out = single_dir(name) / key
            cfg = s.config
            t0 = time.perf_counter()
            try:
                out.parent.mkdir(parents=True, exist_ok=True)
                info = planner.plan(dict(plan_dir=str(c.plan_dir), start=start, goal=goal, out_prefix=str(out),
                                         pixels=False, seed=s.seed, area=name, trajectories=cfg.get("trajectories"),
                                         robot=cfg.get("robot"), actions=cfg.get("actions"), start_yaw=yaw))
            except PlanningError as e:
                raise BadRequest(str(e), 422, spec=[start, goal]) from None
            except OSError as e:  # the server's problem, said plainly
                raise BadRequest(f"cannot write the path under {out.parent}: {e.strerror or e}; the server needs "
                                 "a writable results/single/ folder", 500) from None
            wall = time.perf_counter() - t0
            # the CLI's JSON, as `indoornav plan` prints it
            write_text_atomic(f"{out}.json", cli_json(info))
        finally:
            pending.release()
        _prune(single_dir(name), s.max_saved, keep=key)
        prow = pd.read_parquet(f"{out}.paths.parquet").iloc[0]
        dense = pd.read_parquet(f"{out}.dense.parquet", columns=["x", "y"]).to_numpy()
        steps: list[dict[str, Any]] = []
        keyframes: list[int] = []
        if info["n_steps"] and info["status"] == "ok":
            df = load_steps(f"{out}.parquet")
            keep = keyframe_mask(df, s.keyframes)
            keyframes = df["step"].to_numpy()[keep].astype(int).tolist()
            for r in df.itertuples(index=False):
                steps.append({"step": int(r.step), "x": round(float(r.x), 4), "y": round(float(r.y), 4),
                              "yaw": round(float(r.yaw), 4), "action": int(r.action),
                              "action_name": ACTION_NAMES.get(int(r.action), str(r.action)),
                              "behavior": str(r.behavior), "room_name": str(r.room_name)})
        resp: dict[str, Any] = {
            "key": key, "status": info["status"], "message": info["message"],
            "start": list(info["start"]), "goal": list(info["goal"]), "start_spec": start, "goal_spec": goal,
            "start_yaw": float(prow["start_yaw"]), "geodesic_m": info["geodesic_m"],
            "euclidean_m": float(prow["euclidean_m"]), "length_m": info["length_m"],
            "rollout_length_m": float(prow["rollout_length_m"]), "n_steps": info["n_steps"],
            "plan_time_s": info["plan_time_s"], "wall_s": wall,
            "median_clearance_m": float(prow["median_clearance_m"]), "min_clearance_m": float(prow["min_clearance_m"]),
            "rooms": [str(r) for r in (prow["rooms"] if prow["rooms"] is not None else [])],
            "room_goal": info.get("room_goal"),
            "path": np.round(dense, 4).tolist(), "steps": steps, "keyframes": keyframes,
            "downloads": {ext: f"/api/area/{name}/single/{key}.{ext}" for ext in DOWNLOADS},
            "cli": cli_command(s, name, start, goal, yaw, out),
            "frames": c.meta()["has_mesh"],
        }
        if info["status"] == "unreachable":
            # the nearest point to the goal that the start can reach
            resp["nearest"] = _nearest(c.cmap, *info["goal"], component=int(c.cmap.component_at(*info["start"])))
        return jsonify(_finite_or_none(resp))

    @app.get("/api/area/<name>/frame/<key>/<int:step>/<modality>.png")
    def api_frame(name: str, key: str, step: int, modality: str):
        import pyarrow.parquet as pq

        from ..rendering import colorize_depth, colorize_semantic, encode_for_png, png_from_depth

        c = get_area(name)
        if modality not in s.dataset.modalities:
            raise BadRequest(f"modality {modality[:20]!r}: the dataset {s.dataset.name} renders "
                             f"{', '.join(s.dataset.modalities)}", 404)
        steps_file = saved(name, key, "parquet")
        t = pq.read_table(steps_file, columns=["step", "x", "y", "yaw"]).to_pandas()
        row = t[t["step"] == step]
        if len(row) != 1:
            raise BadRequest(f"{key}: no step {step} (the path has {len(t)} steps)", 404)
        if not renders.acquire(blocking=False):
            raise BadRequest("too many frames rendering at once; retry shortly", 429)
        try:
            views = c.views(key, step, row[["x", "y", "yaw"]].to_numpy(np.float64)[0])
        finally:
            renders.release()
        img = views[modality]  # depth: uint16 millimetres, as the dataset stores it
        if request.args.get("raw") == "1":
            png = encode_png(img if modality == "depth" else encode_for_png(modality, img))
        elif modality == "depth":
            png = encode_png(colorize_depth(png_from_depth(img)))
        elif modality == "semantic":
            png = encode_png(colorize_semantic(img))
        elif modality in ("instance", "room"):
            png = encode_png(colorize_semantic((img.astype(np.int64) * 37 % 251).astype(np.uint8)))
        else:
            png = encode_png(img)
        return Response(png, mimetype="image/png", headers={"Cache-Control": "max-age=3600"})

    @app.get("/api/area/<name>/mesh.bin")
    def api_mesh(name: str):
        c = get_area(name)
        return Response(c.mesh_bytes(), mimetype="application/octet-stream", headers={"Cache-Control": "max-age=600"})

    @app.get("/api/area/<name>/single/<filename>")
    def api_download(name: str, filename: str):
        get_area(name)
        key, _, ext = filename.partition(".")
        p = saved(name, key, ext)
        mime = {"json": "application/json", "png": "image/png"}.get(ext, "application/vnd.apache.parquet")
        return send_file(p.resolve(), mimetype=mime, as_attachment=ext != "png", download_name=f"{name}_{key}{DOWNLOADS[ext]}",
                         max_age=0)

    return app


# Imported once by the fork server, so that a plan's child starts with them (an import that
# fails is skipped by multiprocessing). Nothing here draws an OMPL random number.
PRELOAD = ["indoornav.trajectories", "indoornav.planning", "indoornav.floorplan", "indoornav.artifacts", "ompl.base",
           "ompl.geometric", "ompl.util", "numpy", "pandas", "pyarrow", "pyarrow.parquet", "scipy.ndimage",
           "scipy.sparse", "scipy.sparse.csgraph", "cv2", "yaml"]


def _noop() -> None:
    return None


def _plan_in_child(kwargs: dict[str, Any]) -> dict[str, Any]:
    from ..trajectories import plan_single

    info = plan_single(**kwargs)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in info.items()}


def _child_main(kwargs: dict[str, Any], conn) -> None:
    try:
        res: tuple[str, Any] = ("ok", _plan_in_child(kwargs))
    except BaseException as e:  # sent back, raised in the server
        res = ("err", e)
    try:
        conn.send(res)
    except Exception as e:  # an exception that does not pickle
        conn.send(("err", RuntimeError(f"{type(res[1]).__name__}: {res[1]} ({e})")))
    finally:
        conn.close()


class PlanPool:
    """Runs each ``plan_single`` in a fresh process, as ``indoornav plan`` does.

    OMPL takes its seed once per process (:func:`indoornav.planning.seed_ompl`), so a plan in a
    long-lived server would draw other random numbers than the CLI and give another path for
    the same arguments. A child per plan (forked from a fork server that imported
    :data:`PRELOAD` once: no import cost, and no fork of this threaded process) gives the CLI's
    bytes; a crash or a hang there (killed after ``timeout_s``) leaves the server up. No child
    outlives its plan, so nothing lingers when the server is killed.
    """

    def __init__(self, timeout_s: float = 300.0) -> None:
        self.timeout_s = float(timeout_s)
        self._ctx = None
        self._lock = threading.Lock()

    @staticmethod
    def _main_importable() -> bool:
        """A child re-imports ``__main__`` from its module name or its file. ``python -c`` (and
        pytest-xdist's workers) have neither, and the child has nothing to re-import; a stdin
        session (``python - <<EOF``) names a file, ``<stdin>``, that a child cannot run."""
        import sys

        main = sys.modules.get("__main__")
        f = getattr(main, "__file__", None)
        return getattr(main, "__spec__", None) is not None or f is None or Path(f).is_file()

    def _context(self):
        import multiprocessing as mp

        with self._lock:
            if self._ctx is None:
                ctx = mp.get_context("forkserver")
                ctx.set_forkserver_preload(PRELOAD)
                self._ctx = ctx
            return self._ctx

    def warm(self) -> None:
        """Start the fork server (it imports OMPL, pandas, ...) before the first click needs it."""
        if self._main_importable():
            try:
                p = self._context().Process(target=_noop, daemon=True)
                p.start()
                p.join()
            except Exception:  # the first plan reports it
                log.exception("starting the planning process failed")

    def plan(self, kwargs: dict[str, Any]) -> dict[str, Any]:
        if not self._main_importable():  # pragma: no cover - python - <<EOF, notebooks
            with self._lock:
                return _plan_in_child(kwargs)
        ctx = self._context()
        r, w = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_child_main, args=(kwargs, w), name="indoornav-plan", daemon=True)
        p.start()
        w.close()
        try:
            if not r.poll(self.timeout_s):
                p.kill()
                raise RuntimeError(f"planning took over {self.timeout_s:g} s and was stopped")
            status, value = r.recv()
        except EOFError:
            raise RuntimeError(f"the planning process died (exit code {p.exitcode}); the server goes on") from None
        finally:
            r.close()
            p.join(10)
        if status == "err":
            raise value
        return value


def _prune(d: Path, max_saved: int, keep: str) -> None:
    """Delete the oldest web paths of an area beyond ``max_saved`` (only ``web_<key>.*`` files)."""
    try:
        stamps = sorted((p.stat().st_mtime_ns, p.name[: -len(".json")]) for p in d.glob("web_*.json")
                        if KEY_RE.match(p.name[: -len(".json")]))
    except OSError:
        return
    for _, key in stamps[: max(0, len(stamps) - max_saved)]:
        if key == keep:
            continue
        for suffix in DOWNLOADS.values():
            try:
                (d / f"{key}{suffix}").unlink()
            except FileNotFoundError:
                pass


def make_server(app, host: str = "127.0.0.1", port: int = 8765):
    """Werkzeug's threaded server for ``app`` (``port`` 0: a free port, see ``.server_port``)."""
    from werkzeug.serving import make_server as _make

    return _make(host, port, app, threaded=True)


def serve(results: str | Path = "results", config: dict[str, Any] | None = None, area: str | None = None,
          host: str = "127.0.0.1", port: int = 8765, dataset: str | None = None,
          config_path: str | None = None) -> int:
    """Run the server until Ctrl-C; prints the URL first (a line ``indoornav serve: http://...``)."""
    import sys

    app = create_app(results, config, area, dataset, config_path, host=host)
    ext = app.extensions["indoornav"]
    threading.Thread(target=ext["planner"].warm, name="warm-planner", daemon=True).start()
    names = _area_names(ext["settings"])
    if len(names) == 1:  # --area (or a run of one area): its plan, mesh and renderer load now

        def _load() -> None:
            try:
                ext["get_area"](names[0])
            except Exception:  # reported on the first request
                log.exception("loading %s failed", names[0])

        threading.Thread(target=_load, name="warm-area", daemon=True).start()
    import socket

    try:  # Werkzeug would print its own advice and sys.exit(1) on a busy port
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind((host, port))
        srv = make_server(app, host, port)
    except (OSError, SystemExit) as e:
        why = getattr(e, "strerror", None) or "address in use"
        raise ServeError(f"cannot listen on {host}:{port}: {why}; pick another --port (0 = any free)") from None
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{srv.server_port}/" + (f"area/{area}" if area else "")
    print(f"indoornav serve: {url}  (results {results}; Ctrl-C stops)", flush=True)
    if host not in LOOPBACK:
        print(f"indoornav serve: listening on {host}: every machine that reaches it can plan and read the "
              "results", file=sys.stderr, flush=True)
    import signal

    def _stop(signum, frame):  # SIGTERM stops as Ctrl-C does: the socket is closed
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, _stop)
    except ValueError:  # not the main thread
        pass
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        srv.server_close()
    return 0
