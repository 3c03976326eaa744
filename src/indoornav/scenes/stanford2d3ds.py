"""2D-3D-S semantic meshes (``area_N/3d/semantic.obj`` + ``semantic.mtl``) in and out.

Reading is vectorised: the file is read as bytes and cut into chunks of whole lines; within a
chunk, numpy finds the line starts, classifies the lines by their first two bytes (``v ``,
``f ``, ``usemtl``; anything else is skipped), gathers the bytes of all ``v`` lines and all
``f`` lines and parses the numbers in bulk (pyarrow's CSV reader for uniform vertex lines,
``numpy.fromstring`` otherwise). No Python code runs per line, only per material switch.

Supported OBJ: ``v x y z [w]`` and ``v x y z r g b`` (colours as floats in 0..1); faces
``f a b c``, ``f a/ta ...``, ``f a//na ...``, ``f a/ta/na ...``; polygons with more than
three vertices (fan-triangulated: (v0, vi, vi+1)); negative (relative) indices; ``usemtl``
switching the current material. Lines starting with whitespace, ``vt``/``vn``/``g``/``o``/``s``/
comments are ignored.

Labels: each face keeps its material, named ``class_instance_roomType_roomNum_areaNum``
(``chair_3_office_12_1``; the class has no underscore). An unknown class becomes clutter with
a warning naming the file and the ``usemtl`` line; a name that does not parse becomes clutter
in room 0, with a warning. Room ids come from ``room_map`` (name -> id, e.g. the area's
``rooms.csv``) or else from :func:`indoornav.classes.room_ids` of the rooms seen. Instance
ids are 1..n, one per (class, instance, room), in (room id, class id, instance) order.

Frames: the OBJ is y-up; the world is z-up: ``(x, y, z)_world = (x, -z, y)_obj``. ``area_5b``
has its own frame, applied after that: ``x' = y - 4.09703582``, ``y' = -x + 6.22617759``
(chosen when ``area_name`` or a folder of the path is ``area_5b``, any case).

Floor plans from a mesh: :func:`sample_mesh_points` samples the surface (area-weighted, labels
carried) into the usual point table so :func:`indoornav.floorplan.build_floorplan` runs on it;
:func:`floorplan_agreement` compares two plans of one area on a common world grid.
"""

from __future__ import annotations

import logging
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..classes import CLASS_COLORS, CLASS_ID, CLASSES, ROOM_TYPES, class_id, room_ids, split_room_name
from ..mesh import LabelledMesh, save_mesh

log = logging.getLogger(__name__)

AREA_5B_OFFSET = (4.09703582, 6.22617759)
CHUNK_BYTES = 32 << 20
MAX_SLICE_RUNS = 100_000  # above this many runs of selected lines, gather with a numpy mask
POINT_SCHEMA_FIELDS = (
    ("x", "float32"),
    ("y", "float32"),
    ("z", "float32"),
    ("r", "uint8"),
    ("g", "uint8"),
    ("b", "uint8"),
    ("cls", "uint8"),
    ("instance", "int32"),
    ("room", "int32"),
)


class ObjError(ValueError):
    """An OBJ file that cannot be read; the message names the file, the line and the fix."""


class SceneWarning(UserWarning):
    """A recoverable defect in a scene source (the message names the file and line)."""


def _warn(warn: Callable[[str], None] | None, msg: str) -> None:
    log.warning(msg)
    if warn is not None:
        warn(msg)
    else:
        warnings.warn(msg, SceneWarning, stacklevel=3)


# ----------------------------------------------------------------------------------------
# Raw OBJ parsing
# ----------------------------------------------------------------------------------------


@dataclass
class ObjData:
    """Geometry of an OBJ file in its own frame (no axis change)."""

    vertices: np.ndarray  # (N, 3) float64
    colors: np.ndarray | None  # (N, 3) float64 in 0..1, NaN rows where a vertex had none
    triangles: np.ndarray  # (M, 3) int64, 0-based
    tri_material: np.ndarray  # (M,) int32 index into materials, -1 = none
    tri_line: np.ndarray  # (M,) int64 1-based line number of the face
    materials: list[str] = field(default_factory=list)
    material_line: list[int] = field(default_factory=list)  # first usemtl line of each


def _line_bounds(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nl = np.flatnonzero(b == 10)
    starts = np.empty_like(nl)
    if len(nl):
        starts[0] = 0
        starts[1:] = nl[:-1] + 1
    return starts, nl


def _select_lines(data: bytes, off: int, b: np.ndarray, starts: np.ndarray, ends: np.ndarray, sel: np.ndarray):
    """The bytes of the selected lines of a chunk (each with its newline), concatenated.

    Runs of consecutive lines are copied as slices (a handful of memcpys for the usual OBJ
    layout); many short runs fall back to one boolean-mask gather in numpy.
    """
    if len(sel) == 0:
        return b""
    brk = np.flatnonzero(np.diff(sel) != 1)
    r0 = np.r_[0, brk + 1]
    r1 = np.r_[brk, len(sel) - 1]
    if len(r0) <= MAX_SLICE_RUNS:
        s0 = (starts[sel[r0]] + off).tolist()
        e1 = (ends[sel[r1]] + 1 + off).tolist()
        mv = memoryview(data)
        if len(s0) == 1:
            return mv[s0[0] : e1[0]]
        return b"".join(mv[x:y] for x, y in zip(s0, e1))
    marks = np.zeros(len(b) + 1, np.int8)
    marks[starts[sel]] += 1
    marks[ends[sel] + 1] -= 1
    return b[np.cumsum(marks[:-1], dtype=np.int8).astype(bool)].tobytes()


def _tokens_per_line(c: np.ndarray) -> np.ndarray:
    """Whitespace-separated token count of each newline-terminated line of ``c``."""
    sep = c <= 32
    st = ~sep
    st[1:] &= sep[:-1]
    cum = np.searchsorted(np.flatnonzero(st), np.flatnonzero(c == 10))
    return np.diff(np.r_[0, cum])


def _arrow_columns(buf, ncols: int, keep: list[int], dtype) -> np.ndarray | None:
    """Parse lines of exactly ``ncols`` space-separated fields with pyarrow; columns ``keep``.

    Returns None when the lines do not all have that layout (the caller falls back).
    """
    import pyarrow as pa
    import pyarrow.csv as pcsv

    names = [f"c{i}" for i in range(ncols)]
    try:
        t = pcsv.read_csv(
            pa.BufferReader(pa.py_buffer(buf)),
            read_options=pcsv.ReadOptions(column_names=names, block_size=16 << 20),
            parse_options=pcsv.ParseOptions(delimiter=" ", quote_char=False, double_quote=False, escape_char=False),
            convert_options=pcsv.ConvertOptions(
                include_columns=[names[i] for i in keep], column_types={names[i]: dtype for i in keep}
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError):
        return None
    cols = [t.column(i) for i in range(len(keep))]
    if any(c.null_count for c in cols):
        return None
    return np.stack([c.to_numpy() for c in cols], axis=1)


def _bad_line(path, kind: str, content: bytes, line_numbers: np.ndarray, parse) -> ObjError:
    for raw, ln in zip(bytes(content).split(b"\n"), line_numbers):
        try:
            parse(raw)
        except ValueError:
            text = raw.decode("utf-8", "replace").rstrip()
            return ObjError(
                f"{path}:{int(ln)}: cannot parse {kind} line {text!r}; expected "
                + (
                    "'v x y z [r g b]' with numbers"
                    if kind == "vertex"
                    else "'f a b c ...' with integer vertex indices"
                )
                + " (fix or delete the line)"
            )
    return ObjError(f"{path}: could not parse the {kind} lines (no single bad line found)")


def _parse_vertex_floats(v: bytes) -> list[float]:
    vals = [float(x) for x in v.split()[1:]]
    if len(vals) < 3:
        raise ValueError("fewer than 3 numbers")
    return vals


def _parse_face_ints(f: bytes) -> list[int]:
    return [int(x.split(b"/")[0]) for x in f.split()[1:]]


def _blank_after_slash(c: np.ndarray) -> np.ndarray:
    """Replace the ``/ta/na`` tail of every face token by spaces, keeping the vertex index."""
    sl = np.flatnonzero(c == 47)
    if len(sl) == 0:
        return c
    seps = np.flatnonzero(c <= 32)
    nxt = seps[np.searchsorted(seps, sl)]  # content ends with a newline, so one exists
    first = np.r_[True, nxt[1:] != nxt[:-1]]
    marks = np.zeros(len(c) + 1, np.int8)
    marks[sl[first]] += 1
    marks[nxt[first]] -= 1
    out = c.copy()
    out[np.cumsum(marks[:-1], dtype=np.int8).astype(bool)] = 32
    return out


def _vertices(path, buf, lnums: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """(n, 3) positions and (n, 3) colours (NaN where a line has none, None if no line has)."""
    n = len(lnums)
    head = bytes(buf[: min(len(buf), 400)]).split(b"\n", 1)[0].split()
    k = len(head) - 1
    if k in (3, 4, 6, 7):
        arr = _arrow_columns(buf, k + 1, list(range(1, k + 1)), _pa_float64())
        if arr is not None and len(arr) == n:
            xyz = arr[:, :3]
            return xyz, (arr[:, 3:6] if k >= 6 else None)
    content = np.frombuffer(bytes(buf).replace(b"v", b" "), np.uint8)
    counts = _tokens_per_line(content)
    short = np.flatnonzero(counts < 3)
    if len(short):
        text = bytes(buf).split(b"\n")[short[0]].decode("utf-8", "replace")
        raise ObjError(
            f"{path}:{int(lnums[short[0]])}: vertex line {text!r} has fewer than 3 coordinates; expected 'v x y z [r g b]'"
        )
    try:
        vals = np.fromstring(content.tobytes(), dtype=np.float64, sep=" ")
    except ValueError:
        vals = None
    if vals is None or len(vals) != int(counts.sum()):
        raise _bad_line(path, "vertex", buf, lnums, _parse_vertex_floats)
    offs = np.cumsum(counts) - counts
    xyz = np.stack([vals[offs], vals[offs + 1], vals[offs + 2]], axis=1)
    hc = counts >= 6
    if not hc.any():
        return xyz, None
    col = np.full((n, 3), np.nan)
    o = offs[hc]
    col[hc] = np.stack([vals[o + 3], vals[o + 4], vals[o + 5]], axis=1)
    return xyz, col


def _pa_float64():
    import pyarrow as pa

    return pa.float64()


def _faces(path, buf, lnums: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat vertex indices (as written) and the number of vertices of each face line."""
    import pyarrow as pa

    n = len(lnums)
    head = bytes(buf[: min(len(buf), 400)]).split(b"\n", 1)[0].split()
    p = len(head) - 1
    q = head[1].count(b"/") if p >= 1 else 0
    if p >= 3:
        raw = bytes(buf)
        if q == 0 or raw.count(b"/") == n * p * q:
            if q:
                raw = raw.replace(b"/", b" ")
            arr = _arrow_columns(raw, 1 + p * (q + 1), [1 + j * (q + 1) for j in range(p)], pa.int64())
            if arr is not None and len(arr) == n:
                return arr.ravel(), np.full(n, p, np.int64)
    raw = bytes(buf).replace(b"f", b" ")
    content = np.frombuffer(raw, np.uint8)
    if b"/" in raw:
        content = _blank_after_slash(content)
    counts = _tokens_per_line(content)
    try:
        idx = np.fromstring(content.tobytes(), dtype=np.int64, sep=" ")
    except ValueError:
        idx = None
    if idx is None or len(idx) != int(counts.sum()):
        raise _bad_line(path, "face", buf, lnums, _parse_face_ints)
    return idx, counts


def parse_obj(path: str | os.PathLike, chunk_bytes: int = CHUNK_BYTES) -> ObjData:
    """Read the vertices, faces (triangulated) and face materials of a Wavefront OBJ."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: OBJ file missing")
    with open(path, "rb") as f:
        data = f.read()
    if not data.endswith(b"\n"):
        data += b"\n"
    if b"\t" in data or b"\r" in data:
        data = data.replace(b"\t", b" ").replace(b"\r", b" ")

    V: list[np.ndarray] = []
    C: list[np.ndarray | None] = []
    T: list[np.ndarray] = []
    TM: list[np.ndarray] = []
    TL: list[np.ndarray] = []
    materials: list[str] = []
    mat_index: dict[str, int] = {}
    mat_line: list[int] = []
    current = -1
    nverts = 0
    line0 = 0  # lines before this chunk
    pos = 0
    skipped_indented = 0
    while pos < len(data):
        end = min(pos + chunk_bytes, len(data))
        if end < len(data):
            end = data.rfind(b"\n", pos, end) + 1
            if end <= pos:  # a single line longer than the chunk
                end = data.find(b"\n", pos) + 1
        off = pos
        b = np.frombuffer(data, np.uint8, count=end - pos, offset=pos)
        pos = end
        starts, ends = _line_bounds(b)
        nlines = len(starts)
        c0 = b[starts]
        c1 = b[np.minimum(starts + 1, len(b) - 1)]
        is_v = (c0 == 118) & (c1 == 32)
        is_f = (c0 == 102) & (c1 == 32)
        skipped_indented += int(np.count_nonzero((c0 == 32) & (ends > starts + 1)))
        # usemtl lines: one per material switch; handled in Python.
        u_lines, u_mat = [], []
        for i in np.flatnonzero(c0 == 117).tolist():
            parts = bytes(b[starts[i] : ends[i]]).split(None, 1)
            if not parts or parts[0] != b"usemtl":
                continue
            name = parts[1].strip().decode("utf-8", "replace") if len(parts) > 1 else ""
            if name not in mat_index:
                mat_index[name] = len(materials)
                materials.append(name)
                mat_line.append(line0 + i + 1)
            u_lines.append(i)
            u_mat.append(mat_index[name])

        vi = np.flatnonzero(is_v)
        if len(vi):
            xyz, col = _vertices(path, _select_lines(data, off, b, starts, ends, vi), line0 + vi + 1)
            bad_v = ~np.isfinite(xyz).all(axis=1)
            if bad_v.any():
                j = int(np.flatnonzero(bad_v)[0])
                raise ObjError(
                    f"{path}:{int(line0 + vi[j] + 1)}: vertex {nverts + j + 1} is {xyz[j].tolist()}; expected finite "
                    f"coordinates ({int(bad_v.sum())} such vertices in this part of the file). Remove or repair them "
                    "(and the faces that use them) before importing"
                )
            V.append(xyz)
            C.append(col)

        fi = np.flatnonzero(is_f)
        if len(fi):
            lnums = line0 + fi + 1
            idx, counts = _faces(path, _select_lines(data, off, b, starts, ends, fi), lnums)
            short = np.flatnonzero(counts < 3)
            if len(short):
                raise ObjError(
                    f"{path}:{int(lnums[short[0]])}: face with {int(counts[short[0]])} vertices; "
                    "expected at least 3 ('f a b c ...')"
                )
            v_before = np.cumsum(is_v) - is_v  # v lines before each line, within the chunk
            rep = np.repeat(nverts + v_before[fi], counts)  # vertices defined before each index
            bad = (idx == 0) | (idx > rep) | (-idx > rep)
            if bad.any():
                k0 = int(np.flatnonzero(bad)[0])
                k = int(np.searchsorted(np.cumsum(counts), k0, side="right"))
                if idx[k0] == 0:
                    raise ObjError(f"{path}:{int(lnums[k])}: vertex index 0; OBJ indices start at 1 (or are negative)")
                raise ObjError(
                    f"{path}:{int(lnums[k])}: face refers to a vertex that is not defined before it "
                    f"(index {int(idx[k0])}, {int(rep[k0])} vertices so far)"
                )
            abs_idx = np.where(idx > 0, idx - 1, rep + idx)
            ntri = counts - 2
            if np.all(counts == 3):
                tri = abs_idx.reshape(-1, 3)
                face_of = np.arange(len(fi))
            else:
                first = np.cumsum(counts) - counts
                face_of = np.repeat(np.arange(len(fi)), ntri)
                j = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
                base = first[face_of]
                tri = np.stack([abs_idx[base], abs_idx[base + j], abs_idx[base + j + 1]], axis=1)
            # Material of each face line: the last usemtl before it (state carried over chunks).
            if u_lines:
                k = np.searchsorted(np.asarray(u_lines), fi, side="right")
                fmat = np.asarray([current] + u_mat, dtype=np.int32)[k]
            else:
                fmat = np.full(len(fi), current, np.int32)
            T.append(tri)
            TM.append(fmat[face_of])
            TL.append(lnums[face_of])
        if u_mat:
            current = u_mat[-1]
        nverts += len(vi)
        line0 += nlines

    if skipped_indented:
        log.warning("%s: %d lines start with whitespace and were ignored", path, skipped_indented)
    verts = np.concatenate(V) if V else np.zeros((0, 3))
    cols = None
    if any(c is not None for c in C):
        cols = np.concatenate([c if c is not None else np.full((len(v), 3), np.nan) for v, c in zip(V, C)])
    return ObjData(
        vertices=verts,
        colors=cols,
        triangles=np.concatenate(T) if T else np.zeros((0, 3), np.int64),
        tri_material=np.concatenate(TM) if TM else np.zeros(0, np.int32),
        tri_line=np.concatenate(TL) if TL else np.zeros(0, np.int64),
        materials=materials,
        material_line=mat_line,
    )


# ----------------------------------------------------------------------------------------
# 2D-3D-S semantics
# ----------------------------------------------------------------------------------------

_MAT_RE = re.compile(r"^([^_]+)_(\d+)_([A-Za-z]+)_(\d+)_([0-9A-Za-z]+)$")


def parse_material_name(name: str) -> tuple[str, int, str, int, str] | None:
    """``'chair_3_office_12_1'`` -> ``('chair', 3, 'office', 12, '1')``; None when it does not parse."""
    m = _MAT_RE.match(name)
    if not m:
        return None
    return m.group(1), int(m.group(2)), m.group(3), int(m.group(4)), m.group(5)


def is_area_5b(area_name: str | None, path: str | os.PathLike | None = None) -> bool:
    if area_name is not None:
        return area_name.lower() in ("area_5b", "5b")
    if path is not None:
        return any(p.lower() == "area_5b" for p in Path(path).parts)
    return False


def obj_to_world(v: np.ndarray, area_5b: bool = False) -> np.ndarray:
    """y-up OBJ coordinates -> z-up world: (x, y, z)_world = (x, -z, y)_obj (then area_5b's frame)."""
    v = np.asarray(v, dtype=np.float64)
    w = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1) + 0.0
    if area_5b:
        x, y = w[:, 0].copy(), w[:, 1].copy()
        w[:, 0] = y - AREA_5B_OFFSET[0]
        w[:, 1] = -x + AREA_5B_OFFSET[1]
    return w


def world_to_obj(w: np.ndarray, area_5b: bool = False) -> np.ndarray:
    """Inverse of :func:`obj_to_world`."""
    w = np.asarray(w, dtype=np.float64).copy()
    if area_5b:
        xp, yp = w[:, 0].copy(), w[:, 1].copy()
        w[:, 1] = xp + AREA_5B_OFFSET[0]
        w[:, 0] = AREA_5B_OFFSET[1] - yp
    return np.stack([w[:, 0], w[:, 2], -w[:, 1]], axis=1)


def read_room_map(rooms_csv: str | os.PathLike) -> dict[str, int]:
    """name -> id from a ``rooms.csv`` (columns id, name, type)."""
    import pandas as pd

    df = pd.read_csv(rooms_csv)
    for col in ("id", "name"):
        if col not in df.columns:
            raise ValueError(f"{rooms_csv}: column {col!r} missing; expected columns id, name, type")
    return {str(r.name): int(r.id) for r in df.itertuples()}


def read_semantic_obj(
    obj_path: str | os.PathLike,
    area_name: str | None = None,
    room_map: Mapping[str, int] | None = None,
    warn: Callable[[str], None] | None = None,
    origin=None,
):
    """A 2D-3D-S ``semantic.obj`` as a :class:`LabelledMesh` in the world frame, and its rooms.

    ``origin``: the area origin subtracted (in float64, before the float32 mesh) from every
    vertex: a 3-sequence, ``"auto"`` (:func:`indoornav.scenes.frame.origin_of` the vertices;
    then ``mesh.origin`` holds it) or None (no shift).

    Returns ``(mesh, rooms)`` where ``rooms`` is a DataFrame (id, name, type) of the rooms
    the mesh names (with ``room_map``: the map's rooms that occur, plus none invented).
    """
    import pandas as pd

    obj_path = Path(obj_path)
    raw = parse_obj(obj_path)
    n_mat = len(raw.materials)
    m_cls = np.full(n_mat + 1, CLASS_ID["clutter"], np.uint8)  # last slot: no material
    m_room_name: list[str | None] = [None] * (n_mat + 1)
    m_key: list[tuple] = [("", -1, "")] * (n_mat + 1)
    for k, name in enumerate(raw.materials):
        where = f"{obj_path}:{raw.material_line[k]}"
        p = parse_material_name(name)
        if p is None:
            _warn(
                warn,
                f"{where}: material {name!r} is not 'class_instance_roomType_roomNum_areaNum'; its faces become clutter in room 0",
            )
            m_key[k] = ("clutter", -1, name)
            continue
        cname, inst, rtype, rnum, _area = p
        cid = class_id(cname)
        if cid is None:
            _warn(
                warn,
                f"{where}: material {name!r} has unknown class {cname!r} (known: {', '.join(CLASSES)}); read as clutter",
            )
            cid = CLASS_ID["clutter"]
        m_cls[k] = cid
        if rtype not in ROOM_TYPES:
            _warn(warn, f"{where}: material {name!r} has unknown room type {rtype!r}; its faces get room 0")
            m_key[k] = (CLASSES[cid], inst, f"?{name}")
            continue
        room = f"{rtype}_{rnum}"
        m_room_name[k] = room
        m_key[k] = (CLASSES[cid], inst, room)
    no_mat = raw.tri_material < 0
    if no_mat.any():
        _warn(
            warn,
            f"{obj_path}:{int(raw.tri_line[no_mat][0])}: {int(no_mat.sum())} faces come before any 'usemtl'; read as clutter in room 0",
        )
    m_key[n_mat] = ("clutter", -1, "")

    seen = sorted({r for r, used in zip(m_room_name, _used(raw, n_mat)) if r is not None and used})
    if room_map is not None:
        ids = {str(k): int(v) for k, v in room_map.items()}
        missing = [r for r in seen if r not in ids]
        if missing:
            _warn(
                warn,
                f"{obj_path}: rooms {', '.join(missing)} are not in the room map (rooms.csv); their faces get room 0",
            )
    else:
        ids = room_ids(seen)
    m_room = np.asarray([ids.get(r, 0) if r is not None else 0 for r in m_room_name], np.int32)

    # Instance ids 1..n per (class, instance, room) in (room id, class id, instance) order.
    used = _used(raw, n_mat)
    keys = {}
    for k in range(n_mat + 1):
        if used[k]:
            keys.setdefault(m_key[k], (int(m_room[k]), int(m_cls[k]), m_key[k][1], m_key[k][2]))
    order = sorted(keys, key=lambda kk: keys[kk])
    inst_id = {kk: i + 1 for i, kk in enumerate(order)}
    m_inst = np.asarray([inst_id.get(m_key[k], 0) for k in range(n_mat + 1)], np.int32)

    tm = np.where(no_mat, n_mat, raw.tri_material)
    f_cls, f_room, f_inst = m_cls[tm], m_room[tm], m_inst[tm]
    verts = obj_to_world(raw.vertices, is_area_5b(area_name, obj_path))
    if isinstance(origin, str) and origin == "auto":
        from .frame import origin_of

        origin = origin_of(verts)
    if origin is not None:
        from .frame import check_local

        verts = np.asarray(verts, np.float64) - np.asarray(origin, np.float64)[None, :]
        check_local(verts, origin, str(obj_path))
    colors = _vertex_colors(raw, f_cls)
    mesh = LabelledMesh(
        vertices=verts.astype(np.float32),
        triangles=raw.triangles.astype(np.int32),
        vertex_colors=colors,
        face_cls=f_cls,
        face_instance=f_inst,
        face_room=f_room,
    )
    mesh.origin = tuple(float(v) for v in origin) if origin is not None else None  # type: ignore[attr-defined]
    present = sorted({int(r) for r in np.unique(f_room) if r > 0})
    inv = {v: k for k, v in ids.items()}
    rows = [(rid, inv[rid], split_room_name(inv[rid])[0]) for rid in present if rid in inv]
    rooms = pd.DataFrame(rows, columns=["id", "name", "type"])
    return mesh, rooms


def _used(raw: ObjData, n_mat: int) -> np.ndarray:
    tm = np.where(raw.tri_material < 0, n_mat, raw.tri_material)
    return np.bincount(tm, minlength=n_mat + 1) > 0


def _vertex_colors(raw: ObjData, f_cls: np.ndarray) -> np.ndarray:
    n = len(raw.vertices)
    out = np.zeros((n, 3), np.uint8)
    missing = np.ones(n, bool)
    if raw.colors is not None:
        have = ~np.isnan(raw.colors).any(axis=1)
        c = raw.colors[have]
        scale = 255.0 if (c.size == 0 or c.max() <= 1.0) else 1.0
        out[have] = np.clip(np.rint(c * scale), 0, 255).astype(np.uint8)
        missing = ~have
    if missing.any() and len(raw.triangles):
        pal = np.asarray(CLASS_COLORS, np.uint8)
        vc = np.zeros((n, 3), np.uint8)
        vc[raw.triangles.ravel()] = pal[np.repeat(f_cls, 3)]
        out[missing] = vc[missing]
    return out


# ----------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------


def _uint_digits(v: np.ndarray, width: int) -> np.ndarray:
    """(n, width) ASCII digits of non-negative ints, leading zeros as NUL bytes (one digit kept)."""
    out = np.zeros((len(v), width), np.uint8)
    x = v.copy()
    for i in range(width - 1, -1, -1):
        out[:, i] = (x % 10) + 48
        x //= 10
    for i in range(width - 1):
        out[v < 10 ** (width - 1 - i), i] = 0
    return out


def _fixed6(vals: np.ndarray) -> np.ndarray:
    """Numbers as ``-12.345678`` (six decimals, rounded half to even), NUL-padded ASCII rows."""
    m = np.rint(np.abs(vals) * 1e6).astype(np.int64)
    ip, fp = m // 1_000_000, m % 1_000_000
    width = len(str(int(ip.max()))) if len(ip) else 1
    sign = np.where((vals < 0) & (m > 0), 45, 0).astype(np.uint8)[:, None]
    frac = np.stack([(fp // 10**k) % 10 for k in range(5, -1, -1)], axis=1).astype(np.uint8) + 48
    return np.concatenate([sign, _uint_digits(ip, width), np.full((len(m), 1), 46, np.uint8), frac], axis=1)


def _lines(prefix: bytes, fields: list[np.ndarray]) -> tuple[bytes, np.ndarray]:
    """``prefix f0 f1 ...\n`` per row from NUL-padded field matrices; also each line's length."""
    n = len(fields[0])
    parts = [np.tile(np.frombuffer(prefix, np.uint8), (n, 1))]
    for k, f in enumerate(fields):
        if k:
            parts.append(np.full((n, 1), 32, np.uint8))
        parts.append(f)
    parts.append(np.full((n, 1), 10, np.uint8))
    mat = np.concatenate(parts, axis=1)
    keep = mat != 0
    return mat[keep].tobytes(), keep.sum(axis=1)


def format_vertex_lines(v: np.ndarray, rgb01: np.ndarray | None = None) -> bytes:
    """``v x y z [r g b]`` lines with six decimals, vectorised (same text as ``%.6f``)."""
    cols = [v[:, 0], v[:, 1], v[:, 2]] + ([rgb01[:, 0], rgb01[:, 1], rgb01[:, 2]] if rgb01 is not None else [])
    return _lines(b"v ", [_fixed6(np.asarray(c, np.float64)) for c in cols])[0]


def format_face_lines(tri1: np.ndarray) -> tuple[bytes, np.ndarray]:
    """``f a b c`` lines (1-based indices given), vectorised; and each line's length."""
    width = len(str(int(tri1.max()))) if len(tri1) else 1
    return _lines(b"f ", [_uint_digits(tri1[:, k].astype(np.int64), width) for k in range(3)])


def write_semantic_obj(
    mesh: LabelledMesh,
    material_names: Sequence[str] | Mapping[int, str],
    obj_path: str | os.PathLike,
    area_5b: bool = False,
) -> tuple[Path, Path]:
    """Write ``mesh`` (world frame) as a y-up 2D-3D-S OBJ with ``usemtl`` groups and a ``.mtl`` beside it.

    ``material_names`` is one name per face, or a mapping from ``mesh.face_instance`` to a
    name. Faces keep their order (a ``usemtl`` line wherever the material changes), vertices
    are written as ``v x y z r g b`` with 6 decimals and colours as floats in 0..1.
    """
    from ..artifacts import atomic_path

    obj_path = Path(obj_path)
    m = mesh.n_faces
    if isinstance(material_names, Mapping):
        try:
            names = [material_names[int(i)] for i in mesh.face_instance]
        except KeyError as e:
            raise KeyError(f"material_names has no name for instance {e.args[0]}") from None
    else:
        names = list(material_names)
    if len(names) != m:
        raise ValueError(f"material_names has {len(names)} names for {m} faces; give one per face")
    uniq, inv = np.unique(np.asarray(names, dtype=object).astype(str), return_inverse=True)
    inv = inv.ravel()
    mtl_path = obj_path.with_suffix(".mtl")
    v = world_to_obj(mesh.vertices.astype(np.float64), area_5b)
    vc = np.concatenate([v, mesh.vertex_colors.astype(np.float64) / 255.0], axis=1)
    set_change = set(np.flatnonzero(np.r_[True, inv[1:] != inv[:-1]]).tolist()) if m else set()
    with atomic_path(obj_path) as tmp:
        with open(tmp, "wb") as f:
            f.write(f"# indoornav 2D-3D-S semantic mesh (y-up)\nmtllib {mtl_path.name}\n".encode())
            for i in range(0, len(vc), 500_000):
                blk = vc[i : i + 500_000]
                f.write(format_vertex_lines(blk[:, :3], blk[:, 3:]))
            tri = mesh.triangles.astype(np.int64) + 1
            change = np.flatnonzero(np.r_[True, inv[1:] != inv[:-1]]) if m else np.zeros(0, np.int64)
            bounds = np.r_[change, m]
            for i in range(0, m, 1_000_000):
                text, lens = format_face_lines(tri[i : i + 1_000_000])
                off = np.r_[0, np.cumsum(lens)]
                mv = memoryview(text)
                # usemtl lines where the material changes inside this block of faces.
                cuts = bounds[(bounds >= i) & (bounds < min(i + 1_000_000, m))]
                edges = np.unique(np.r_[i, cuts, min(i + 1_000_000, m)])
                for a, bnd in zip(edges[:-1], edges[1:]):
                    if a in set_change:
                        f.write(f"usemtl {uniq[inv[a]]}\n".encode())
                    f.write(mv[off[a - i] : off[bnd - i]])
    pal = np.asarray(CLASS_COLORS, np.float64) / 255.0
    first = np.zeros(len(uniq), np.int64)
    if m:
        first[inv[::-1]] = np.arange(m)[::-1]
    lines = []
    for k, name in enumerate(uniq):
        c = pal[int(mesh.face_cls[first[k]])] if m else pal[CLASS_ID["clutter"]]
        lines.append(f"newmtl {name}\nKd {c[0]:.6f} {c[1]:.6f} {c[2]:.6f}\n")
    from ..artifacts import write_text_atomic

    write_text_atomic(mtl_path, "".join(lines))
    return obj_path, mtl_path


def convert_area_mesh(
    obj_path: str | os.PathLike,
    out_ply: str | os.PathLike,
    out_labels: str | os.PathLike,
    rooms_csv: str | os.PathLike | None = None,
    area_name: str | None = None,
    out_rooms_csv: str | os.PathLike | None = None,
) -> dict:
    """Parse a ``semantic.obj`` once and cache it as ``mesh.ply`` + ``mesh_labels.parquet``.

    Room ids come from ``rooms_csv`` when given (so they agree with the points), else from the
    mesh's own room names; ``out_rooms_csv`` (optional) receives the rooms table.
    """
    from ..artifacts import write_text_atomic

    room_map = read_room_map(rooms_csv) if rooms_csv is not None and Path(rooms_csv).is_file() else None
    mesh, rooms = read_semantic_obj(obj_path, area_name=area_name, room_map=room_map)
    save_mesh(mesh, out_ply, out_labels)
    if out_rooms_csv is not None:
        write_text_atomic(out_rooms_csv, rooms.to_csv(index=False))
    return {
        "obj": str(obj_path),
        "n_vertices": int(len(mesh.vertices)),
        "n_faces": int(mesh.n_faces),
        "n_rooms": int(len(rooms)),
        "n_instances": int(mesh.face_instance.max()) if mesh.n_faces else 0,
    }


# ----------------------------------------------------------------------------------------
# Floor plans from meshes
# ----------------------------------------------------------------------------------------


def face_areas(mesh: LabelledMesh) -> np.ndarray:
    v = mesh.vertices.astype(np.float64)
    t = mesh.triangles
    return 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)


BYTES_PER_SAMPLED_POINT = 64  # face index, xyz/rgb/labels columns, the concatenated copy, batch temporaries


def available_memory() -> int:
    """Bytes of memory available now (MemAvailable), else the physical memory."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def check_sampling_memory(surface_m2: float, density_per_m2: float, where: str = "density",
                          max_bytes: int | None = None) -> int:
    """Raise a :class:`MemoryError` naming ``where`` before sampling that would not fit in memory
    (80% of what is available); returns the estimated bytes."""
    n = surface_m2 * density_per_m2
    need = int(n * BYTES_PER_SAMPLED_POINT)
    limit = int(0.8 * available_memory()) if max_bytes is None else int(max_bytes)
    if need > limit:
        fits = max(1.0, limit / BYTES_PER_SAMPLED_POINT / max(surface_m2, 1e-9))
        raise MemoryError(
            f"{where} = {density_per_m2:g} points per m^2 over {surface_m2:,.0f} m^2 of mesh surface is "
            f"{n:,.0f} points, about {need / 2**30:.1f} GiB to sample, above the {limit / 2**30:.1f} GiB available; "
            f"set {where} to {10 ** np.floor(np.log10(fits)) * np.floor(fits / 10 ** np.floor(np.log10(fits))):g} "
            "or less (or crop the mesh to the building)"
        )
    return need


def sample_mesh_points(
    mesh: LabelledMesh,
    density_per_m2: float,
    seed: int,
    exclude_classes: Sequence[str] = (),
    batch: int = 1_000_000,
    where: str = "density",
    max_bytes: int | None = None,
):
    """Points on the surface, ``density_per_m2`` per square metre on average, as a point table.

    The memory the points need is estimated first (:func:`check_sampling_memory`): a mesh whose
    sampling would not fit stops before anything is allocated, naming ``where`` (the config key
    of the density) and a density that fits.

    Face counts are stratified (``floor(area * density + u)``, u uniform per face) so large
    faces get their share exactly; positions are uniform within each face. Labels (cls,
    instance, room) come from the face, colours are interpolated from the vertices. Returns a
    pyarrow Table with the points.parquet columns; the same seed gives the same points.
    Faces of ``exclude_classes`` (e.g. ``("ceiling",)``, which a floor plan ignores) get none.
    """
    import pyarrow as pa

    if not (np.isfinite(density_per_m2) and density_per_m2 > 0):
        raise ValueError(f"density_per_m2 = {density_per_m2!r}: must be a positive number of points per square metre")
    rng = np.random.default_rng(seed)
    area = face_areas(mesh)
    check_sampling_memory(float(area.sum()), density_per_m2, where=where, max_bytes=max_bytes)
    counts = np.floor(area * density_per_m2 + rng.random(len(area))).astype(np.int64)
    if exclude_classes:
        unknown = [c for c in exclude_classes if c not in CLASS_ID]
        if unknown:
            raise ValueError(f"exclude_classes: unknown classes {unknown}; known: {', '.join(CLASSES)}")
        counts[np.isin(mesh.face_cls, [CLASS_ID[c] for c in exclude_classes])] = 0
    total = int(counts.sum())
    v = mesh.vertices.astype(np.float64)
    col = mesh.vertex_colors.astype(np.float64)
    faces = np.repeat(np.arange(len(area)), counts)
    out = {k: [] for k, _ in POINT_SCHEMA_FIELDS}
    for i in range(0, total, batch):
        f = faces[i : i + batch]
        u = rng.random((len(f), 2))
        flip = u.sum(axis=1) > 1
        u[flip] = 1 - u[flip]
        w = np.stack([1 - u[:, 0] - u[:, 1], u[:, 0], u[:, 1]], axis=1)
        t = mesh.triangles[f]
        p = w[:, 0:1] * v[t[:, 0]] + w[:, 1:2] * v[t[:, 1]] + w[:, 2:3] * v[t[:, 2]]
        c = w[:, 0:1] * col[t[:, 0]] + w[:, 1:2] * col[t[:, 1]] + w[:, 2:3] * col[t[:, 2]]
        c = np.clip(np.rint(c), 0, 255).astype(np.uint8)
        for k, a in (("x", p[:, 0]), ("y", p[:, 1]), ("z", p[:, 2])):
            out[k].append(a.astype(np.float32))
        for k, j in (("r", 0), ("g", 1), ("b", 2)):
            out[k].append(c[:, j])
        out["cls"].append(mesh.face_cls[f])
        out["instance"].append(mesh.face_instance[f])
        out["room"].append(np.maximum(mesh.face_room[f], 0))
    cols = {}
    for k, dt in POINT_SCHEMA_FIELDS:
        a = np.concatenate(out[k]) if out[k] else np.zeros(0, dt)
        cols[k] = pa.array(a.astype(dt, copy=False))
    return pa.table(cols)


def write_points(
    table, path: str | os.PathLike, seed: int | None = None, extra: dict | None = None, row_group: int = 1_000_000
) -> None:
    """Write a point table as points.parquet (row groups of ``row_group`` rows, provenance in metadata)."""
    import pyarrow.parquet as pq

    from ..artifacts import atomic_path, versions

    meta = {"versions": versions(), "seed": seed, **(extra or {})}
    import json

    t = table.replace_schema_metadata({b"indoornav": json.dumps(meta, sort_keys=True).encode()})
    with atomic_path(path) as tmp:
        pq.write_table(t, tmp, compression="zstd", write_statistics=False, row_group_size=row_group)


def mesh_to_scene(
    obj_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    density_per_m2: float = 2500.0,
    seed: int = 0,
    area_name: str | None = None,
    rooms_csv: str | os.PathLike | None = None,
) -> dict:
    """One call for a scenes rule on a 2D-3D-S area with no S3DIS points: writes
    ``mesh.ply``, ``mesh_labels.parquet``, ``rooms.csv`` and ``points.parquet`` (sampled) into ``out_dir``."""
    from ..artifacts import derive_seed, write_text_atomic

    out_dir = Path(out_dir)
    room_map = read_room_map(rooms_csv) if rooms_csv is not None and Path(rooms_csv).is_file() else None
    mesh, rooms = read_semantic_obj(obj_path, area_name=area_name, room_map=room_map, origin="auto")
    raw_origin = getattr(mesh, "origin", None)
    save_mesh(mesh, out_dir / "mesh.ply", out_dir / "mesh_labels.parquet")
    write_text_atomic(out_dir / "rooms.csv", rooms.to_csv(index=False))
    s = derive_seed(seed, area_name or Path(obj_path).parent.parent.name, "mesh_points")
    pts = sample_mesh_points(mesh, density_per_m2, s, where="scenes.per_area.<area>.density")
    write_points(
        pts, out_dir / "points.parquet", seed=s,
        extra={"source": Path(obj_path).name, "density_per_m2": density_per_m2,
               "world_origin": list(raw_origin) if raw_origin is not None else [0.0, 0.0, 0.0]},
    )
    return {"n_faces": int(mesh.n_faces), "n_points": int(pts.num_rows), "n_rooms": int(len(rooms))}


def _to_b2a(b_to_a) -> np.ndarray:
    if b_to_a is None:
        return np.eye(3)
    M = np.asarray(b_to_a, dtype=np.float64)
    if M.shape == (4, 4):
        return np.array([[M[0, 0], M[0, 1], M[0, 3]], [M[1, 0], M[1, 1], M[1, 3]], [0, 0, 1.0]])
    if M.shape == (3, 3):
        return M
    raise ValueError(f"b_to_a has shape {M.shape}; expected a 3x3 (2D) or 4x4 (3D) homogeneous transform")


def floorplan_agreement(plan_a, plan_b, b_to_a=None, resolution: float | None = None) -> dict:
    """How well two floor plans of one area agree (e.g. points-based vs mesh-based).

    Both are resampled (nearest cell) onto a common grid in plan A's world frame covering
    the union of their extents, at the finer resolution unless ``resolution`` is given.
    ``b_to_a`` (optional, 3x3 2D or 4x4 homogeneous) maps B's world coordinates into A's.
    Returns iou (free space), precision/recall of B's free space against A's, the free areas
    in m^2, and room agreement (fraction of common free cells whose room ids agree) when both
    plans have rooms.
    """
    res = float(resolution or min(plan_a.resolution, plan_b.resolution))
    M = _to_b2a(b_to_a)
    xa0, xa1, ya0, ya1 = plan_a.extent()
    xb0, xb1, yb0, yb1 = plan_b.extent()
    corners = np.array([[xb0, yb0, 1], [xb1, yb0, 1], [xb0, yb1, 1], [xb1, yb1, 1]]) @ M.T
    x0 = min(xa0, corners[:, 0].min())
    x1 = max(xa1, corners[:, 0].max())
    y0 = min(ya0, corners[:, 1].min())
    y1 = max(ya1, corners[:, 1].max())
    w = int(np.ceil((x1 - x0) / res))
    h = int(np.ceil((y1 - y0) / res))
    if w * h > 400_000_000:
        raise ValueError(f"common grid of {h} x {w} cells is too large; pass a coarser resolution")
    xs = x0 + (np.arange(w) + 0.5) * res
    ys = y0 + (h - np.arange(h) - 0.5) * res
    X, Y = np.meshgrid(xs, ys)
    fa = plan_a.is_free_world(X, Y)
    Minv = np.linalg.inv(M)
    XB = Minv[0, 0] * X + Minv[0, 1] * Y + Minv[0, 2]
    YB = Minv[1, 0] * X + Minv[1, 1] * Y + Minv[1, 2]
    fb = plan_b.is_free_world(XB, YB)
    inter = int(np.count_nonzero(fa & fb))
    union = int(np.count_nonzero(fa | fb))
    na, nb = int(fa.sum()), int(fb.sum())
    out = {
        "iou": inter / union if union else 1.0,
        "precision": inter / nb if nb else 1.0,  # of B's free cells, the share free in A
        "recall": inter / na if na else 1.0,  # of A's free cells, the share free in B
        "free_area_a_m2": na * res * res,
        "free_area_b_m2": nb * res * res,
        "resolution": res,
        "grid_shape": [h, w],
    }
    if plan_a.rooms is not None and plan_b.rooms is not None:
        both = fa & fb
        ra = plan_a.room_at(X[both], Y[both])
        rb = plan_b.room_at(XB[both], YB[both])
        out["room_agreement"] = float(np.mean(ra == rb)) if both.any() else 1.0
    return out


def compare_mesh_floorplan(
    ply_path: str | os.PathLike,
    labels_path: str | os.PathLike,
    floorplan_dir: str | os.PathLike,
    out_json: str | os.PathLike | None = None,
    params=None,
    density_per_m2: float = 2500.0,
    seed: int = 0,
    rooms_csv: str | os.PathLike | None = None,
) -> dict:
    """Build a floor plan from the area's mesh (surface samples, no ceiling) and compare it with
    the points-based plan in ``floorplan_dir`` (:func:`floorplan_agreement`); optional JSON out.

    A QA step for areas that have both sources; samples are written to a temporary file.
    """
    import tempfile

    from ..floorplan import FloorPlan, build_floorplan
    from ..artifacts import write_json_atomic
    from ..mesh import load_mesh

    mesh = load_mesh(ply_path, labels_path)
    ref = FloorPlan.load(floorplan_dir)
    pts = sample_mesh_points(mesh, density_per_m2, seed, exclude_classes=("ceiling",))
    with tempfile.TemporaryDirectory(prefix="meshplan_") as d:
        write_points(pts, Path(d) / "points.parquet", seed=seed)
        plan = build_floorplan(Path(d) / "points.parquet", rooms_csv, params)
    out = floorplan_agreement(ref, plan)
    out.update({"n_samples": int(pts.num_rows), "density_per_m2": float(density_per_m2), "seed": int(seed)})
    if out_json is not None:
        write_json_atomic(out_json, out)
    return out
