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
  warning (``unknown_classes="clutter"``, the default) or are an error (``"error"``);
* a control byte (or any byte that is not printable ASCII) inside a field, such as the 0x10
  of ``Area_5/office_19/Annotations/ceiling_1.txt`` (``103.0\x100000``) or the corrupt byte
  of ``Area_3/hallway_2/hallway_2.txt`` line 926337: the byte is read as a space, or else
  deleted, whichever makes the line six valid fields (a warning names file, line and the
  repaired text);
* a line that still does not parse (truncated, a field that is not a number, NaN or infinite
  coordinates, a colour outside 0..255) is dropped; the dropped lines are counted per file
  and a warning names the file and the first such line. A file where more than 1% of the
  lines (and more than 10) do not parse is an error: that is another format, not a defect
  (comma decimals, a header, other columns).
* tabs, runs of spaces, leading / trailing blanks and blank lines are whitespace (as
  ``numpy.loadtxt`` reads them); colours written as integral floats (``100.0``) are read.

``strict=True`` (``scenes.strict: true``) makes every repair and every dropped line an
:class:`IngestError` naming the file, the line and what was expected; so is, always, a room
without an ``Annotations`` folder.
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
from ..artifacts import atomic_path, write_text_atomic
from . import frame as _frame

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


def annotation_files(area_dir: str | os.PathLike) -> list[str]:
    """Every file :func:`ingest_area` reads for an area (the annotation files of its rooms), for
    the workflow's rule input: editing or adding one reruns the ingest. Quiet and cheap (one
    directory listing per room); the area folder itself when it does not exist (so the
    missing-input error names it)."""
    area_dir = Path(area_dir)
    if not area_dir.is_dir():
        return [str(area_dir)]
    out = []
    for room in sorted(area_dir.iterdir()):
        if room.name in _JUNK or room.name.startswith(".") or not _ROOM_RE.match(room.name) or not room.is_dir():
            continue
        ann = room / "Annotations"
        if not ann.is_dir():
            continue
        for p in sorted(ann.iterdir()):
            if p.name not in _JUNK and not p.name.startswith(".") and _ANN_RE.match(p.name) and p.is_file():
                out.append(str(p))
    return out or [str(area_dir)]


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


_BLANKS = re.compile(rb"[ \t\v\f]+")
_EMPTY_LINES = re.compile(rb"\n\n+")
# Bytes that cannot be part of 'x y z r g b': control bytes (but tab / newline / CR) and non-ASCII.
_CORRUPT = re.compile(rb"[\x00-\x08\x0e-\x1f\x7f-\xff]")
STRICT_HINT = "set scenes.strict: false to drop or repair such lines with a warning"
LENIENT_HINT = "set scenes.strict: true to make this an error"


def _line_of(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


def _normalise(data: bytes) -> bytes:
    """CRLF / CR to LF; tabs and runs of blanks to one space; no blank, leading or trailing blanks."""
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    if b"\t" in data or b"  " in data or b"\x0b" in data or b"\x0c" in data:
        data = _BLANKS.sub(b" ", data)
    if b" \n" in data or b"\n " in data or data[:1] == b" ":
        data = data.replace(b" \n", b"\n").replace(b"\n ", b"\n")
        if data[:1] == b" ":
            data = data[1:]
    if b"\n\n" in data:
        data = _EMPTY_LINES.sub(b"\n", data)
    if data[:1] == b"\n":
        data = data[1:]
    if data and not data.endswith(b"\n"):
        data += b"\n"
    return data


def _clean(data: bytes, path: Path, warn, strict: bool = False) -> bytes:
    """Fix the known byte-level defects (NUL for space, CRLF, irregular blanks) with a warning naming the line."""
    nul = data.find(b"\x00")
    if nul >= 0:
        n = data.count(b"\x00")
        line = _line_of(data, nul)
        if strict:
            raise IngestError(f"{path}:{line}: {n} NUL byte(s) in the file (known S3DIS defect); {STRICT_HINT}")
        _warn(warn, f"{path}:{line}: {n} NUL byte(s) read as space (known S3DIS defect)")
        data = data.replace(b"\x00", b" ")
    # Only what is cheap here; irregular blanks are normalised for a file the fast reader refuses.
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    if data and not data.endswith(b"\n"):
        data += b"\n"
    return data


def _check_line(fields: list[bytes]) -> str | None:
    """None when ``fields`` are a valid 'x y z r g b' point, else what is wrong."""
    if len(fields) != 6:
        return f"{len(fields)} field(s); expected 6 ('x y z r g b')"
    for k, f in enumerate(fields):
        try:
            v = float(f)
        except ValueError:
            return f"field {k + 1} ({POINT_COLUMNS[k]}) is {f.decode(errors='replace')!r}, not a number"
        if k < 3 and not np.isfinite(v):
            return f"coordinate {POINT_COLUMNS[k]} is {f.decode()!r}; expected a finite number of metres"
        if k >= 3 and not (0 <= v <= 255 and v == int(v)):
            return f"colour {POINT_COLUMNS[k]} = {f.decode()!r}; expected an integer 0..255"
    return None


def _repair(raw: bytes, path: Path, warn, strict: bool) -> tuple[bytes, int]:
    """Line by line (only for a file the fast reader refused): repair corrupt bytes, drop what
    still does not parse. Returns the clean text and the number of dropped lines."""
    if b"\r" in raw:
        raw = raw.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    lines = raw.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    out: list[bytes] = []
    repaired: list[str] = []
    dropped: list[tuple[int, str, bytes]] = []
    for i, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields:
            continue  # a blank line is whitespace
        why = _check_line(fields)
        if why is None:
            out.append(b" ".join(fields))
            continue
        if _CORRUPT.search(line):
            # A corrupt byte stands for a lost space, or sits inside a number: try both.
            fixed = None
            for cand in (_CORRUPT.sub(b" ", line), _CORRUPT.sub(b"", line)):
                if _check_line(cand.split()) is None:
                    fixed = cand
                    break
            if fixed is not None:
                if strict:
                    raise IngestError(
                        f"{path}:{i}: corrupt byte(s) in {line[:80]!r} (the line would read as "
                        f"{b' '.join(fixed.split()).decode()!r}); {STRICT_HINT}"
                    )
                repaired.append(f"{path}:{i}: corrupt byte(s) in {line[:80]!r} removed, read as "
                                f"{b' '.join(fixed.split()).decode()!r}")
                out.append(b" ".join(fixed.split()))
                continue
        if strict:
            raise IngestError(f"{path}:{i}: {why}: {line[:80]!r}. The file may be truncated or damaged; {STRICT_HINT}")
        dropped.append((i, why, line))
    for msg in repaired[:5]:
        _warn(warn, msg + " (known S3DIS defect)")
    if len(repaired) > 5:
        _warn(warn, f"{path}: {len(repaired) - 5} more line(s) repaired the same way")
    n_lines = len(out) + len(dropped)
    if dropped and len(dropped) > max(10, 0.01 * n_lines):
        i, why, line = dropped[0]
        hint = ""
        if re.search(rb"\d,\d", raw[:65536]):
            hint = " The file seems to use comma decimals ('2,5478'); write points with a decimal point."
        raise IngestError(
            f"{path}: {len(dropped)} of {n_lines} lines do not parse as 'x y z r g b' (first: line {i}: {why}: "
            f"{line[:80]!r}); this is not a known defect but another format.{hint}"
        )
    if dropped:
        i, why, line = dropped[0]
        more = f" (and {len(dropped) - 1} more)" if len(dropped) > 1 else ""
        _warn(warn, f"{path}:{i}: {why}: {line[:80]!r}; line dropped{more}: {len(dropped)} line(s) of {path.name} "
                    f"dropped; {LENIENT_HINT}")
    text = b"\n".join(out)
    return (text + b"\n" if text else b""), len(dropped)


def _parse_options():
    import pyarrow as pa
    import pyarrow.csv as pcsv

    read = pcsv.ReadOptions(column_names=list(POINT_COLUMNS), use_threads=True, block_size=1 << 20)
    parse = pcsv.ParseOptions(delimiter=" ", quote_char=False, double_quote=False, escape_char=False,
                              ignore_empty_lines=False)
    # Colours are read as float32 then checked integral: '100.0' is a colour too.
    types = {c: pa.float32() for c in POINT_COLUMNS}
    conv = pcsv.ConvertOptions(column_types=types, strings_can_be_null=False, quoted_strings_can_be_null=False)
    return read, parse, conv


def pc_min(col) -> float:
    import pyarrow.compute as pc

    return float(pc.min(col).as_py())


def pc_max(col) -> float:
    import pyarrow.compute as pc

    return float(pc.max(col).as_py())


def pc_minmax(col) -> float:
    """The largest magnitude in a numeric column."""
    import pyarrow.compute as pc

    mm = pc.min_max(col).as_py()
    return max(abs(mm["min"] or 0.0), abs(mm["max"] or 0.0))


def _fast_parse(blob: bytes, xyz_type: str = "float32"):
    """The table of clean text, or None when pyarrow refuses it or a value is out of range."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    read, parse, conv = _parse_options()
    if xyz_type != "float32":
        conv.column_types = {**conv.column_types, **{c: getattr(pa, xyz_type)() for c in "xyz"}}
    try:
        t = pcsv.read_csv(io.BytesIO(blob), read_options=read, parse_options=parse, convert_options=conv)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    cols = {}
    for c in POINT_COLUMNS:
        col = t.column(c)
        if col.null_count:  # 'nan' / empty fields are read as null
            return None
        a = col.to_numpy()
        if c in "xyz":
            if not np.isfinite(a).all():
                return None
            cols[c] = a
        else:
            if not ((a >= 0) & (a <= 255) & (a == np.floor(a))).all():
                return None
            cols[c] = a.astype(np.uint8)
    return pa.table({c: cols[c] for c in POINT_COLUMNS})


def read_room(
    room_dir: str | os.PathLike,
    room_id: int,
    instance_start: int,
    unknown_classes: str = "clutter",
    warn=None,
    strict: bool = False,
    dropped: dict[str, int] | None = None,
):
    """One room as a pyarrow Table (x, y, z, r, g, b, cls, instance, room), the next instance id
    and the annotations read. Lines dropped are counted per file in ``dropped`` (path -> count)."""
    import pyarrow as pa

    room_dir = Path(room_dir)
    anns = list_annotations(room_dir, unknown_classes, warn)
    raws, bufs, kept = [], [], []
    for a in anns:
        raw = a.path.read_bytes()
        if not raw.strip():
            _warn(warn, f"{a.path}: empty annotation file; skipped")
            continue
        raws.append(raw)
        bufs.append(_clean(raw, a.path, warn, strict))
        kept.append(a)
    if not bufs:
        raise IngestError(f"{room_dir}/Annotations: no points in any annotation file")
    t = _fast_parse(b"".join(bufs))
    if t is None or t.num_rows != sum(b.count(b"\n") for b in bufs):
        # Some file has a defect: find it (file by file), then repair it line by line.
        for j, a in enumerate(kept):
            if _fast_parse(bufs[j]) is not None and bufs[j][:1] != b"\n" and b"\n\n" not in bufs[j]:
                continue
            bufs[j] = _normalise(bufs[j])  # tabs, runs of spaces, blank lines
            tj = _fast_parse(bufs[j])
            if tj is None or tj.num_rows != bufs[j].count(b"\n"):
                bufs[j], n_drop = _repair(raws[j], a.path, warn, strict)
                if n_drop and dropped is not None:
                    dropped[str(a.path)] = dropped.get(str(a.path), 0) + n_drop
        keep = [j for j, b in enumerate(bufs) if b]
        for j in range(len(bufs)):
            if not bufs[j]:
                _warn(warn, f"{kept[j].path}: no readable points left; skipped")
        bufs, kept = [bufs[j] for j in keep], [kept[j] for j in keep]
        if not bufs:
            raise IngestError(f"{room_dir}/Annotations: no readable points in any annotation file")
        t = _fast_parse(b"".join(bufs))
        if t is None:  # cannot happen: every line was checked
            raise IngestError(f"{room_dir}: could not be parsed as 'x y z r g b' lines")
    if max(abs(pc_minmax(t.column(c))) for c in "xyz") >= _frame.LARGE:
        # Georeferenced coordinates: float32 would keep 0.5 m steps at 5e6 m; read them again in float64.
        t64 = _fast_parse(b"".join(bufs), xyz_type="float64")
        if t64 is not None and t64.num_rows == t.num_rows:
            t = t64
    counts = [b.count(b"\n") for b in bufs]
    if t.num_rows != sum(counts):
        # A line pyarrow read differently from our newline count (should not happen).
        raise IngestError(f"{room_dir}: read {t.num_rows} points but counted {sum(counts)} lines")
    counts_a = np.asarray(counts)
    cls = np.repeat(np.array([a.cls for a in kept], np.uint8), counts_a)
    inst = np.repeat(np.arange(instance_start, instance_start + len(kept), dtype=np.int32), counts_a)
    t = t.append_column("cls", pa.array(cls, pa.uint8()))
    t = t.append_column("instance", pa.array(inst, pa.int32()))
    t = t.append_column("room", pa.array(np.full(t.num_rows, room_id, np.int32), pa.int32()))
    return t, instance_start + len(kept), kept


def _layout_sample(t, keep: int = 50_000) -> dict:
    """A room's floor, door (per instance) and wall x-y, about ``keep`` floor points (for :func:`check_aligned`)."""
    cls = t.column("cls").to_numpy()
    xy = np.stack([t.column("x").to_numpy(), t.column("y").to_numpy()], axis=1).astype(np.float64)
    inst = t.column("instance").to_numpy()
    fl, dr, wl = cls == CLASS_ID["floor"], cls == CLASS_ID["door"], cls == CLASS_ID["wall"]
    every = max(1, int(fl.sum()) // keep)
    return {
        "floor": xy[fl][::every],
        "doors": [xy[dr & (inst == k)][::every] for k in np.unique(inst[dr])],
        "other": xy[wl][::every],
    }


def check_aligned(area_dir: Path, layout: dict, warn, strict: bool) -> bool:
    """Warn (``strict``: stop) when the rooms do not fit together, as in the S3DIS
    Aligned_Version (each room rotated on its own), or when the path names that version."""
    from .aligned import RAW_HINT, detect_aligned

    rooms = {k: v for k, v in layout.items() if len(v["floor"])}
    rep = detect_aligned(rooms, warn=False, where=area_dir.name) if rooms else None
    text = rep.warning if rep is not None and rep.suspected else None
    if text is None and any("aligned_version" in p.lower() for p in area_dir.resolve().parts):
        text = f"{area_dir}: the path names the S3DIS Aligned_Version (rooms rotated on their own). {RAW_HINT}"
    if text is None:
        return False
    if strict:
        raise IngestError(f"{text} ({STRICT_HINT.replace('drop or repair such lines', 'go on')})")
    _warn(warn, text)
    return True


def ingest_area(
    area_dir: str | os.PathLike,
    points_out: str | os.PathLike,
    rooms_out: str | os.PathLike,
    unknown_classes: str = "clutter",
    warn=None,
    progress: Callable[[str, int], None] | None = None,
    strict: bool = False,
) -> dict:
    """Stream an S3DIS area into ``points.parquet`` (one row group per room) and ``rooms.csv``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..artifacts import versions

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

    n_points = 0
    inst = 1
    instances = []
    # Parse room k+1 in a worker thread while room k is written: pyarrow releases the GIL in
    # both, so reading, parsing and encoding overlap.
    from concurrent.futures import ThreadPoolExecutor

    dropped: dict[str, int] = {}
    layout: dict[str, dict] = {}  # floor, doors, walls of each room (subsampled) for the Aligned check
    with ThreadPoolExecutor(max_workers=1) as pool0:
        first = pool0.submit(read_room, rooms[0], ids[rooms[0].name], inst, unknown_classes, warn, strict, dropped).result()
    # The area origin (large coordinates only): from the first room, in float64.
    t0 = first[0]
    origin = _frame.choose_origin([pc_min(t0.column(c)) for c in "xyz"], [pc_max(t0.column(c)) for c in "xyz"])
    meta = {"area": area_dir.name, "source": area_dir.name, "classes": list(CLASSES), "versions": versions(),
            "world_origin": list(origin)}
    schema = schema.with_metadata({b"indoornav": json.dumps(meta, sort_keys=True).encode()})

    def local(t, room):
        if _frame.is_zero(origin) and t.schema.field("x").type == pa.float32():
            if max(pc_minmax(t.column(c)) for c in "xyz") >= _frame.LARGE:
                raise IngestError(
                    f"{room}: coordinates beyond {_frame.LARGE:,.0f} m while the area's first room "
                    f"({rooms[0].name}) is near 0; an area must fit within {_frame.LARGE:,.0f} m"
                )
            return t
        for j, c in enumerate("xyz"):
            v = t.column(c).to_numpy().astype(np.float64) - origin[j]
            try:
                _frame.check_local(v, origin, str(room))
            except ValueError as e:
                raise IngestError(str(e)) from None
            t = t.set_column(t.schema.get_field_index(c), c, pa.array(v.astype(np.float32)))
        return t

    with atomic_path(points_out) as tmp, ThreadPoolExecutor(max_workers=1) as pool:
        with pq.ParquetWriter(
            tmp,
            schema,
            compression="lz4",
            use_dictionary=False,
            write_statistics=False,
            column_encoding={"x": "BYTE_STREAM_SPLIT", "y": "BYTE_STREAM_SPLIT", "z": "BYTE_STREAM_SPLIT"},
        ) as w:
            fut = None  # the next room's read, submitted while this one is written
            for k, r in enumerate(rooms):
                t, inst_next, anns = first if k == 0 else fut.result()
                if k + 1 < len(rooms):
                    nr = rooms[k + 1]
                    fut = pool.submit(read_room, nr, ids[nr.name], inst_next, unknown_classes, warn, strict, dropped)
                for j, a in enumerate(anns):
                    instances.append((inst + j, a.cls_name, a.index, r.name))
                inst = inst_next
                t = local(t, r).cast(schema)
                w.write_table(t, row_group_size=max(t.num_rows, 1))
                layout[r.name] = _layout_sample(t)
                n_points += t.num_rows
                if progress:
                    progress(r.name, t.num_rows)
    aligned = check_aligned(area_dir, layout, warn, strict)
    lines = ["id,name,type"] + [f"{ids[r.name]},{r.name},{split_room_name(r.name)[0]}" for r in rooms]
    write_text_atomic(rooms_out, "\n".join(lines) + "\n")
    if dropped:
        _warn(warn, f"{area_dir.name}: {sum(dropped.values())} unreadable line(s) dropped in {len(dropped)} file(s): "
                    + ", ".join(f"{Path(k).relative_to(area_dir)}: {v}" for k, v in sorted(dropped.items())))
    return {
        "area": area_dir.name,
        "n_points": n_points,
        "n_rooms": len(rooms),
        "n_instances": inst - 1,
        "dropped_lines": {str(Path(k).relative_to(area_dir)): v for k, v in sorted(dropped.items())},
        "world_origin": list(origin),
        "aligned_suspected": aligned,
    }
