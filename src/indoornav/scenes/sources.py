"""Scene sources beyond S3DIS text: 2D-3D-S meshes alone, ROS map_server maps, unlabelled scans.

One call per area converts the source into the files every later stage reads
(``points.parquet``, ``rooms.csv``; a mesh for renders under ``<scene>/import/``):

* ``stanford2d3ds``: ``area_N/3d/semantic.obj`` parsed once; points sampled on its faces;
* ``rosmap``: a map_server image + yaml; the floor plan is the map itself (exact), and for
  renders the busy cells are extruded into grey walls with a floor and a ceiling;
* ``unlabelled``: a point cloud (PLY, PCD, xyz / xyzrgb text) or a mesh (PLY, OBJ) with no
  classes: up axis, floor and ceiling found, points labelled floor / ceiling / clutter; a
  mesh for renders is the input mesh, or a surface reconstruction when ``reconstruct`` is set.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

SOURCES = ("synthetic", "s3dis", "stanford2d3ds", "rosmap", "unlabelled", "rgbd")


class SourceError(ValueError):
    """A scene source that cannot be read; the message names the path and what was expected."""


def check_root(source: str, root: str | os.PathLike, area: str) -> Path:
    """The path of an area's source, checked to exist and look like what the source needs."""
    p = Path(root)
    where = f"scenes (area {area}, source {source})"
    if source == "s3dis":
        if not p.is_dir():
            raise SourceError(f"{where}: {p} is not a folder; expected Stanford3dDataset_v1.2/{area} with <room>/Annotations/*.txt")
    elif source == "stanford2d3ds":
        if not p.is_file() or p.suffix.lower() != ".obj":
            raise SourceError(f"{where}: {p} missing; expected a 2D-3D-S area_N/3d/semantic.obj")
    elif source == "rosmap":
        if not p.is_file() or p.suffix.lower() not in (".yaml", ".yml"):
            raise SourceError(f"{where}: {p} missing; expected a map_server yaml (image, resolution, origin, ...)")
    elif source == "rgbd":
        if not p.is_dir():
            raise SourceError(f"{where}: {p} is not a folder; expected an RGB-D sequence (ScanNet exported frames, "
                              "7-Scenes or TUM RGB-D layout)")
    elif source == "unlabelled":
        if not p.is_file() or p.suffix.lower() not in (".ply", ".pcd", ".obj", ".xyz", ".xyzrgb", ".txt", ".pts", ".csv"):
            raise SourceError(f"{where}: {p} missing; expected a point cloud or mesh (.ply, .pcd, .obj, .xyz, .xyzrgb)")
    else:
        raise SourceError(f"{where}: unknown source {source!r}; expected one of {', '.join(SOURCES)}")
    return p


def source_files(source: str, root: str | os.PathLike) -> list[str]:
    """Every file an imported area is read from (the workflow's rule input): the OBJ, the scan,
    or a ROS map's yaml and image. (OBJ materials come from the ``usemtl`` names; the MTL
    file is not read.)"""
    if source == "rosmap":
        from .rosmap import map_files

        return map_files(root)
    if source == "rgbd":
        from .rgbd import sequence_files

        return sequence_files(root)
    return [str(root)]


def import_scene(source: str, path, scene_dir, area: str, seed: int = 0, options: dict[str, Any] | None = None) -> dict:
    """Convert one area: ``points.parquet`` and ``rooms.csv`` into ``scene_dir``; a mesh (if any)
    into ``scene_dir/import/``; for ``rosmap`` the exact floor plan into ``scene_dir/import/floorplan``."""
    opts = dict(options or {})
    path = check_root(source, path, area)
    try:
        return _import_scene(source, path, scene_dir, area, seed, opts)
    except MemoryError as e:
        raise MemoryError(f"{path}: {str(e).replace('<area>', area)}") from None


def _import_scene(source: str, path: Path, scene_dir, area: str, seed: int, opts: dict) -> dict:
    scene_dir = Path(scene_dir)
    imp = scene_dir / "import"
    # Convert in a temporary folder, then move into place: a failure leaves earlier files alone.
    with tempfile.TemporaryDirectory(dir=scene_dir.parent if scene_dir.parent.exists() else None) as tmp:
        tmp = Path(tmp)
        if source == "stanford2d3ds":
            from .stanford2d3ds import mesh_to_scene

            info = mesh_to_scene(path, tmp, density_per_m2=float(opts.get("density", 2500.0)), seed=seed, area_name=area)
        elif source == "rosmap":
            from .rosmap import convert_ros_map

            info = convert_ros_map(path, tmp, floorplan_dir=tmp / "floorplan", wall_height=float(opts.get("wall_height", 2.5)),
                                   points_density=float(opts.get("density", 400.0)), seed=seed)
        elif source == "rgbd":
            from .rgbd import rgbd_to_scene

            kw = {k: opts[k] for k in ("up", "layout", "voxel", "depth_trunc") if k in opts}
            info = rgbd_to_scene(path, tmp, seed=seed, **kw)
        else:
            from .unlabelled import unlabelled_to_scene

            kw = {k: opts[k] for k in ("up",) if k in opts}
            if "density" in opts:
                kw["mesh_density_per_m2"] = float(opts["density"])
            info = unlabelled_to_scene(path, tmp, reconstruct=opts.get("reconstruct"), seed=seed, **kw)
        scene_dir.mkdir(parents=True, exist_ok=True)
        if imp.exists():
            shutil.rmtree(imp)
        imp.mkdir(parents=True)
        for name in ("mesh.ply", "mesh_labels.parquet", "frame.json"):
            if (tmp / name).exists():
                os.replace(tmp / name, imp / name)
        if (tmp / "floorplan").exists():
            shutil.move(str(tmp / "floorplan"), str(imp / "floorplan"))
        os.replace(tmp / "rooms.csv", scene_dir / "rooms.csv")
        os.replace(tmp / "points.parquet", scene_dir / "points.parquet")
    return info


def export_mesh(scene_dir, out_ply, out_labels, area: str, source: str) -> None:
    """The imported mesh as the area's ``mesh.ply`` + ``mesh_labels.parquet``, or a clear error."""
    imp = Path(scene_dir) / "import"
    ply, labels = imp / "mesh.ply", imp / "mesh_labels.parquet"
    if not ply.exists():
        raise SourceError(
            f"scenes.per_area.{area}: the {source} source has no mesh, and renders need one; set "
            f"scenes.per_area.{area}.reconstruct: poisson (or ball_pivoting) to build one from the points"
        )
    from ..artifacts import atomic_path

    for src, dst in ((ply, out_ply), (labels, out_labels)):
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)


def export_floorplan(scene_dir, out_dir, preview, preview_scale: int = 2) -> None:
    """A map-only area: its map is the floor plan (written with the usual files and preview)."""
    from ..floorplan import FloorPlan, save_preview

    import numpy as np

    plan = FloorPlan.load(Path(scene_dir) / "import" / "floorplan")
    plan.meta.setdefault("floor_z", 0.0)
    if plan.rooms is None:
        plan.rooms = np.zeros(plan.shape, np.uint16)
    if plan.doors is None:
        plan.doors = np.zeros(plan.shape, bool)
    plan.save(out_dir)
    save_preview(plan, preview, scale=preview_scale)
