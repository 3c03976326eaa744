"""Area meshes from one or several 2D-3D-S OBJ files.

S3DIS's ``Area_5`` is two meshes in 2D-3D-S (``area_5a`` and ``area_5b``, the latter in its own
frame); both are read into the area's world frame and joined, with instance ids kept unique.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..mesh import LabelledMesh, save_mesh


def convert_area_meshes(obj_paths, out_ply, out_labels, rooms_csv=None, points=None) -> dict:
    """Parse each ``semantic.obj`` once, join them, cache as ``mesh.ply`` + ``mesh_labels.parquet``.

    ``points``: the area's ``points.parquet``, whose ``world_origin`` (large coordinates
    re-centred at ingest) is subtracted from the vertices so that mesh and points agree."""
    from ..artifacts import read_parquet_metadata
    from .stanford2d3ds import read_room_map, read_semantic_obj

    origin = None
    if points is not None and Path(points).is_file():
        origin = read_parquet_metadata(points).get("world_origin")

    paths = [obj_paths] if isinstance(obj_paths, (str, os.PathLike)) else list(obj_paths)
    room_map = read_room_map(rooms_csv) if rooms_csv is not None and Path(rooms_csv).is_file() else None
    parts: list[LabelledMesh] = []
    offset = 0
    for p in paths:
        if not Path(p).is_file():
            raise FileNotFoundError(f"{p}: mesh file missing; expected a 2D-3D-S semantic.obj (with semantic.mtl beside it)")
        mesh, _ = read_semantic_obj(p, room_map=room_map, origin=origin)
        if mesh.n_faces == 0:
            raise ValueError(f"{p}: no triangle found; expected an OBJ mesh with 'v' and 'f' lines (is it a mesh?)")
        if mesh.n_faces:
            mesh.face_instance = mesh.face_instance + offset
            offset = int(mesh.face_instance.max())
        parts.append(mesh)
    mesh = parts[0] if len(parts) == 1 else LabelledMesh.concatenate(parts)
    save_mesh(mesh, out_ply, out_labels)
    return {"objs": [Path(p).name for p in paths], "world_origin": origin, "n_vertices": int(len(mesh.vertices)), "n_faces": int(mesh.n_faces)}
