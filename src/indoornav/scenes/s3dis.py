"""Ingest of Stanford3dDataset_v1.2 (S3DIS) areas into ``points.parquet`` + ``rooms.csv``.

Layout: ``Area_N/<roomType>_<k>/Annotations/<class>_<i>.txt``, one point a line,
``x y z r g b`` separated by single spaces, metres. The reader is streaming (one room at a
time, one parquet row group per room) and fast (all annotation files of a room are joined
into one buffer and parsed by pyarrow's multi-threaded CSV reader straight into float32 /
uint8 columns).

Known defects of the real data survive with a warning that names the file and line:

* ``Area_5/hallway_6/Annotations/ceiling_1.txt`` line 180389 has a NUL byte instead of a
  space (``185\\x00187``): NUL bytes are read as spaces;
* ``Area_5/office_36/Annotations/wall_3 (1).txt`` duplicates ``wall_3.txt``: a byte-identical
  duplicate is skipped, a different one is kept as its own instance;
* ``.DS_Store`` / ``Icon`` files and anything else that is not ``<class>_<i>.txt``: skipped;
* ``stairs`` is read as ``clutter``; other unknown classes are mapped to clutter with a
  warning (``unknown_classes="clutter"``, the default) or are an error (``"error"``).

Input it cannot read (a truncated line, a field that is not a number, NaN or infinite
coordinates, a room without an ``Annotations`` folder) stops with an
:class:`IngestError` naming the file, the line and what was expected.
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..classes import CLASS_ALIASES, CLASS_ID, CLASSES, ROOM_TYPES, room_ids, split_room_name
from ..io import atomic_path, write_text_atomic

log = logging.getLogger(__name__)

POINT_COLUMNS = ("x", "y", "z", "r", "g", "b")
_ROOM_RE = re.compile(r"^([A-Za-z]+)_(\d+)$")
_ANN_RE = re.compile(r"^(.+?)_(\d+)(?: \((\d+)\))?\.txt$")
_JUNK = {".DS_Store", "Icon", "Icon\r", "Thumbs.db", "desktop.ini"}


class IngestError(ValueError):
    """Input that cannot be read; the message names the file, the line and what was expected."""


@dataclass
class Annotation:
    path: Path
    cls: int
    cls_name: str
    index: int


def _warn(warn: Callable[[str], None] | None, msg: str) -> None:
    log.warning(msg)
    if warn is not None:
        warn(msg)


def discover_rooms(area_dir: str | os.PathLike, warn=None) -> list[Path]:
    """The room folders of an area, in (roomType, number) order."""
    area_dir = Path(area_dir)
    if not area_dir.is_dir():
        raise IngestError(
            f"{area_dir}: area folder missing; expected an S3DIS area such as "
            "Stanford3dDataset_v1.2/Area_1 holding <roomType>_<k>/Annotations/*.txt"
        )
    rooms = []
    for p in sorted(area_dir.iterdir()):
        if p.name in _JUNK or p.name.startswith("."):
            _warn(warn, f"{p}: skipped (not a room folder)")
            continue
        if not p.is_dir():
            if p.suffix not in (".json", ".txt", ".md"):
                _warn(warn, f"{p}: skipped (not a room folder)")
            continue
        m = _ROOM_RE.match(p.name)
        if not m:
            _warn(warn, f"{p}: skipped (folder name is not <roomType>_<number>)")
            continue
        if m.group(1) not in ROOM_TYPES:
            _warn(warn, f"{p}: room type {m.group(1)!r} is not one of the S3DIS types; read anyway")
        rooms.append(p)
    if not rooms:
        raise IngestError(f"{area_dir}: no room folders (<roomType>_<k>/Annotations/) found")
    return sorted(rooms, key=lambda p: split_room_name(p.name))


def list_annotations(room_dir: Path, unknown_classes: str = "clutter", warn=None) -> list[Annotation]:
    ann_dir = room_dir / "Annotations"
    if not ann_dir.is_dir():
        raise IngestError(
            f"{room_dir}: no 'Annotations' folder; expected {room_dir}/Annotations/<class>_<i>.txt "
            "(one file per object, lines 'x y z r g b')"
        )
    out: list[Annotation] = []
    files = sorted(ann_dir.iterdir(), key=lambda p: p.name)
    for p in files:
        if p.name in _JUNK or p.name.startswith(".") or not p.is_file():
            _warn(warn, f"{p}: skipped (not an annotation file)")
            continue
        m = _ANN_RE.match(p.name)
        if not m:
            _warn(warn, f"{p}: skipped (name is not <class>_<i>.txt)")
            continue
        name, idx, dup = m.group(1), int(m.group(2)), m.group(3)
        canonical = CLASS_ALIASES.get(name, name)
        if name in CLASS_ALIASES:
            _warn(warn, f"{p}: class {name!r} read as {canonical!r}")
        if canonical not in CLASS_ID:
            if unknown_classes == "error":
                raise IngestError(
                    f"{p}: unknown class {name!r}; expected one of {', '.join(CLASSES)} "
                    "(or set scenes.unknown_classes: clutter to map unknown classes to clutter)"
                )
            _warn(warn, f"{p}: unknown class {name!r} mapped to 'clutter'")
            canonical = "clutter"
        if dup is not None:
            orig = ann_dir / f"{name}_{idx}.txt"
            if orig.is_file() and _file_hash(orig) == _file_hash(p):
                _warn(warn, f"{p}: byte-identical duplicate of {orig.name}; skipped")
                continue
            _warn(warn, f"{p}: duplicate name of {orig.name} with different content; kept as its own instance")
        out.append(Annotation(p, CLASS_ID[canonical], canonical, idx))
    return out


def _file_hash(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _clean(data: bytes, path: Path, warn) -> bytes:
    """Fix the known byte-level defects (NUL for space, CRLF) with a warning naming the line."""
    nul = data.find(b"\x00")
    if nul >= 0:
        n = data.count(b"\x00")
        line = data.count(b"\n", 0, nul) + 1
        _warn(warn, f"{path}:{line}: {n} NUL byte(s) read as space (known S3DIS defect)")
        data = data.replace(b"\x00", b" ")
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    if data and not data.endswith(b"\n"):
        data += b"\n"
    return data


def _diagnose(data: bytes, path: Path) -> IngestError:
    """Find the first unreadable line of a file (only on the error path) and describe it."""
    for i, raw in enumerate(data.split(b"\n"), start=1):
        if not raw.strip():
            if i == data.count(b"\n") + 1:
                break
            return IngestError(f"{path}:{i}: empty line; expected 'x y z r g b' (six numbers)")
        fields = raw.split()
        if len(fields) != 6:
            return IngestError(
                f"{path}:{i}: {len(fields)} field(s) {raw[:80]!r}; expected 6 ('x y z r g b'). "
                "The file may be truncated or damaged."
            )
        for k, f in enumerate(fields):
            try:
                v = float(f)
            except ValueError:
                return IngestError(
                    f"{path}:{i}: field {k + 1} ({POINT_COLUMNS[k]}) is {f.decode(errors='replace')!r}, "
                    "not a number; expected 'x y z r g b'"
                )
            if k >= 3 and not (0 <= v <= 255 and v == int(v)):
                return IngestError(
                    f"{path}:{i}: colour {POINT_COLUMNS[k]} = {f.decode()!r}; expected an integer 0..255"
                )
    return IngestError(f"{path}: could not be parsed as 'x y z r g b' lines")


def read_room(
    room_dir: str | os.PathLike,
    room_id: int,
    instance_start: int,
    unknown_classes: str = "clutter",
    warn=None,
):
    """One room as a pyarrow Table (x, y, z, r, g, b, cls, instance, room), and the next instance id."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    room_dir = Path(room_dir)
    anns = list_annotations(room_dir, unknown_classes, warn)
    bufs, counts, kept = [], [], []
    for a in anns:
        data = a.path.read_bytes()
        if not data.strip():
            _warn(warn, f"{a.path}: empty annotation file; skipped")
            continue
        data = _clean(data, a.path, warn)
        bufs.append(data)
        counts.append(data.count(b"\n"))
        kept.append(a)
    if not bufs:
        raise IngestError(f"{room_dir}/Annotations: no points in any annotation file")
    blob = b"".join(bufs)
    read = pcsv.ReadOptions(column_names=list(POINT_COLUMNS), use_threads=True, block_size=1 << 20)
    parse = pcsv.ParseOptions(delimiter=" ", quote_char=False, double_quote=False, escape_char=False,
                              ignore_empty_lines=False)
    types = {c: pa.float32() for c in POINT_COLUMNS[:3]}
    types.update({c: pa.uint8() for c in POINT_COLUMNS[3:]})
    conv = pcsv.ConvertOptions(column_types=types, strings_can_be_null=False, quoted_strings_can_be_null=False)
    try:
        t = pcsv.read_csv(io.BytesIO(blob), read_options=read, parse_options=parse, convert_options=conv)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        for a, data in zip(kept, bufs):
            try:
                pcsv.read_csv(io.BytesIO(data), read_options=read, parse_options=parse, convert_options=conv)
            except (pa.ArrowInvalid, pa.ArrowTypeError):
                raise _diagnose(data, a.path) from None
        raise
    if t.num_rows != sum(counts):
        # A line pyarrow read differently from our newline count (should not happen).
        raise IngestError(f"{room_dir}: read {t.num_rows} points but counted {sum(counts)} lines")
    # Coordinates must be finite: one vectorised check, the file and line found only on failure.
    import pyarrow.compute as pc

    # ('nan' is read as null by pyarrow, so nulls count as not finite too.)
    if not all(t.column(c).null_count == 0 and pc.all(pc.is_finite(t.column(c))).as_py() for c in ("x", "y", "z")):
        xyz = np.stack([t.column(c).to_numpy(zero_copy_only=False) for c in ("x", "y", "z")], axis=1)
        bad = ~np.isfinite(xyz).all(axis=1)
        first = int(np.argmax(bad))
        ends = np.cumsum(counts)
        k = int(np.searchsorted(ends, first, side="right"))
        line = first - (int(ends[k - 1]) if k else 0) + 1
        c = "xyz"[int(np.argmax(~np.isfinite(xyz[first])))]
        raise IngestError(
            f"{kept[k].path}:{line}: coordinate {c} is {xyz[first]['xyz'.index(c)]}; expected a finite number of metres"
        )
    counts_a = np.asarray(counts)
    cls = np.repeat(np.array([a.cls for a in kept], np.uint8), counts_a)
    inst = np.repeat(np.arange(instance_start, instance_start + len(kept), dtype=np.int32), counts_a)
    t = t.append_column("cls", pa.array(cls, pa.uint8()))
    t = t.append_column("instance", pa.array(inst, pa.int32()))
    t = t.append_column("room", pa.array(np.full(t.num_rows, room_id, np.int32), pa.int32()))
    return t, instance_start + len(kept), kept


def ingest_area(
    area_dir: str | os.PathLike,
    points_out: str | os.PathLike,
    rooms_out: str | os.PathLike,
    unknown_classes: str = "clutter",
    warn=None,
    progress: Callable[[str, int], None] | None = None,
) -> dict:
    """Stream an S3DIS area into ``points.parquet`` (one row group per room) and ``rooms.csv``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..io import versions

    if unknown_classes not in ("clutter", "error"):
        raise IngestError(f"scenes.unknown_classes = {unknown_classes!r}: expected 'clutter' or 'error'")
    area_dir = Path(area_dir)
    rooms = discover_rooms(area_dir, warn)
    ids = room_ids([r.name for r in rooms])
    schema = pa.schema(
        [("x", pa.float32()), ("y", pa.float32()), ("z", pa.float32()), ("r", pa.uint8()), ("g", pa.uint8()),
         ("b", pa.uint8()), ("cls", pa.uint8()), ("instance", pa.int32()), ("room", pa.int32())]
    )
    import json

    meta = {"area": area_dir.name, "source": str(area_dir), "classes": list(CLASSES), "versions": versions()}
    schema = schema.with_metadata({b"indoornav": json.dumps(meta, sort_keys=True).encode()})
    n_points = 0
    inst = 1
    instances = []
    # Parse room k+1 in a worker thread while room k is written: pyarrow releases the GIL in
    # both, so reading, parsing and encoding overlap.
    from concurrent.futures import ThreadPoolExecutor

    with atomic_path(points_out) as tmp, ThreadPoolExecutor(max_workers=1) as pool:
        with pq.ParquetWriter(
            tmp,
            schema,
            compression="lz4",
            use_dictionary=False,
            write_statistics=False,
            column_encoding={"x": "BYTE_STREAM_SPLIT", "y": "BYTE_STREAM_SPLIT", "z": "BYTE_STREAM_SPLIT"},
        ) as w:
            fut = pool.submit(read_room, rooms[0], ids[rooms[0].name], inst, unknown_classes, warn)
            for k, r in enumerate(rooms):
                t, inst_next, anns = fut.result()
                if k + 1 < len(rooms):
                    nr = rooms[k + 1]
                    fut = pool.submit(read_room, nr, ids[nr.name], inst_next, unknown_classes, warn)
                for j, a in enumerate(anns):
                    instances.append((inst + j, a.cls_name, a.index, r.name))
                inst = inst_next
                w.write_table(t.cast(schema), row_group_size=max(t.num_rows, 1))
                n_points += t.num_rows
                if progress:
                    progress(r.name, t.num_rows)
    lines = ["id,name,type"] + [f"{ids[r.name]},{r.name},{split_room_name(r.name)[0]}" for r in rooms]
    write_text_atomic(rooms_out, "\n".join(lines) + "\n")
    return {"area": area_dir.name, "n_points": n_points, "n_rooms": len(rooms), "n_instances": inst - 1}
