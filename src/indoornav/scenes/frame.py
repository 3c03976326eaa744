"""The area origin: large (georeferenced) coordinates re-centred before they become float32.

Points and meshes are stored as float32 (``points.parquet``, ``mesh.ply``): at 5e6 m a float32
step is 0.5 m. Each area therefore has an origin ``(ox, oy, oz)``, stored in the metadata
(``points.parquet``: ``world_origin``; ``floorplan.yaml``: ``indoornav.world_origin``), and
every stored coordinate is ``world - origin``, computed in float64 from the source values.

The origin is zero on an axis whose coordinates stay within ``LARGE`` (10 km: a float32 step
is then under a millimetre), so areas in a local frame (S3DIS, the synthetic floors) keep
their coordinates exactly; otherwise it is the area's middle rounded to ``STEP`` (1 km), so a
copy of an area shifted by whole kilometres gets the same local coordinates, hence the same
floor plan, trajectories and renders.
"""

from __future__ import annotations

import numpy as np

LARGE = 1.0e4
STEP = 1000.0


def choose_origin(lo, hi) -> tuple[float, float, float]:
    """The origin for coordinates spanning ``lo`` .. ``hi`` (per axis, float64)."""
    out = []
    for a, b in zip(np.asarray(lo, np.float64).ravel(), np.asarray(hi, np.float64).ravel()):
        if not (np.isfinite(a) and np.isfinite(b)) or max(abs(a), abs(b)) < LARGE:
            out.append(0.0)
        else:
            out.append(float(np.round((a + b) / 2.0 / STEP) * STEP))
    return tuple(out)  # type: ignore[return-value]


def origin_of(xyz: np.ndarray) -> tuple[float, float, float]:
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    if len(xyz) == 0:
        return (0.0, 0.0, 0.0)
    return choose_origin(xyz.min(axis=0), xyz.max(axis=0))


def is_zero(origin) -> bool:
    return origin is None or not any(float(v) for v in origin)


def check_local(xyz_local: np.ndarray, origin, where: str) -> None:
    """Local coordinates must stay within LARGE of the origin (areas up to about 10 km)."""
    a = np.abs(np.asarray(xyz_local))
    if a.size and float(a.max()) >= LARGE:
        raise ValueError(
            f"{where}: coordinates reach {float(a.max()):,.1f} m from the area origin {list(origin)}; an area "
            f"must fit within {LARGE:,.0f} m of its origin for millimetre precision in float32. Split it into areas"
        )
