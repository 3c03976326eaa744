"""One container per rendered shard: a zarr v3 group in a single uncompressed zip file.

Layout of ``frames.zarr.zip`` (readable as is by ``zarr.open_group(zarr.storage.ZipStore(path,
mode="r"))``, and by :class:`ShardContainer` here without zarr):

* ``zarr.json``: the group, its ``attributes["indoornav"]`` the shard's provenance;
* ``<modality>/zarr.json`` + ``<modality>/c/<k>/0/0[/0]``: one array per modality with the frame
  as its first axis, chunked by ``chunk_frames`` whole frames, each chunk Blosc-compressed
  (zstd level 1 without shuffle by default: on rendered trajectory frames 2,180 bytes and 50 CPU
  us per 64x64 rgb+depth+semantic frame, against 2,310 / 54 us with byte shuffle and 4,500 / 26
  us for lz4; PNG level 1 takes about 2,500 bytes per frame in three files).

Stored dtypes: ``rgb`` (N, H, W, 3) uint8; ``depth`` (N, H, W) uint16 millimetres, 0 = no hit;
``semantic`` (N, H, W) uint8 class id, 255 = no hit; ``instance`` (N, H, W) int32, -1 = no
hit; ``room`` (N, H, W) int32 room id, 0 = none. Frame ``i`` of every array is row ``frame = i``
of the ``frames.parquet`` table beside the container.

The writer (:class:`ShardWriter`) streams chunks into a temporary zip beside the target as they
fill, compresses them on its own thread pool with a bounded queue (back-pressure: the renderer
waits when ``max_pending`` chunks are in flight), writes entries in a fixed order with fixed
zip timestamps (same frames -> same bytes), fsyncs and renames the file into place on
:meth:`ShardWriter.close`; an exception leaves no container behind.

The reader memory-maps the zip (entries are stored, not deflated, so a chunk is a slice of the
file), opens lazily and again in each process (safe with forked DataLoader workers), and keeps
the last decoded chunks of each array in a small cache.
"""

from __future__ import annotations

import collections
import json
import mmap
import os
import struct
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

CONTAINER_NAME = "frames.zarr.zip"
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
DEFAULT_CODEC = {"cname": "zstd", "clevel": 1, "shuffle": "noshuffle"}
CHUNK_TARGET_BYTES = 1 << 20  # raw bytes of all modalities per chunk of frames
_SHUFFLE = {"noshuffle": 0, "shuffle": 1, "bitshuffle": 2}

# Per modality: dtype, extra trailing axes, fill value, meaning (written into the array attributes).
STORED = {
    "rgb": (np.uint8, (3,), 0, "RGB uint8, 0 where nothing is hit"),
    "depth": (np.uint16, (), 0, "z-depth along the optical axis in uint16 millimetres, 0 = no hit"),
    "semantic": (np.uint8, (), 255, "class id (indoornav.classes.CLASSES), 255 = no hit"),
    "instance": (np.int32, (), -1, "instance id, -1 = no hit"),
    "room": (np.int32, (), 0, "room id (rooms.csv), 0 = none or no hit"),
}


class ContainerError(ValueError):
    """A shard container that is missing, damaged or of an unsupported layout."""


@dataclass(frozen=True)
class ArraySpec:
    name: str
    frame_shape: tuple[int, ...]
    dtype: Any
    fill_value: int = 0
    attributes: dict = field(default_factory=dict)

    @property
    def frame_bytes(self) -> int:
        return int(np.prod(self.frame_shape)) * np.dtype(self.dtype).itemsize

    def dims(self) -> list[str]:
        return ["frame", "y", "x", "channel"][: 1 + len(self.frame_shape)]


def modality_specs(modalities: Iterable[str], height: int, width: int) -> list[ArraySpec]:
    out = []
    for m in modalities:
        if m not in STORED:
            raise ContainerError(f"modality {m!r} has no stored layout; expected one of {list(STORED)}")
        dt, extra, fill, meaning = STORED[m]
        out.append(ArraySpec(m, (int(height), int(width)) + extra, dt, fill, {"meaning": meaning}))
    return out


def default_chunk_frames(specs: Sequence[ArraySpec], target: int = CHUNK_TARGET_BYTES) -> int:
    """Frames per chunk: the power of two nearest ``target`` raw bytes over all arrays, 1..64."""
    per = max(1, sum(s.frame_bytes for s in specs))
    k = max(0, int(round(np.log2(max(1.0, target / per)))))
    return int(min(64, 1 << k))


def _blosc(codec: Mapping[str, Any], typesize: int):
    from numcodecs import Blosc

    return Blosc(cname=codec["cname"], clevel=int(codec["clevel"]), shuffle=_SHUFFLE[codec["shuffle"]], blocksize=0)


def array_metadata(spec: ArraySpec, n_frames: int, chunk_frames: int, codec: Mapping[str, Any]) -> dict:
    """The zarr v3 ``zarr.json`` of one array (see the zarr v3 core specification)."""
    dt = np.dtype(spec.dtype)
    return {
        "zarr_format": 3,
        "node_type": "array",
        "shape": [int(n_frames), *map(int, spec.frame_shape)],
        "data_type": dt.name,
        "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [int(chunk_frames), *map(int, spec.frame_shape)]}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "fill_value": int(spec.fill_value),
        "codecs": [
            {"name": "bytes", "configuration": {"endian": "little"}},
            {"name": "blosc", "configuration": {"typesize": dt.itemsize, "cname": codec["cname"], "clevel": int(codec["clevel"]),
                                                "shuffle": codec["shuffle"], "blocksize": 0}},
        ],
        "attributes": dict(spec.attributes),
        "dimension_names": spec.dims(),
        "storage_transformers": [],
    }


def chunk_key(name: str, k: int, ndim: int) -> str:
    return f"{name}/c/{int(k)}" + "/0" * (ndim - 1)


def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode()


class _AppendOnly:
    """A write-only view of a file that cannot seek (so zipfile never goes back)."""

    def __init__(self, f) -> None:
        self._f = f

    def write(self, b) -> int:
        return self._f.write(b)

    def flush(self) -> None:
        self._f.flush()

    def tell(self) -> int:
        raise OSError("append-only stream")

    def seek(self, *args) -> int:
        raise OSError("append-only stream")


class _Done:
    def __init__(self, value) -> None:
        self._value = value

    def result(self):
        return self._value

    def cancel(self) -> bool:
        return False


class _Inline:
    """The executor interface, run at once in the calling thread."""

    def submit(self, fn, *args):
        return _Done(fn(*args))

    def shutdown(self, wait: bool = True) -> None:
        return None


class ShardWriter:
    """Stream the frames of one shard into ``path`` (see the module docstring).

    ``n_frames`` is known up front (frame selection comes first); :meth:`write` takes batches
    of consecutive frames, a dict of one (k, *frame_shape) array per spec. ``threads``
    compress chunks beside the caller (0: in the caller's thread); ``max_pending`` bounds the chunks in flight (memory).
    """

    def __init__(self, path, specs: Sequence[ArraySpec], n_frames: int, chunk_frames: int | None = None,
                 codec: Mapping[str, Any] | None = None, threads: int = 1, max_pending: int | None = None,
                 attributes: dict | None = None) -> None:
        import tempfile

        self.path = Path(path)
        self.specs = list(specs)
        self.n_frames = int(n_frames)
        self.codec = dict(DEFAULT_CODEC if codec is None else codec)
        if self.codec.get("shuffle") not in _SHUFFLE:
            raise ContainerError(f"codec shuffle {self.codec.get('shuffle')!r}: expected one of {list(_SHUFFLE)}")
        self.chunk_frames = int(chunk_frames or default_chunk_frames(self.specs))
        if self.chunk_frames < 1:
            raise ContainerError(f"chunk_frames = {chunk_frames!r}: expected an integer >= 1")
        self.attributes = dict(attributes or {})
        self._codecs = {s.name: _blosc(self.codec, np.dtype(s.dtype).itemsize) for s in self.specs}
        # threads = 0: compress in the caller's thread (no hand-off between threads)
        self._pool = (ThreadPoolExecutor(max_workers=int(threads), thread_name_prefix="shard-writer")
                      if int(threads) > 0 else _Inline())
        self.max_pending = int(max_pending or 2 * max(1, int(threads)) * len(self.specs) + len(self.specs))
        self._pending: collections.deque = collections.deque()
        self._free: dict[str, list] = {s.name: [] for s in self.specs}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp)
        self._file = open(self._tmp, "wb", buffering=1 << 20)
        # an append-only stream: zipfile then writes each entry once (with a data descriptor)
        # instead of seeking back to patch its header, which flushed the buffer for every chunk
        self._zip = zipfile.ZipFile(_AppendOnly(self._file), "w", compression=zipfile.ZIP_STORED, allowZip64=True)
        self._new_buffers()
        self._fill = 0
        self._chunk = 0
        self.written = 0
        self.stored_bytes = 0
        self._closed = False

    def _new_buffers(self) -> None:
        # chunk buffers come back from the compressor (_drain) and are reused: no page faults
        self._buf = {s.name: (self._free[s.name].pop() if self._free[s.name]
                              else np.empty((self.chunk_frames, *s.frame_shape), s.dtype)) for s in self.specs}

    def _entry(self, key: str, data) -> None:
        zi = zipfile.ZipInfo(key, date_time=ZIP_DATE)
        zi.compress_type = zipfile.ZIP_STORED
        zi.external_attr = 0o644 << 16
        self._zip.writestr(zi, bytes(data))
        self.stored_bytes += len(data)

    def _flush_chunk(self) -> None:
        for s in self.specs:
            buf = self._buf[s.name]
            buf[self._fill :] = 0  # the edge chunk's padding (outside the array): zeros, same bytes each run
            self._pending.append((chunk_key(s.name, self._chunk, 1 + len(s.frame_shape)),
                                  self._pool.submit(self._codecs[s.name].encode, buf), s.name, buf))
        self._new_buffers()
        self._chunk += 1
        self._fill = 0
        self._drain(self.max_pending)

    def _drain(self, keep: int) -> None:
        while len(self._pending) > keep:
            key, fut, name, buf = self._pending.popleft()
            self._entry(key, fut.result())
            self._free[name].append(buf)

    def write(self, batch: Mapping[str, np.ndarray]) -> None:
        if self._closed:
            raise ContainerError(f"{self.path}: writer already closed")
        k = None
        for s in self.specs:
            a = batch.get(s.name)
            if a is None:
                raise ContainerError(f"{self.path}: batch lacks array {s.name!r}")
            if tuple(a.shape[1:]) != tuple(s.frame_shape) or a.dtype != np.dtype(s.dtype):
                raise ContainerError(f"{self.path}: {s.name} frames of shape {a.shape[1:]} {a.dtype}; "
                                     f"expected {s.frame_shape} {np.dtype(s.dtype)}")
            if k is not None and len(a) != k:
                raise ContainerError(f"{self.path}: arrays of one batch differ in frame count")
            k = len(a)
        if not k:
            return
        if self.written + k > self.n_frames:
            raise ContainerError(f"{self.path}: more than the {self.n_frames} frames announced")
        pos = 0
        while pos < k:
            take = min(k - pos, self.chunk_frames - self._fill)
            for s in self.specs:
                self._buf[s.name][self._fill : self._fill + take] = batch[s.name][pos : pos + take]
            self._fill += take
            pos += take
            if self._fill == self.chunk_frames:
                self._flush_chunk()
        self.written += k

    def close(self) -> Path:
        """Flush, write the metadata, fsync and rename the container into place."""
        if self._closed:
            return self.path
        try:
            if self.written != self.n_frames:
                raise ContainerError(f"{self.path}: {self.written} frames written, {self.n_frames} announced")
            if self._fill:
                self._flush_chunk()
            self._drain(0)
            self._entry("zarr.json", _json_bytes({"zarr_format": 3, "node_type": "group",
                                                  "attributes": {"indoornav": self.attributes}}))
            for s in self.specs:
                self._entry(f"{s.name}/zarr.json",
                            _json_bytes(array_metadata(s, self.n_frames, self.chunk_frames, self.codec)))
            self._zip.close()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            from ..artifacts import _UMASK

            os.chmod(self._tmp, 0o666 & ~_UMASK)
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        finally:
            self._closed = True
            self._pool.shutdown(wait=True)
        return self.path

    def abort(self) -> None:
        self._closed = True
        for _, fut, _, _ in self._pending:
            fut.cancel()
        self._pending.clear()
        self._pool.shutdown(wait=True)
        for close in (self._zip.close, self._file.close):
            try:
                close()
            except Exception:  # pragma: no cover - already broken
                pass
        try:
            self._tmp.unlink()
        except FileNotFoundError:
            pass

    def __enter__(self) -> "ShardWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


# ----------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _ArrayInfo:
    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    chunk_frames: int
    fill_value: int
    compressor: dict | None
    attributes: dict


class _ChunkCache:
    """Decoded chunks of every open container of this process, least recently used out first,
    within ``max_bytes`` (``INDOORNAV_CHUNK_CACHE_MB``, default 512 MiB; 0 turns it off)."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self.bytes = 0
        self._d: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()

    def get(self, key):
        with self._lock:
            a = self._d.get(key)
            if a is not None:
                self._d.move_to_end(key)
            return a

    def clear(self) -> None:
        with self._lock:
            self._d.clear()
            self.bytes = 0

    def put(self, key, arr: np.ndarray) -> None:
        if arr.nbytes > self.max_bytes:
            return
        with self._lock:
            if key in self._d:
                return
            self._d[key] = arr
            self.bytes += arr.nbytes
            while self.bytes > self.max_bytes and self._d:
                _, old = self._d.popitem(last=False)
                self.bytes -= old.nbytes


CHUNK_CACHE = _ChunkCache(int(float(os.environ.get("INDOORNAV_CHUNK_CACHE_MB", "512")) * 2**20))


def set_chunk_cache(megabytes: float) -> None:
    """Resize this process's cache of decoded chunks (call it in a DataLoader worker_init_fn to
    give each worker its own budget)."""
    CHUNK_CACHE.max_bytes = int(megabytes * 2**20)
    CHUNK_CACHE.put(("resize",), np.zeros(0))  # evicts down to the new budget


class ShardContainer:
    """Read one ``frames.zarr.zip``: ``arrays`` (name -> info), :meth:`read` (frames by index),
    :meth:`read_all`. Opens lazily, once per process; decoded chunks are kept in the process's
    :data:`CHUNK_CACHE` (``cache_chunks`` is kept for callers of the earlier API and unused)."""

    def __init__(self, path, cache_chunks: int = 4) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: shard container missing (run the render rule for this shard)")
        self.cache_chunks = int(cache_chunks)
        self._pid = None
        self._lock = threading.Lock()
        self._open()

    # state for pickling into DataLoader workers: the path only, reopened there
    def __getstate__(self):
        return {"path": self.path, "cache_chunks": self.cache_chunks}

    def __setstate__(self, st):
        self.path = st["path"]
        self.cache_chunks = st["cache_chunks"]
        self._pid = None
        self._lock = threading.Lock()

    def _open(self) -> None:
        f = open(self.path, "rb")
        try:
            size = os.fstat(f.fileno()).st_size
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
            zf = zipfile.ZipFile(f)
        except zipfile.BadZipFile as e:
            f.close()
            raise ContainerError(f"{self.path}: not a zip container ({e}); re-render the shard") from e
        entries = {}
        for zi in zf.infolist():
            if zi.compress_type != zipfile.ZIP_STORED:
                raise ContainerError(f"{self.path}: entry {zi.filename} is compressed inside the zip; "
                                     "expected stored entries (write containers with ShardWriter)")
            off = zi.header_offset
            n_name, n_extra = struct.unpack("<HH", mm[off + 26 : off + 30])
            entries[zi.filename] = (off + 30 + n_name + n_extra, zi.file_size)
        self._file, self._mm, self._entries = f, mm, entries
        self._pid = os.getpid()
        st = os.fstat(f.fileno())
        self._key = (str(self.path), st.st_ino, st.st_mtime_ns, st.st_size)  # a replaced file is another key
        group = self._json("zarr.json")
        self.attributes = (group.get("attributes") or {}).get("indoornav", {})
        self.arrays: dict[str, _ArrayInfo] = {}
        for key in entries:  # the zip's order: the writer's order of modalities
            if key.endswith("/zarr.json") and key.count("/") == 1:
                meta = self._json(key)
                name = key.split("/")[0]
                self.arrays[name] = self._array_info(name, meta)

    def _json(self, key: str) -> dict:
        if key not in self._entries:
            raise ContainerError(f"{self.path}: {key} missing; not a complete shard container")
        return json.loads(bytes(self._raw(key)))

    def _raw(self, key: str):
        off, size = self._entries[key]
        return memoryview(self._mm)[off : off + size] if size else b""

    def _array_info(self, name: str, meta: dict) -> _ArrayInfo:
        codecs = meta.get("codecs") or []
        if meta.get("zarr_format") != 3 or not codecs or codecs[0].get("name") != "bytes":
            raise ContainerError(f"{self.path}: {name}/zarr.json is not a zarr v3 array with the bytes codec first")
        endian = (codecs[0].get("configuration") or {}).get("endian", "little")
        rest = codecs[1:]
        if len(rest) > 1 or (rest and rest[0].get("name") not in ("blosc", "zstd")):
            raise ContainerError(f"{self.path}: {name}: codecs {[c.get('name') for c in codecs]} unsupported here "
                                 "(bytes, then blosc or zstd); open it with zarr instead")
        dt = np.dtype(meta["data_type"]).newbyteorder("<" if endian == "little" else ">")
        chunk = meta["chunk_grid"]["configuration"]["chunk_shape"]
        if list(chunk[1:]) != list(meta["shape"][1:]):
            raise ContainerError(f"{self.path}: {name} is chunked within frames {chunk}; expected whole frames")
        return _ArrayInfo(name, tuple(meta["shape"]), dt, int(chunk[0]), meta.get("fill_value", 0),
                          rest[0] if rest else None, meta.get("attributes") or {})

    def _ensure(self) -> None:
        if self._pid != os.getpid():
            self._open()

    def __len__(self) -> int:
        self._ensure()
        return int(next(iter(self.arrays.values())).shape[0]) if self.arrays else 0

    def _decode(self, info: _ArrayInfo, k: int) -> np.ndarray:
        key = chunk_key(info.name, k, len(info.shape))
        shape = (info.chunk_frames, *info.shape[1:])
        if key not in self._entries:
            return np.full(shape, info.fill_value, info.dtype)
        raw = self._raw(key)
        if info.compressor is None:
            buf = bytes(raw)
        elif info.compressor["name"] == "blosc":
            from numcodecs import Blosc

            buf = Blosc().decode(raw)
        else:
            from numcodecs import Zstd

            buf = Zstd().decode(raw)
        return np.frombuffer(buf, info.dtype).reshape(shape)

    def chunk(self, name: str, k: int) -> np.ndarray:
        """Decoded chunk ``k`` of an array (cached)."""
        info = self.info(name)
        key = (self._key, name, int(k))
        arr = CHUNK_CACHE.get(key)
        if arr is None:
            arr = self._decode(info, k)
            CHUNK_CACHE.put(key, arr)
        return arr

    def info(self, name: str) -> _ArrayInfo:
        self._ensure()
        if name not in self.arrays:
            raise ContainerError(f"{self.path}: no array {name!r}; it holds {sorted(self.arrays)} "
                                 "(render the dataset with that modality)")
        return self.arrays[name]

    def read(self, name: str, index) -> np.ndarray:
        """Frames ``index`` (int or 1-D integer array) of one array, as native-endian numpy."""
        info = self.info(name)
        n = info.shape[0]
        scalar = np.ndim(index) == 0
        idx = np.atleast_1d(np.asarray(index, np.int64))
        if idx.size and (idx.min() < -n or idx.max() >= n):
            raise IndexError(f"{self.path}: frame index out of range 0..{n - 1}")
        idx = np.where(idx < 0, idx + n, idx)
        out = np.empty((len(idx), *info.shape[1:]), info.dtype.newbyteorder("="))
        c = info.chunk_frames
        for k in np.unique(idx // c):
            sel = np.flatnonzero(idx // c == k)
            out[sel] = self.chunk(name, int(k))[idx[sel] - k * c]
        return out[0] if scalar else out

    def read_all(self, name: str) -> np.ndarray:
        info = self.info(name)
        n = info.shape[0]
        out = np.empty(info.shape, info.dtype.newbyteorder("="))
        c = info.chunk_frames
        for k in range(0, (n + c - 1) // c):
            a, b = k * c, min(n, (k + 1) * c)
            out[a:b] = self._decode(info, k)[: b - a]
        return out

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    def close(self) -> None:
        if getattr(self, "_pid", None) is None:
            return
        try:
            if isinstance(self._mm, mmap.mmap):
                self._mm.close()
        except BufferError:  # a view is still alive; the mapping goes with it
            pass
        self._file.close()
        self._pid = None
