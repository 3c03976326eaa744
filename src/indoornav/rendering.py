"""Camera views along trajectories (RGB, depth, semantics) by CPU ray casting.

The renderer casts one ray per pixel through Open3D's ``RaycastingScene`` (Embree) over a
:class:`indoornav.mesh.LabelledMesh`; all per-pixel work after the cast is vectorised numpy.

Camera convention
-----------------
* Intrinsics are OpenCV's pinhole ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` with camera
  axes x right, y down, z forward (optical axis). Pixel ``(row v, col u)`` has its centre at
  the integer image coordinates ``(u, v)`` (OpenCV's convention), so
  ``fx = fy = (W / 2) / tan(hfov / 2)``, ``cx = (W - 1) / 2``, ``cy = (H - 1) / 2``; the
  horizontal field of view spans the outer pixel *edges*. A camera-frame point ``(X, Y, Z)``
  projects to ``u = fx X / Z + cx``, ``v = fy Y / Z + cy`` and is seen in pixel
  ``(round(v), round(u))``.
* Pose: world frame metres, z up; the camera sits at ``(x, y, z)`` with
  ``z = floor_z + camera_height`` and looks along the world yaw (counter-clockwise from +x),
  pitch and roll zero. Its axes in the world are ``x_c = (sin yaw, -cos yaw, 0)`` (right),
  ``y_c = (0, 0, -1)`` (down), ``z_c = (cos yaw, sin yaw, 0)`` (forward).
* Extrinsics: world-to-camera ``[R | t]`` with ``p_cam = R p_world + t``, ``R`` rows
  ``x_c, y_c, z_c`` and ``t = -R C`` (``C`` the camera centre). ``frames.parquet`` stores K as
  ``fx, fy, cx, cy`` and ``[R | t]`` row-major as the 12 floats ``world_to_camera``.

Outputs per view
----------------
* ``rgb`` (H, W, 3) uint8: vertex colours interpolated with the hit's barycentric
  coordinates, times a per-face shading factor ``ambient + diffuse * |n . l|`` (``n`` the face
  normal, ``l`` a fixed light direction; two-sided), black where nothing is hit;
* ``depth`` (H, W) float32: z-depth in metres along the optical axis (not the ray length),
  0 where nothing is hit. Stored as uint16 millimetres (rounded, clipped at 65.535 m);
* ``semantic`` (H, W) uint8: class id (:data:`indoornav.classes.CLASSES`), 255 = no hit;
* ``instance`` (H, W) int32: the face's instance id, -1 = no hit (the PNG export writes uint16
  with 65535 = no hit);
* ``room`` (H, W) int32: the face's room id (``rooms.csv``), 0 = none or no hit.

A shard's views go into one container (:mod:`indoornav.data.container`) with its
``frames.parquet`` beside it; :func:`render_shard` is frame selection (:func:`select_frames`),
the render loop feeding a :class:`indoornav.data.ShardWriter` and the table
(:func:`frames_table`).

Rays are scaled so that their camera-frame z component is 1: Embree's hit distance is then
the z-depth itself.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from .data.container import CONTAINER_NAME, STORED
from .mesh import LabelledMesh

MODALITIES: tuple[str, ...] = ("rgb", "depth", "semantic", "instance", "room")
SEMANTIC_NONE = 255
INSTANCE_NONE_PNG = 65535
DEPTH_MAX_MM = 65535
# Light direction (world, towards the light) and the shading weights; |n . l| with
# l = normalise(0.35, 0.55, 0.76) gives floors/ceilings 0.84, walls facing +-x 0.58, +-y 0.71.
LIGHT_DIR = (0.35, 0.55, 0.76)
AMBIENT = 0.35
DIFFUSE = 0.65


class RenderError(ValueError):
    """Bad input or parameters for rendering; the message names the file or key."""


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera: image size, horizontal field of view, height above the floor."""

    width: int = 64
    height: int = 64
    fov_deg: float = 90.0
    height_m: float = 0.8  # camera height above the floor (robot.camera_height)

    def validate(self, where: str = "datasets.<name>") -> None:
        for key in ("width", "height"):
            v = getattr(self, key)
            if not (isinstance(v, (int, np.integer)) and 1 <= int(v) <= 8192):
                raise RenderError(f"{where}.{key} = {v!r}: expected an integer number of pixels in 1..8192")
        if not (isinstance(self.fov_deg, (int, float)) and 0.0 < float(self.fov_deg) < 180.0):
            raise RenderError(f"{where}.fov_deg = {self.fov_deg!r}: expected a horizontal field of view in (0, 180) degrees")
        if not (isinstance(self.height_m, (int, float)) and math.isfinite(self.height_m)):
            raise RenderError(f"robot.camera_height = {self.height_m!r}: expected a number of metres")

    @property
    def fx(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.fov_deg) / 2.0)

    @property
    def fy(self) -> float:
        return self.fx

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0

    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def camera_rotation(yaw) -> np.ndarray:
    """World-to-camera rotations ``R`` (N, 3, 3) for yaws (radians); rows are x_c, y_c, z_c."""
    yaw = np.atleast_1d(np.asarray(yaw, dtype=np.float64))
    c, s = np.cos(yaw), np.sin(yaw)
    z = np.zeros_like(c)
    R = np.empty((len(yaw), 3, 3))
    R[:, 0] = np.stack([s, -c, z], axis=1)
    R[:, 1] = np.stack([z, z, z - 1.0], axis=1)
    R[:, 2] = np.stack([c, s, z], axis=1)
    return R


def world_to_camera(x, y, z, yaw) -> np.ndarray:
    """World-to-camera ``[R | t]`` (N, 3, 4) for camera centres (x, y, z) and yaws."""
    R = camera_rotation(yaw)
    C = np.stack(np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, np.float64)) for a in (x, y, z))), axis=1)
    t = -np.einsum("nij,nj->ni", R, C)
    return np.concatenate([R, t[:, :, None]], axis=2)


def project(points_world: np.ndarray, K: np.ndarray, Rt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points (M, 3) with K and one [R|t] (3, 4): (u, v) image coords and z-depth."""
    p = np.asarray(points_world, np.float64) @ Rt[:, :3].T + Rt[:, 3]
    uv = p @ np.asarray(K, np.float64).T
    return uv[:, :2] / uv[:, 2:3], p[:, 2]


def estimate_floor_z(mesh: LabelledMesh) -> float:
    """Median z of the vertices of floor-class faces (the lowest vertex if there is no floor)."""
    from .classes import CLASS_ID

    tri = mesh.triangles[mesh.face_cls == CLASS_ID["floor"]]
    if len(tri) == 0:
        return float(mesh.vertices[:, 2].min()) if len(mesh.vertices) else 0.0
    return float(np.median(mesh.vertices[tri.reshape(-1), 2].astype(np.float64)))


class Renderer:
    """Render views of one mesh; build once per area, call :meth:`render` for batches of poses.

    ``floor_z``: the area's floor height (``FloorPlan.meta["floor_z"]``); when None it is the
    median z of the mesh's floor faces. ``nthreads``: Embree threads (0 = all cores).
    ``max_rays``: rays per ``cast_rays`` call (bounds memory; about 60 bytes per ray).
    """

    def __init__(
        self,
        mesh: LabelledMesh,
        camera: CameraSpec,
        nthreads: int = 0,
        floor_z: float | None = None,
        max_rays: int = 1 << 21,
        light_dir: Sequence[float] = LIGHT_DIR,
        ambient: float = AMBIENT,
        diffuse: float = DIFFUSE,
        fused: bool = True,
    ) -> None:
        import open3d as o3d

        camera.validate()
        if mesh.n_faces == 0:
            raise RenderError("the mesh has no faces; nothing to render (check the scenes stage output)")
        self.mesh = mesh
        self.camera = camera
        self.nthreads = int(nthreads)
        self.floor_z = float(estimate_floor_z(mesh) if floor_z is None else floor_z)
        self.camera_z = self.floor_z + float(camera.height_m)
        self.max_rays = int(max_rays)
        self.fused = bool(fused) and _kernels() is not None  # compiled rays + shading (numba), else numpy
        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(mesh.triangles.astype(np.uint32))),
        )
        # Embree builds its BVH on the first cast: do it here (0.5 s for 1.4 M triangles), so that
        # the render loop and its frames/s are the per-frame work alone.
        self.scene.cast_rays(o3d.core.Tensor(np.zeros((1, 6), np.float32) + np.float32([0, 0, 0, 0, 0, 1])),
                             nthreads=self.nthreads)
        # Camera-frame ray directions with z = 1 (so t_hit is the z-depth), pixel centres.
        W, H = camera.width, camera.height
        u = (np.arange(W, dtype=np.float64) - camera.cx) / camera.fx
        v = (np.arange(H, dtype=np.float64) - camera.cy) / camera.fy
        self._ray_a = u.astype(np.float32)  # camera x / z per column
        self._ray_b = v.astype(np.float32)  # camera y / z per row
        # Per-face shaded corner colours: c0, c1 - c0, c2 - c0 (float32, 0..255).
        l = np.asarray(light_dir, np.float64)
        l = l / np.linalg.norm(l)
        n = mesh.face_normals().astype(np.float64)
        self.face_shade = (ambient + diffuse * np.abs(n @ l)).astype(np.float32)
        col = mesh.vertex_colors.astype(np.float32)[mesh.triangles]  # (M, 3 corners, 3)
        col *= self.face_shade[:, None, None]
        # One row per face (plus a zero row for "no hit"): c0 + 0.5 (rounding), c1 - c0, c2 - c0.
        tab = np.zeros((mesh.n_faces + 1, 3, 3), np.float32)
        tab[:-1, 0] = col[:, 0] + 0.5
        tab[:-1, 1] = col[:, 1] - col[:, 0]
        tab[:-1, 2] = col[:, 2] - col[:, 0]
        self._col_tab = tab
        # Faces of one colour (most meshes: tiles, S3DIS materials) skip the interpolation.
        flat = (np.abs(tab[:, 1:]).max(axis=(1, 2)) == 0.0)
        self._flat = flat  # sentinel row counts as flat (black)
        self._flat_rgb = np.floor(tab[:, 0]).clip(0, 255).astype(np.uint8)
        self._all_flat = bool(flat.all())
        # Lookup tables with a sentinel entry at index M for "no hit".
        m = mesh.n_faces
        self._cls = np.append(mesh.face_cls, np.uint8(SEMANTIC_NONE)).astype(np.uint8)
        self._inst = np.append(mesh.face_instance, np.int32(-1)).astype(np.int32)
        self._room = np.append(np.maximum(mesh.face_room, 0), np.int32(0)).astype(np.int32)
        self._n_faces = m

    # -- camera -----------------------------------------------------------------------
    def K(self) -> np.ndarray:
        return self.camera.K()

    def extrinsics(self, poses: np.ndarray, camera_z: float | np.ndarray | None = None) -> np.ndarray:
        poses = self._check_poses(poses)
        z = self.camera_z if camera_z is None else camera_z
        z = np.broadcast_to(np.asarray(z, np.float64), (len(poses),))
        return world_to_camera(poses[:, 0], poses[:, 1], z, poses[:, 2])

    @staticmethod
    def _check_poses(poses) -> np.ndarray:
        p = np.asarray(poses, dtype=np.float64)
        if p.ndim == 1 and p.shape[0] == 3:
            p = p[None]
        if p.ndim != 2 or p.shape[1] != 3:
            raise RenderError(f"poses: expected an (N, 3) array of (x, y, yaw), got shape {p.shape}")
        if not np.isfinite(p).all():
            raise RenderError("poses: non-finite values (NaN/inf) in (x, y, yaw)")
        return p

    def rays(self, poses: np.ndarray, camera_z=None) -> np.ndarray:
        """The (N, H, W, 6) float32 rays of the views (origin, direction with camera z = 1).

        With yaw only, the world direction of camera ray (a, b, 1) is
        ``a * right + b * down + forward`` = (a sin + cos, -a cos + sin, -b).
        """
        poses = self._check_poses(poses)
        n = len(poses)
        z = np.broadcast_to(np.asarray(self.camera_z if camera_z is None else camera_z, np.float64), (n,))
        H, W = self.camera.height, self.camera.width
        k = _kernels() if self.fused else None
        if k is not None:
            out = np.empty((n, H, W, 6), np.float32)
            f32 = lambda v: np.ascontiguousarray(v, np.float32)  # noqa: E731
            k.rays(f32(poses[:, 0]), f32(poses[:, 1]), f32(z), f32(np.cos(poses[:, 2])), f32(np.sin(poses[:, 2])),
                   self._ray_a, self._ray_b, out)
            return out
        c = np.cos(poses[:, 2]).astype(np.float32)[:, None, None]
        s = np.sin(poses[:, 2]).astype(np.float32)[:, None, None]
        a = self._ray_a[None, None, :]  # (1, 1, W)
        out = np.empty((n, H, W, 6), np.float32)
        out[..., 0] = poses[:, 0].astype(np.float32)[:, None, None]
        out[..., 1] = poses[:, 1].astype(np.float32)[:, None, None]
        out[..., 2] = z.astype(np.float32)[:, None, None]
        out[..., 3] = a * s + c
        out[..., 4] = c * -a + s
        out[..., 5] = -self._ray_b[None, :, None]
        return out

    # -- rendering --------------------------------------------------------------------
    def cast(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        """Bare ``cast_rays`` on prepared rays (t_hit, primitive_ids, primitive_uvs)."""
        o3c = self._o3d.core
        res = self.scene.cast_rays(o3c.Tensor.from_numpy(np.ascontiguousarray(rays)), nthreads=self.nthreads)
        return {k: res[k].numpy() for k in ("t_hit", "primitive_ids", "primitive_uvs")}

    def render(
        self,
        poses: np.ndarray,
        modalities: Iterable[str] = ("rgb", "depth", "semantic"),
        camera_z: float | np.ndarray | None = None,
        stored: bool = False,
    ) -> dict[str, np.ndarray]:
        """Render (N, 3) poses (x, y, yaw); returns {modality: (N, H, W[, 3]) array}.

        ``camera_z`` overrides the camera height (scalar or per pose; default floor_z +
        camera height). Batches of up to ``max_rays`` rays go to one ``cast_rays`` call.
        ``stored``: depth comes as uint16 millimetres (rounded half up, clipped at 65.535 m,
        0 = no hit) computed in the same pass, as the shard container stores it.
        """
        mods = tuple(modalities)
        for m in mods:
            if m not in MODALITIES:
                raise RenderError(f"modality {m!r} unknown; expected a subset of {list(MODALITIES)}")
        poses = self._check_poses(poses)
        n = len(poses)
        H, W = self.camera.height, self.camera.width
        zs = np.broadcast_to(np.asarray(self.camera_z if camera_z is None else camera_z, np.float64), (n,))
        out: dict[str, np.ndarray] = {}
        shapes = {"rgb": (n, H, W, 3), "depth": (n, H, W), "semantic": (n, H, W), "instance": (n, H, W), "room": (n, H, W)}
        dtypes = {"rgb": np.uint8, "depth": np.uint16 if stored else np.float32, "semantic": np.uint8,
                  "instance": np.int32, "room": np.int32}
        for m in mods:
            out[m] = np.empty(shapes[m], dtypes[m])
        per = max(1, self.max_rays // (H * W))
        for a in range(0, n, per):
            b = min(n, a + per)
            hit = self.cast(self.rays(poses[a:b], zs[a:b]))
            self._shade(hit, {m: out[m][a:b] for m in mods})
        return out

    def _shade(self, hit: dict[str, np.ndarray], out: dict[str, np.ndarray]) -> None:
        k = _kernels() if self.fused else None
        if k is None:
            return self._shade_numpy(hit, out)
        P = hit["t_hit"].size
        none8, none16, none32, nonef = _NO_OUTPUT

        def flat(name, dummy, channels=1):
            a = out.get(name)
            if a is None or a.dtype != dummy.dtype:
                return dummy, False
            return a.reshape(P * channels), True

        rgb, w_rgb = flat("rgb", none8, 3)
        dmm, w_dmm = flat("depth", none16)
        dfl, w_dfl = flat("depth", nonef)
        sem, w_sem = flat("semantic", none8)
        inst, w_inst = flat("instance", none32)
        room, w_room = flat("room", none32)
        k.shade(hit["t_hit"].reshape(P), hit["primitive_ids"].reshape(P), hit["primitive_uvs"].reshape(P, 2),
                np.uint32(self._n_faces), self._flat, self._flat_rgb, self._col_tab, self._cls, self._inst,
                self._room, w_rgb, rgb, w_dmm, dmm, w_dfl, dfl, w_sem, sem, w_inst, inst, w_room, room)
        for name, a in (("rgb", rgb), ("depth", dmm if w_dmm else dfl), ("semantic", sem), ("instance", inst),
                        ("room", room)):
            if name in out and not np.shares_memory(a, out[name]):
                out[name][...] = a.reshape(out[name].shape)

    def _shade_numpy(self, hit: dict[str, np.ndarray], out: dict[str, np.ndarray]) -> None:
        t = hit["t_hit"]
        # Misses carry INVALID_ID (2^32 - 1): clamping maps them onto the sentinel row.
        prim = np.minimum(hit["primitive_ids"], np.uint32(self._n_faces))
        if "depth" in out:
            d = out["depth"]
            if d.dtype == np.uint16:
                # millimetres in float32: t * 1000 + 0.5, clipped; misses (t = inf) are 0
                mm = np.multiply(t, np.float32(1000.0), dtype=np.float32)
                mm += np.float32(0.5)
                np.minimum(mm, np.float32(DEPTH_MAX_MM), out=mm)
                mm[prim == self._n_faces] = 0.0
                d[...] = mm
            else:
                d[...] = t
                d[~np.isfinite(t)] = 0.0
        if "semantic" in out:
            np.take(self._cls, prim, out=out["semantic"])
        if "instance" in out:
            np.take(self._inst, prim, out=out["instance"])
        if "room" in out:
            np.take(self._room, prim, out=out["room"])
        if "rgb" in out:
            rgb_out = out["rgb"]
            np.take(self._flat_rgb, prim, axis=0, out=rgb_out)
            if not self._all_flat:
                sel = ~np.take(self._flat, prim)
                if sel.any():
                    p = prim[sel]
                    tab = np.take(self._col_tab, p, axis=0)  # (k, 3, 3)
                    uv = hit["primitive_uvs"][sel]
                    rgb = tab[:, 0, :]
                    rgb += uv[:, 0:1] * tab[:, 1, :]
                    rgb += uv[:, 1:2] * tab[:, 2, :]
                    np.clip(rgb, 0.0, 255.0, out=rgb)
                    rgb_out[sel] = rgb.astype(np.uint8)  # truncating c + 0.5 rounds

_KERNELS: object = None
# placeholders for the outputs a call does not ask for (never written)
_NO_OUTPUT = tuple(np.zeros(1, d) for d in (np.uint8, np.uint16, np.int32, np.float32))


def _kernels():
    """The compiled rays and shading kernels (numba, one pass over the pixels), or None without
    numba. They compute exactly what the numpy code computes (tests compare the two)."""
    global _KERNELS
    if _KERNELS is None:
        try:
            _KERNELS = _compile_kernels()
        except ImportError:  # pragma: no cover - numba is a dependency
            _KERNELS = False
    return _KERNELS or None


def _compile_kernels():
    import types

    import numba as nb

    # Serial on purpose: the work after the cast is ~2% of it, and a parallel region's hand-off
    # to worker threads cost more than that on a loaded machine (measured: 6 ms per call).

    @nb.njit(cache=True, nogil=True)
    def rays(px, py, pz, c, s, a, b, out):  # pragma: no cover - compiled
        n, H, W = out.shape[0], out.shape[1], out.shape[2]
        for k in range(n * H):
            i = k // H
            r = k - i * H
            ci, si, bz = c[i], s[i], -b[r]
            for col in range(W):
                av = a[col]
                out[i, r, col, 0] = px[i]
                out[i, r, col, 1] = py[i]
                out[i, r, col, 2] = pz[i]
                out[i, r, col, 3] = av * si + ci
                out[i, r, col, 4] = ci * -av + si
                out[i, r, col, 5] = bz

    @nb.njit(cache=True, nogil=True)
    def shade(t, prim, uv, nf, flat, flat_rgb, tab, cls, inst, room, w_rgb, rgb, w_dmm, dmm, w_dfl, dfl,
              w_sem, sem, w_inst, inst_out, w_room, room_out):  # pragma: no cover - compiled
        P = t.shape[0]
        block = 4096
        for blk in range((P + block - 1) // block):
            for q in range(blk * block, min(P, (blk + 1) * block)):
                p = prim[q]
                if p > nf:
                    p = nf
                if w_dmm:
                    if p == nf:
                        dmm[q] = 0
                    else:
                        mm = t[q] * np.float32(1000.0) + np.float32(0.5)
                        if mm > np.float32(65535.0):
                            mm = np.float32(65535.0)
                        dmm[q] = np.uint16(mm)
                if w_dfl:
                    dfl[q] = np.float32(0.0) if p == nf else t[q]
                if w_sem:
                    sem[q] = cls[p]
                if w_inst:
                    inst_out[q] = inst[p]
                if w_room:
                    room_out[q] = room[p]
                if w_rgb:
                    if flat[p]:
                        for ch in range(3):
                            rgb[3 * q + ch] = flat_rgb[p, ch]
                    else:
                        u, v = uv[q, 0], uv[q, 1]
                        for ch in range(3):
                            x = tab[p, 0, ch]
                            x += u * tab[p, 1, ch]
                            x += v * tab[p, 2, ch]
                            if x < np.float32(0.0):
                                x = np.float32(0.0)
                            elif x > np.float32(255.0):
                                x = np.float32(255.0)
                            rgb[3 * q + ch] = np.uint8(x)

    return types.SimpleNamespace(rays=rays, shade=shade)


# ----------------------------------------------------------------------------------------
# Encoding for files
# ----------------------------------------------------------------------------------------


def depth_to_png(depth_m: np.ndarray) -> np.ndarray:
    """Metres (0 = no hit) -> uint16 millimetres, rounded, clipped at 65535 (65.535 m)."""
    d = np.asarray(depth_m, np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.rint(d * 1000.0), 0.0)
    return np.clip(mm, 0, DEPTH_MAX_MM).astype(np.uint16)


def png_from_depth(png: np.ndarray) -> np.ndarray:
    """uint16 millimetres -> float32 metres (0 stays 0 = no hit)."""
    return np.asarray(png, np.float32) / 1000.0


def instance_to_png(inst: np.ndarray) -> np.ndarray:
    """int32 instance ids (-1 = no hit) -> uint16 with 65535 = no hit."""
    a = np.asarray(inst)
    if a.size and a.max() >= INSTANCE_NONE_PNG:
        raise RenderError(f"instance id {int(a.max())} does not fit a uint16 PNG (max {INSTANCE_NONE_PNG - 1})")
    return np.where(a < 0, INSTANCE_NONE_PNG, a).astype(np.uint16)


def encode_for_png(modality: str, image: np.ndarray) -> np.ndarray:
    if modality == "depth":
        return depth_to_png(image)
    if modality == "instance":
        return instance_to_png(image)
    if modality == "room":
        return np.clip(image, 0, 65535).astype(np.uint16)
    return image


# ----------------------------------------------------------------------------------------
# Datasets: one shard of trajectories -> images + frames.parquet
# ----------------------------------------------------------------------------------------

SHARD_BATCH_RAYS = 1 << 16  # rays per cast_rays call when rendering a shard
STEP_COLUMNS_REQUIRED = ("path_id", "step", "x", "y", "yaw", "action")
FILE_DIRS = {"rgb": "rgb", "depth": "depth", "semantic": "semantic", "instance": "instance", "room": "room"}


@dataclass(frozen=True)
class DatasetSpec:
    """One dataset variant (config ``datasets.<name>``)."""

    name: str
    width: int = 64
    height: int = 64
    fov_deg: float = 90.0
    modalities: tuple[str, ...] = ("rgb", "depth", "semantic")
    keyframes: dict = field(default_factory=dict)
    png_compression: int = 1

    @staticmethod
    def from_config(name: str, cfg: dict) -> "DatasetSpec":
        where = f"datasets.{name}"
        if not isinstance(cfg, dict):
            raise RenderError(f"{where}: expected a mapping with width, height, fov_deg, modalities, keyframes")
        known = {"width", "height", "fov_deg", "modalities", "keyframes", "png_compression"}
        unknown = set(cfg) - known
        if unknown:
            raise RenderError(f"{where}: unknown key(s) {sorted(unknown)}; expected {sorted(known)}")
        mods = tuple(cfg.get("modalities", ("rgb", "depth", "semantic")))
        bad = [m for m in mods if m not in MODALITIES]
        if bad or not mods or len(set(mods)) != len(mods):
            raise RenderError(f"{where}.modalities = {list(mods)}: expected distinct names from {list(MODALITIES)}")
        pc = cfg.get("png_compression", 1)
        if not (isinstance(pc, int) and 0 <= pc <= 9):
            raise RenderError(f"{where}.png_compression = {pc!r}: expected an integer 0..9 (zlib level)")
        from .keyframes import KeyframeSpec

        KeyframeSpec.from_config(cfg.get("keyframes"), where + ".keyframes")
        spec = DatasetSpec(
            name=name,
            width=cfg.get("width", 64),
            height=cfg.get("height", 64),
            fov_deg=cfg.get("fov_deg", 90.0),
            modalities=mods,
            keyframes=dict(cfg.get("keyframes") or {}),
            png_compression=pc,
        )
        CameraSpec(spec.width, spec.height, spec.fov_deg, 0.0).validate(where)
        return spec

    def camera(self, camera_height: float) -> CameraSpec:
        return CameraSpec(int(self.width), int(self.height), float(self.fov_deg), float(camera_height))

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "width": int(self.width),
            "height": int(self.height),
            "fov_deg": float(self.fov_deg),
            "modalities": list(self.modalities),
            "keyframes": dict(self.keyframes),
            "png_compression": int(self.png_compression),
        }


def frame_file(modality: str, path_id: int, step: int) -> str:
    """File of one frame, relative to the shard directory."""
    return f"{FILE_DIRS[modality]}/{int(path_id):05d}_{int(step):04d}.png"


def load_steps(steps_path) -> "pd.DataFrame":  # noqa: F821
    """Read a trajectories shard, check its columns, sort by (path_id, step), add prev_action."""
    import pandas as pd

    from pathlib import Path

    steps_path = Path(steps_path)
    if not steps_path.is_file():
        raise FileNotFoundError(f"{steps_path}: trajectory shard missing (run the trajectories stage first)")
    df = pd.read_parquet(steps_path)
    missing = [c for c in STEP_COLUMNS_REQUIRED if c not in df.columns]
    if missing:
        raise RenderError(
            f"{steps_path}: column(s) {missing} missing; a trajectory shard needs {list(STEP_COLUMNS_REQUIRED)} "
            "(plus optional room, room_name, behavior, goal_x, goal_y)"
        )
    df = df.sort_values(["path_id", "step"], kind="stable").reset_index(drop=True)
    for c in ("x", "y", "yaw"):
        if not np.isfinite(df[c].to_numpy(np.float64)).all():
            bad = int(np.flatnonzero(~np.isfinite(df[c].to_numpy(np.float64)))[0])
            raise RenderError(
                f"{steps_path}: non-finite {c} at path_id {int(df.path_id[bad])} step {int(df.step[bad])}"
            )
    pid = df["path_id"].to_numpy()
    act = df["action"].to_numpy().astype(np.int16)
    prev = np.empty_like(act)
    prev[0:1] = -1
    prev[1:] = act[:-1]
    first = np.ones(len(df), bool)
    first[1:] = pid[1:] != pid[:-1]
    prev[first] = -1
    df["prev_action"] = prev.astype(np.int8)
    if "goal_x" not in df.columns or "goal_y" not in df.columns:
        last = df.groupby("path_id", sort=False)[["x", "y"]].transform("last")
        df["goal_x"] = last["x"].to_numpy()
        df["goal_y"] = last["y"].to_numpy()
    if "room" not in df.columns:
        df["room"] = np.int32(0)
    for c in ("room_name", "behavior"):
        df[c] = df[c].fillna("").astype(str) if c in df.columns else ""
    return df


def keyframe_mask(df, spec) -> np.ndarray:
    """Keyframe mask over a sorted steps table (all paths)."""
    from .keyframes import select_keyframes

    keep = np.zeros(len(df), bool)
    pid = df["path_id"].to_numpy()
    bounds = np.flatnonzero(np.r_[True, pid[1:] != pid[:-1], True])
    has_beh = "behavior" in df.columns and (df["behavior"].astype(str) != "").any()
    x, y, yaw, act = (df[c].to_numpy() for c in ("x", "y", "yaw", "action"))
    beh = df["behavior"].astype(str).to_numpy() if has_beh else None
    for a, b in zip(bounds[:-1], bounds[1:]):
        keep[a:b] = select_keyframes(x[a:b], y[a:b], yaw[a:b], act[a:b], spec, None if beh is None else beh[a:b])
    return keep


class _Progress:
    def __init__(self, total: int, log, label: str, every_s: float = 10.0) -> None:
        import sys
        import time

        self.total, self.log, self.label, self.every_s = total, log, label, every_s
        self.t0 = self.last = time.perf_counter()
        self.done = 0
        self._time = time.perf_counter
        self.bar = None
        if sys.stderr.isatty():
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, desc=label, unit="frame")
            except Exception:  # pragma: no cover
                self.bar = None

    def update(self, k: int) -> None:
        self.done += k
        if self.bar is not None:
            self.bar.update(k)
        now = self._time()
        if self.log is not None and now - self.last >= self.every_s:
            self.last = now
            self.log.info("%s: %d/%d frames, %.1f frames/s", self.label, self.done, self.total, self.fps())

    def fps(self) -> float:
        dt = self._time() - self.t0
        return self.done / dt if dt > 0 else float("nan")

    def close(self) -> float:
        if self.bar is not None:
            self.bar.close()
        return self._time() - self.t0


@dataclass
class FrameSelection:
    """The keyframes of one shard: the sorted steps table, the kept rows, their poses and [R|t]."""

    steps: "pd.DataFrame"  # noqa: F821
    frames: "pd.DataFrame"  # noqa: F821
    poses: np.ndarray  # (n, 3) x, y, yaw
    camera_z: float
    world_to_camera: np.ndarray  # (n, 3, 4)

    def __len__(self) -> int:
        return len(self.frames)


def select_frames(steps_path, dataset: "DatasetSpec", camera_z: float) -> FrameSelection:
    """Read a trajectory shard and keep its keyframes (``datasets.<name>.keyframes``)."""
    from .keyframes import KeyframeSpec

    kspec = KeyframeSpec.from_config(dataset.keyframes, f"datasets.{dataset.name}.keyframes")
    df = load_steps(steps_path)
    keep = keyframe_mask(df, kspec) if len(df) else np.zeros(0, bool)
    fr = df.loc[keep].reset_index(drop=True)
    n = len(fr)
    poses = fr[["x", "y", "yaw"]].to_numpy(np.float64)
    Rt = world_to_camera(poses[:, 0], poses[:, 1], np.full(n, camera_z), poses[:, 2]) if n else np.zeros((0, 3, 4))
    return FrameSelection(df, fr, poses, float(camera_z), Rt)


def frames_table(sel: FrameSelection, cam: CameraSpec, area: str, shard: str) -> "pa.Table":  # noqa: F821
    """One row per frame: where it was taken, the expert's labels, K and [R|t]; ``frame`` is the
    frame's index in the container's arrays."""
    import pyarrow as pa

    fr, poses, n = sel.frames, sel.poses, len(sel)
    cols = {
        "area": pa.array([area] * n, pa.string()),
        "shard": pa.array([str(shard)] * n, pa.string()),
        "frame": pa.array(np.arange(n, dtype=np.int32)),
        "path_id": pa.array(fr["path_id"].to_numpy().astype(np.int32)),
        "step": pa.array(fr["step"].to_numpy().astype(np.int32)),
        "x": pa.array(poses[:, 0]),
        "y": pa.array(poses[:, 1]),
        "yaw": pa.array(poses[:, 2]),
        "camera_z": pa.array(np.full(n, sel.camera_z)),
        "action": pa.array(fr["action"].to_numpy().astype(np.int8)),
        "prev_action": pa.array(fr["prev_action"].to_numpy().astype(np.int8)),
        "behavior": pa.array(fr["behavior"].astype(str).tolist(), pa.string()),
        "room": pa.array(fr["room"].to_numpy().astype(np.int32)),
        "room_name": pa.array(fr["room_name"].astype(str).tolist(), pa.string()),
        "goal_x": pa.array(fr["goal_x"].to_numpy(np.float64)),
        "goal_y": pa.array(fr["goal_y"].to_numpy(np.float64)),
    }
    for k in ("fx", "fy", "cx", "cy"):
        cols[k] = pa.array(np.full(n, getattr(cam, k)))
    cols["world_to_camera"] = pa.array(list(sel.world_to_camera.reshape(n, 12)), pa.list_(pa.float64(), 12))
    return pa.table(cols)


def render_shard(
    steps_path,
    mesh_ply,
    mesh_labels,
    floorplan_dir,
    out_dir,
    dataset: DatasetSpec,
    camera_height: float = 0.8,
    nthreads: int = 1,
    area: str | None = None,
    shard: str | None = None,
    log=None,
    mesh: LabelledMesh | None = None,
    frames_name: str = "frames.parquet",
    container_name: str = CONTAINER_NAME,
    writer_threads: int | None = None,
) -> dict:
    """Render the keyframes of one trajectory shard into ``out_dir``: the container
    (``frames.zarr.zip``, see :mod:`indoornav.data.container`), then ``frames.parquet``.

    ``floorplan_dir`` gives the floor height (``FloorPlan.meta['floor_z']``); the camera is
    ``camera_height`` above it. Embree casts with ``nthreads``; the writer compresses on
    ``writer_threads`` (default 1). Returns a summary (frames, seconds, frames per second, bytes).
    """
    import shutil
    from pathlib import Path

    from .data.container import ShardWriter, modality_specs
    from .floorplan import FloorPlan
    from .artifacts import sha256_file, sha256_files, versions, write_parquet_atomic
    from .mesh import load_mesh

    steps_path, out_dir = Path(steps_path), Path(out_dir)
    area = area or steps_path.parent.name
    shard = shard or steps_path.stem
    plan = FloorPlan.load(floorplan_dir)
    if "floor_z" not in plan.meta:
        raise RenderError(f"{floorplan_dir}/floorplan.yaml: key indoornav.floor_z missing (rebuild the floor plan)")
    floor_z = float(plan.meta["floor_z"])
    cam = dataset.camera(camera_height)
    cam.validate(f"datasets.{dataset.name}")
    camera_z = floor_z + float(camera_height)
    sel = select_frames(steps_path, dataset, camera_z)
    n = len(sel)
    if mesh is None:
        mesh = load_mesh(mesh_ply, mesh_labels)
    # PNG folders of the earlier layout and temporaries of a killed job must not linger.
    for d in FILE_DIRS.values():
        shutil.rmtree(out_dir / d, ignore_errors=True)
    for tmp in out_dir.glob(f".{container_name}.*.tmp") if out_dir.is_dir() else ():
        tmp.unlink(missing_ok=True)
    label = f"render {dataset.name}/{area}/{shard}"
    nthreads = int(nthreads) if int(nthreads) > 0 else (os.cpu_count() or 1)
    if log is not None:
        log.info("%s: %d keyframes of %d steps (%d paths), %dx%d, modalities %s, nthreads %d",
                 label, n, len(sel.steps), sel.steps["path_id"].nunique() if len(sel.steps) else 0, cam.width,
                 cam.height, ",".join(dataset.modalities), nthreads)
    meta = {
        "dataset": dataset.to_dict(),
        "camera": {"width": cam.width, "height": cam.height, "fov_deg": cam.fov_deg, "camera_height": cam.height_m,
                   "floor_z": floor_z, "camera_z": camera_z,
                   "K": cam.K().tolist(), "convention": "OpenCV: x right, y down, z forward; p_cam = R p_world + t; "
                   "world_to_camera = [R|t] row-major; integer pixel coords at pixel centres"},
        "container": container_name,
        "stored": {m: STORED[m][3] for m in dataset.modalities},
        "area": area,
        "shard": str(shard),
        "mesh_sha256": sha256_files([mesh_ply, mesh_labels]) if mesh_ply is not None else None,
        "steps_sha256": sha256_file(steps_path),
        "n_steps": int(len(sel.steps)),
        "n_frames": int(n),
        "versions": versions(),
    }
    renderer = Renderer(mesh, cam, nthreads=nthreads, floor_z=floor_z)
    specs = modality_specs(dataset.modalities, cam.height, cam.width)
    per = max(1, int(SHARD_BATCH_RAYS) // (cam.width * cam.height))
    prog = _Progress(n, log, label)
    threads = 1 if writer_threads is None else int(writer_threads)
    with ShardWriter(out_dir / container_name, specs, n, threads=threads, attributes=meta) as writer:
        for a in range(0, n, per):
            b = min(n, a + per)
            writer.write(renderer.render(sel.poses[a:b], dataset.modalities, stored=True))
            prog.update(b - a)
    seconds = prog.close()
    write_parquet_atomic(frames_table(sel, cam, area, str(shard)), out_dir / frames_name, metadata=meta)
    fps = n / seconds if seconds > 0 else float("nan")
    if log is not None:
        log.info("%s: done, %d frames in %.2f s, %.1f frames/s, %.0f bytes per frame", label, n, seconds, fps,
                 writer.stored_bytes / max(1, n))
    return {"frames": n, "steps": int(len(sel.steps)), "seconds": seconds, "fps": fps,
            "bytes": int((out_dir / container_name).stat().st_size)}


# ----------------------------------------------------------------------------------------
# Pictures and summaries
# ----------------------------------------------------------------------------------------


def colorize_depth(depth_m: np.ndarray, max_depth: float = 10.0) -> np.ndarray:
    """Depth (metres, 0 = no hit) as RGB with OpenCV's TURBO map; no hit is black."""
    import cv2

    d = np.asarray(depth_m, np.float32)
    u8 = np.clip(d / max_depth * 255.0, 0, 255).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)[..., ::-1].copy()
    rgb[d <= 0] = 0
    return rgb


def colorize_semantic(sem: np.ndarray) -> np.ndarray:
    """Class ids as RGB with :data:`indoornav.classes.CLASS_COLORS`; 255 (no hit) is black."""
    from .classes import CLASS_COLORS

    pal = np.zeros((256, 3), np.uint8)
    pal[: len(CLASS_COLORS)] = np.array(CLASS_COLORS, np.uint8)
    return pal[np.asarray(sem, np.uint8)]


_ACTION_SHORT = {0: "STOP", 1: "FORWARD", 2: "LEFT", 3: "RIGHT"}


def frame_strip(
    shard_dir,
    path_id: int | None = None,
    n: int = 8,
    modalities: Sequence[str] = ("rgb", "depth", "semantic"),
    which: str = "path",
    scale: int = 2,
    max_depth: float = 10.0,
    caption: bool = True,
) -> np.ndarray:
    """One RGB picture of frames of a path: a row per modality, ``n`` frames left to right.

    ``which="path"``: frames evenly spread over the whole path (the paper's Figure 7);
    ``which="turn"``: the initial turn in place (Figure 6). ``path_id`` None picks the shard's
    longest path (by frames). With ``caption`` each column is headed by its step and action.
    """
    from pathlib import Path

    from .data import open_shard

    shard_dir = Path(shard_dir)
    with open_shard(shard_dir / "frames.parquet") as sh:
        return _frame_strip(sh, shard_dir, path_id, n, modalities, which, scale, max_depth, caption)


def _frame_strip(sh, shard_dir, path_id, n, modalities, which, scale, max_depth, caption) -> np.ndarray:
    import cv2

    df = sh.frames
    if len(df) == 0:
        raise RenderError(f"{shard_dir}/frames.parquet: no frames to draw")
    mods = [m for m in modalities if m in sh.modalities]
    if not mods:
        raise RenderError(f"{shard_dir}/frames.parquet: none of the modalities {list(modalities)} were rendered")
    if path_id is None:
        counts = df.groupby("path_id").size()
        path_id = int(counts.idxmax())
    g = df[df.path_id == path_id].sort_values("step").reset_index(drop=True)
    if len(g) == 0:
        raise RenderError(f"{shard_dir}/frames.parquet: no frames of path_id {path_id}")
    if which == "turn":
        t = int((g["behavior"].astype(str) == "turn_in_place").cumprod().sum())
        g = g.iloc[: max(1, t + 1)]
    elif which != "path":
        raise RenderError(f"frame_strip: which = {which!r}; expected 'path' or 'turn'")
    idx = np.unique(np.linspace(0, len(g) - 1, num=min(n, len(g))).round().astype(int))
    rows = []
    for m in mods:
        tiles = []
        imgs = sh.read(m, g["frame"].to_numpy()[idx])
        for j, i in enumerate(idx):
            img = imgs[j]
            if m == "depth":
                img = colorize_depth(png_from_depth(img), max_depth)
            elif m == "semantic":
                img = colorize_semantic(img)
            elif m in ("instance", "room"):
                img = colorize_semantic((img.astype(np.int64) * 37 % 251).astype(np.uint8))
            img = cv2.resize(img, (img.shape[1] * scale, img.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
            if m == mods[0] and caption:
                a = int(g.loc[i, "action"])
                label = f"{int(g.loc[i, 'step'])}: {_ACTION_SHORT.get(a, str(a))}"
                bar = np.full((16, img.shape[1], 3), 255, np.uint8)
                fs = min(0.4, 0.4 * img.shape[1] / 128)
                cv2.putText(bar, label, (2, 12), cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 1, cv2.LINE_AA)
                img = np.concatenate([bar, img], axis=0)
            tiles.append(np.pad(img, ((2, 2), (2, 2), (0, 0)), constant_values=255))
        rows.append(np.concatenate(tiles, axis=1))
    return np.concatenate(rows, axis=0)


def save_frame_strip(shard_dir, out_path, **kw) -> None:
    from .artifacts import write_png_atomic

    write_png_atomic(out_path, frame_strip(shard_dir, **kw))


def summarize_renders(frames_paths: Sequence, out_json, dataset: str | None = None) -> dict:
    """Frames per area and shard of one dataset, with the camera; written as JSON (deterministic)."""
    from pathlib import Path

    import pyarrow.parquet as pq

    from .artifacts import read_parquet_metadata, write_json_atomic

    per_area: dict[str, dict] = {}
    camera = None
    for p in sorted(str(p) for p in frames_paths):
        p = Path(p)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: frames index missing (run the render rule for this shard)")
        meta = read_parquet_metadata(p)
        t = pq.read_table(p, columns=["path_id"])
        a = per_area.setdefault(str(meta.get("area", p.parent.parent.name)), {"frames": 0, "paths": 0, "shards": {}})
        n_paths = len(set(t.column("path_id").to_pylist()))
        a["frames"] += t.num_rows
        a["paths"] += n_paths
        a["shards"][str(meta.get("shard", p.parent.name))] = {"frames": t.num_rows, "paths": n_paths,
                                                             "steps": meta.get("n_steps")}
        camera = camera or meta.get("camera")
    out = {
        "dataset": dataset,
        "frames": sum(a["frames"] for a in per_area.values()),
        "areas": per_area,
        "camera": camera,
    }
    write_json_atomic(out_json, out)
    return out
