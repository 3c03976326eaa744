"""A triangle mesh with a label per face: the scene representation the renderer consumes.

On disk (``results/scenes/{area}/``):

* ``mesh.ply``: binary little-endian PLY, float32 vertices (world frame, z up, metres),
  uint8 vertex colours, int32 triangle indices;
* ``mesh_labels.parquet``: one row per face in the same order, columns ``cls`` (uint8,
  index into :data:`indoornav.classes.CLASSES`), ``instance`` (int32, unique within the
  area), ``room`` (int32, the id in ``rooms.csv``; -1 where unknown).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .artifacts import atomic_path, write_parquet_atomic


@dataclass
class LabelledMesh:
    vertices: np.ndarray  # (N, 3) float
    triangles: np.ndarray  # (M, 3) int32
    vertex_colors: np.ndarray  # (N, 3) uint8
    face_cls: np.ndarray  # (M,) uint8
    face_instance: np.ndarray  # (M,) int32
    face_room: np.ndarray  # (M,) int32

    def __post_init__(self) -> None:
        self.vertices = np.asarray(self.vertices, dtype=np.float32).reshape(-1, 3)
        self.triangles = np.asarray(self.triangles, dtype=np.int32).reshape(-1, 3)
        self.vertex_colors = np.asarray(self.vertex_colors, dtype=np.uint8).reshape(-1, 3)
        m = len(self.triangles)
        self.face_cls = np.asarray(self.face_cls, dtype=np.uint8).reshape(m)
        self.face_instance = np.asarray(self.face_instance, dtype=np.int32).reshape(m)
        self.face_room = np.asarray(self.face_room, dtype=np.int32).reshape(m)
        if len(self.vertex_colors) != len(self.vertices):
            raise ValueError(
                f"mesh has {len(self.vertices)} vertices but {len(self.vertex_colors)} colours"
            )
        if m and (self.triangles.min() < 0 or self.triangles.max() >= len(self.vertices)):
            raise ValueError("mesh triangle indices out of range")

    @property
    def n_faces(self) -> int:
        return len(self.triangles)

    def face_normals(self) -> np.ndarray:
        v = self.vertices.astype(np.float64)
        t = self.triangles
        n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return (n / np.maximum(norm, 1e-12)).astype(np.float32)

    @staticmethod
    def concatenate(parts: list["LabelledMesh"]) -> "LabelledMesh":
        offs = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        return LabelledMesh(
            vertices=np.concatenate([p.vertices for p in parts]),
            triangles=np.concatenate([p.triangles + o for p, o in zip(parts, offs)]),
            vertex_colors=np.concatenate([p.vertex_colors for p in parts]),
            face_cls=np.concatenate([p.face_cls for p in parts]),
            face_instance=np.concatenate([p.face_instance for p in parts]),
            face_room=np.concatenate([p.face_room for p in parts]),
        )


def save_mesh(mesh: LabelledMesh, ply_path: str | os.PathLike, labels_path: str | os.PathLike) -> None:
    """Write ``mesh.ply`` and ``mesh_labels.parquet`` atomically."""
    import pyarrow as pa

    n, m = len(mesh.vertices), len(mesh.triangles)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment indoornav LabelledMesh\n"
        f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"element face {m}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    vdt = np.dtype([("p", "<f4", 3), ("c", "u1", 3)])
    vbuf = np.empty(n, dtype=vdt)
    vbuf["p"] = mesh.vertices
    vbuf["c"] = mesh.vertex_colors
    fdt = np.dtype([("k", "u1"), ("i", "<i4", 3)])
    fbuf = np.empty(m, dtype=fdt)
    fbuf["k"] = 3
    fbuf["i"] = mesh.triangles
    with atomic_path(ply_path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header)
            f.write(vbuf.tobytes())
            f.write(fbuf.tobytes())
    table = pa.table(
        {
            "cls": pa.array(mesh.face_cls, pa.uint8()),
            "instance": pa.array(mesh.face_instance, pa.int32()),
            "room": pa.array(mesh.face_room, pa.int32()),
        }
    )
    write_parquet_atomic(table, labels_path, metadata={"n_faces": m, "ply": Path(ply_path).name})


def load_mesh(ply_path: str | os.PathLike, labels_path: str | os.PathLike) -> LabelledMesh:
    """Read a mesh written by :func:`save_mesh` (a fast path for our own PLY layout)."""
    import pyarrow.parquet as pq

    ply_path = Path(ply_path)
    if not ply_path.is_file():
        raise FileNotFoundError(f"{ply_path}: mesh file missing (expected a PLY written by the scenes stage)")
    with open(ply_path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError(f"{ply_path}: not a PLY mesh (no 'ply' magic or 'end_header')")
    header = data[:end].decode("ascii", "replace").splitlines()
    n = m = None
    for line in header:
        parts = line.split()
        if parts[:2] == ["element", "vertex"]:
            n = int(parts[2])
        elif parts[:2] == ["element", "face"]:
            m = int(parts[2])
    if n is None or m is None or "format binary_little_endian 1.0" not in header:
        raise ValueError(f"{ply_path}: unexpected PLY layout; expected indoornav's binary mesh.ply")
    body = memoryview(data)[end + len(b"end_header\n") :]
    vdt = np.dtype([("p", "<f4", 3), ("c", "u1", 3)])
    fdt = np.dtype([("k", "u1"), ("i", "<i4", 3)])
    need = n * vdt.itemsize + m * fdt.itemsize
    if len(body) != need:
        raise ValueError(f"{ply_path}: truncated PLY ({len(body)} bytes of body, expected {need})")
    v = np.frombuffer(body[: n * vdt.itemsize], dtype=vdt)
    fcs = np.frombuffer(body[n * vdt.itemsize :], dtype=fdt)
    labels = pq.read_table(labels_path)
    if labels.num_rows != m:
        raise ValueError(f"{labels_path}: {labels.num_rows} face labels for {m} faces in {ply_path}")
    return LabelledMesh(
        vertices=v["p"].copy(),
        triangles=fcs["i"].copy(),
        vertex_colors=v["c"].copy(),
        face_cls=labels.column("cls").to_numpy(),
        face_instance=labels.column("instance").to_numpy(),
        face_room=labels.column("room").to_numpy(),
    )
