"""What a rendered scene is made of: analytic primitives, the light, the background, and the camera.

A scene is a table of primitives (`Primitives.arrays()`, one row per primitive) plus an `Environment`
(light, and what rays hit when no primitive does). Cameras are pinhole (`intrinsics`) with
camera-to-world poses in the OpenCV convention (x right, y down, z forward; `look_pose`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bss.data.synthetic import fpmath
from bss.data.classes import CLASSES, VOID

# primitive kinds (the `kind` column)
BOX, CYL, SPHERE, PLANE = 0, 1, 2, 3
PRIMITIVE_COLUMNS = ("kind", "center", "size", "yaw", "cls", "mat", "col", "col2", "param", "seed")

# people, outdoors and in
CLOTHES = ((0.8, 0.1, 0.1), (0.1, 0.1, 0.5), (0.2, 0.2, 0.2), (0.9, 0.85, 0.7), (0.1, 0.5, 0.6),
           (0.6, 0.2, 0.6), (0.95, 0.6, 0.1))
SKIN = ((0.9, 0.72, 0.6), (0.6, 0.42, 0.3), (0.4, 0.28, 0.2))


def class_id(world: str, name: str) -> int:
    """Label of class `name` in `world`'s class list; VOID where that dataset has no such class."""
    names = CLASSES[world]
    return names.index(name) if name in names else VOID


class Primitives:
    """Builder of a scene's primitives; `arrays()` packs them for the renderer.

    A row: kind, centre (3,) metres, half-size (3,) metres, yaw about +z (radians), class label, material
    id (bss.data.synthetic.materials), colour (3,) and second colour (3,) in [0, 1], the material's
    parameter and its texture seed.
    """

    def __init__(self):
        self.rows = []

    def add(self, kind, center, size, yaw, cls, mat, col, col2=None, param=1.0, seed=0):
        col = np.minimum(np.maximum(np.asarray(col, np.float32), 0), 1)
        col2 = col * 0.5 if col2 is None else np.minimum(np.maximum(np.asarray(col2, np.float32), 0), 1)
        self.rows.append((kind, np.asarray(center, np.float64), np.asarray(size, np.float64), float(yaw),
                          int(cls), int(mat), col, col2, float(param), int(seed) & 0x7FFFFFFF))

    def box(self, center, half, cls, mat, col, yaw=0.0, **kw):
        self.add(BOX, center, half, yaw, cls, mat, col, **kw)

    def cyl(self, base, radius, height, cls, mat, col, **kw):
        """Vertical cylinder standing on `base` (x, y, z0)."""
        c = (base[0], base[1], base[2] + height / 2)
        self.add(CYL, c, (radius, radius, height / 2), 0.0, cls, mat, col, **kw)

    def sphere(self, center, radius, cls, mat, col, **kw):
        self.add(SPHERE, center, (radius, radius, radius), 0.0, cls, mat, col, **kw)

    def plane(self, cls, mat, col, **kw):
        """A pseudo-object for ground or room-shell pixels (its texture is in world coordinates)."""
        self.add(PLANE, (0, 0, 0), (0, 0, 0), 0.0, cls, mat, col, **kw)

    def arrays(self) -> dict:
        """Column name -> array over the N rows: center, size (N, 3) float64; col, col2 (N, 3) float32."""
        cols = list(zip(*self.rows)) if self.rows else [[]] * len(PRIMITIVE_COLUMNS)
        out = {n: np.asarray(c) for n, c in zip(PRIMITIVE_COLUMNS, cols)}
        out["center"] = out["center"].reshape(-1, 3)
        out["size"] = out["size"].reshape(-1, 3)
        out["col"] = out["col"].reshape(-1, 3).astype(np.float32)
        out["col2"] = out["col2"].reshape(-1, 3).astype(np.float32)
        return out


@dataclass(frozen=True)
class Light:
    """A directional light (the sun, or a window) with ambient fill: ambient + (1 - ambient) max(0, n.l) tint."""

    direction: tuple  # towards the light, world frame
    ambient: float
    tint: tuple  # multiplies the lit colour


@dataclass(frozen=True, eq=False)
class Environment:
    """What rays hit when no primitive does: ground plane + sky (outdoor) or a room shell (indoor)."""

    light: Light
    sky: dict | None = None  # top, horizon (RGB), clouds (amount), cls (label); None indoors
    road: object = None  # outdoor.RoadLayout: which ground primitive (road, sidewalk, grass) each point is
    room: dict | None = None  # lo, hi (3,) corners of the room box; None outdoors
    ids: tuple | None = None  # primitive rows of the six room faces: -x, +x, -y, +y, floor, ceiling


def look_pose(pos, yaw, pitch, roll) -> np.ndarray:
    """Camera-to-world (4, 4): forward at heading `yaw` (from +y towards +x), `pitch` > 0 looks down."""
    sy, cy = fpmath.sincos(yaw)
    fwd = np.array([sy, cy, 0.0])
    right = np.array([cy, -sy, 0.0])
    down = np.array([0.0, 0.0, -1.0])
    R = np.stack([right, down, fwd], 1)  # columns: camera x, y, z in world
    sp, cp = fpmath.sincos(pitch)
    pitch_m = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])  # about camera x: optical axis tilts towards down
    sr, cr = fpmath.sincos(roll)
    roll_m = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = fpmath.matmul3(R, pitch_m, roll_m)
    T[:3, 3] = pos
    return T


def intrinsics(height: int, width: int, hfov_deg: float) -> np.ndarray:
    """Pinhole K (3, 3) with square pixels and the principal point at the image centre."""
    f = 0.5 * width / fpmath.tan(hfov_deg * fpmath.PI / 360)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], np.float64)
