"""A numpy ray caster over analytic primitives: oriented boxes, vertical cylinders, spheres, the ground
plane and room shells (bss.data.synthetic.scene), then shading (bss.data.synthetic.materials).

Everything is vectorised per primitive over the pixels of its screen-space bounding box, nearest first,
so that a z-buffer test rejects most hidden primitives before any ray is intersected with them.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from bss.data.classes import VOID
from bss.data.synthetic import fpmath
from bss.data.synthetic.camera import quantise
from bss.data.synthetic.materials import shade
from bss.data.synthetic.noise import value_noise
from bss.data.synthetic.scene import BOX, CYL, PLANE, Environment

NEAR = 0.05  # metres: nearer hits are ignored (the camera never stands inside an object)

# the 12 edges of a box, as pairs of corner indices (corners differing in one coordinate)
_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1])
_CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], np.float64)  # (8, 3)


def _hit_box(oc, d, half, yaw):
    """Ray/oriented-box slab test for rays d (..., 3) from oc = origin - centre -> (t, normal), t = inf on a miss.

    Written per axis on (h, w) planes: reductions over a length-3 last axis are slow in numpy.
    """
    s64, c64 = fpmath.sincos(yaw)
    c, s = np.float32(c64), np.float32(s64)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    ol = (c64 * oc[0] + s64 * oc[1], c64 * oc[1] - s64 * oc[0], oc[2])  # the origin in the box frame
    dls = (c * dx + s * dy, c * dy - s * dx, dz)  # world -> box frame (rotation by -yaw)
    tmin = tmax = None
    enter = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            inv = np.float32(1.0) / dls[k]
            t1 = (np.float32(-half[k] - ol[k])) * inv
            t2 = (np.float32(half[k] - ol[k])) * inv
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            enter.append(lo)
            tmin = lo if tmin is None else np.maximum(tmin, lo)
            tmax = hi if tmax is None else np.minimum(tmax, hi)
    t = np.where((tmax >= tmin) & (tmin > NEAR), tmin, np.float32(np.inf))
    # the entering face is the slab entered last; its normal opposes the ray
    nl = [(enter[k] == tmin) * -np.sign(dls[k]) for k in range(3)]
    n = np.empty(d.shape, np.float32)
    n[..., 0] = c * nl[0] - s * nl[1]
    n[..., 1] = s * nl[0] + c * nl[1]
    n[..., 2] = nl[2]
    return t, n


def _hit_cyl(oc, d, half):
    """Ray/vertical-cylinder test (side and the cap facing the camera)."""
    r, hz = np.float32(half[0]), np.float32(half[2])
    ox, oy, oz = (np.float32(v) for v in oc)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    a = dx * dx + dy * dy
    b = 2 * (ox * dx + oy * dy)
    c = ox * ox + oy * oy - r * r
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        side = (disc > 0) & (ts > NEAR) & (np.abs(oz + ts * dz) <= hz)
        zcap = hz if oz > 0 else -hz
        tc = (zcap - oz) / dz
        px, py = ox + tc * dx, oy + tc * dy
        cap = (tc > NEAR) & (px * px + py * py <= r * r)
    use_cap = cap & ~(side & (ts <= tc))
    t = np.where(use_cap, tc, np.where(side, ts, np.float32(np.inf)))
    n = np.zeros_like(d)
    n[..., 0] = np.where(use_cap, 0, (ox + ts * dx) / r)
    n[..., 1] = np.where(use_cap, 0, (oy + ts * dy) / r)
    n[..., 2] = np.where(use_cap, np.sign(zcap), 0)
    return t, n


def _hit_sphere(oc, d, radius):
    """Ray/sphere test for rays d (..., 3) from oc = origin - centre -> (t, normal)."""
    oc = oc.astype(np.float32)
    a = fpmath.dot3(d, d)
    b = 2 * fpmath.dot3(d, oc)
    c = np.float32(fpmath.dot3(oc, oc) - radius * radius)
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    t = np.where((disc > 0) & (t > NEAR), t, np.float32(np.inf))
    n = (oc + np.where(np.isfinite(t), t, 0)[..., None] * d) / np.float32(radius)
    return t, n


@functools.lru_cache(maxsize=16)
def _camera_rays(height, width, k_flat) -> np.ndarray:
    """Rays K^-1 (u, v, 1) of every pixel (H, W, 3) in the camera frame: z = 1, so t is the depth."""
    fx, skew, cx, _, fy, cy = k_flat[:6]
    if skew != 0:
        raise ValueError(f"the renderer's intrinsics have no skew, got K[0, 1] = {skew}")
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], -1).astype(np.float32)


@dataclass(frozen=True)
class _View:
    """One camera: origin (3,) float64 and rotation R (3, 3) camera-to-world, K (3, 3), world rays (H, W, 3)."""

    origin: np.ndarray
    rotation: np.ndarray
    K: np.ndarray
    rays: np.ndarray

    @property
    def height(self) -> int:
        return self.rays.shape[0]

    @property
    def width(self) -> int:
        return self.rays.shape[1]


@dataclass(frozen=True)
class _HitBuffer:
    """Nearest hit so far per pixel: depth (inf = none), primitive row (-1 = none), world normal (..., 3)."""

    depth: np.ndarray
    prim: np.ndarray
    normal: np.ndarray

    @classmethod
    def empty(cls, height: int, width: int) -> "_HitBuffer":
        return cls(np.full((height, width), np.inf, np.float32), np.full((height, width), -1, np.int64),
                   np.zeros((height, width, 3), np.float32))

    def flat(self) -> "_HitBuffer":
        """The same buffers as one row of pixels (views: writes go through)."""
        return _HitBuffer(self.depth.reshape(-1), self.prim.reshape(-1), self.normal.reshape(-1, 3))


def render(prims: dict, env: Environment, K: np.ndarray, c2w: np.ndarray, height: int, width: int):
    """Ray-cast one view -> (rgb (H, W, 3) uint8, depth (H, W) float32 metres, 0 = sky, labels (H, W) uint8):
    `render_radiance`'s view stored as a perfect camera would (no camera effects, bss.data.synthetic.camera)."""
    radiance, depth, labels = render_radiance(prims, env, K, c2w, height, width)
    return quantise(radiance), depth, labels


def render_radiance(prims: dict, env: Environment, K: np.ndarray, c2w: np.ndarray, height: int, width: int):
    """Ray-cast one view -> (radiance (H, W, 3) float32, about [0, 1], depth (H, W) float32 metres, 0 = sky,
    labels (H, W) uint8).

    Depth is the camera-z distance (what depth sensors and the projection of eq. (1) use).
    """
    R, o = c2w[:3, :3], c2w[:3, 3].astype(np.float64)
    d = fpmath.rotate(_camera_rays(height, width, tuple(np.asarray(K, np.float64).ravel())), R)
    buf = _HitBuffer.empty(height, width)
    solid = np.nonzero(prims["kind"] != PLANE)[0]
    if len(solid):
        _draw_solids(prims, solid, _View(o, R, K, d), buf)
    d, buf = d.reshape(-1, 3), buf.flat()
    _draw_env(env, o, d, buf)

    hit = buf.prim >= 0
    n_pix = height * width
    rgb = np.zeros((n_pix, 3), np.float32)
    labels = np.full(n_pix, VOID, np.uint8)
    if hit.any():
        idx = np.nonzero(hit)[0]
        p = o + buf.depth[idx, None].astype(np.float64) * d[idx]
        rgb[idx] = shade(prims, env, buf.prim[idx], p, buf.normal[idx], d[idx], buf.depth[idx], K[0, 0])
        labels[idx] = prims["cls"][buf.prim[idx]]
    if env.sky is not None:
        miss = ~hit
        rgb[miss] = _sky(env.sky, d[miss])
        labels[miss] = env.sky["cls"]
    depth = np.where(hit, buf.depth, 0.0).astype(np.float32)
    return rgb.reshape(height, width, 3), depth.reshape(height, width), labels.reshape(height, width)


def _screen_boxes(prims, solid, view: _View):
    """Corners of each solid's bounding box in the camera frame (N, 8, 3) and its pixel box (N, 4) int64
    (u0, u1, v0, v1, half-open), valid for the solids with all corners in front of the camera."""
    c, s, yaw = prims["center"][solid], prims["size"][solid], prims["yaw"][solid]
    K, W, H = view.K, view.width, view.height
    sy, cy = fpmath.sincos(yaw)
    local = _CORNERS[None] * s[:, None]  # (N, 8, 3)
    world = np.stack([cy[:, None] * local[..., 0] - sy[:, None] * local[..., 1],
                      sy[:, None] * local[..., 0] + cy[:, None] * local[..., 1], local[..., 2]], -1) + c[:, None]
    cam = fpmath.rotate(world - view.origin, view.rotation.T)  # world -> camera: R^T (p - o)
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uu = K[0, 0] * cam[..., 0] / z + K[0, 2]
        vv = K[1, 1] * cam[..., 1] / z + K[1, 2]
    box = np.stack([np.floor(uu.min(1)), np.ceil(uu.max(1)) + 1, np.floor(vv.min(1)), np.ceil(vv.max(1)) + 1], 1)
    box = np.nan_to_num(box, nan=0.0, posinf=1e6, neginf=-1e6)
    lim = np.array([W, W, H, H], np.float64)
    return cam, np.clip(box, 0, lim).astype(np.int64)


def _clipped_box(cam, front, view: _View):
    """Pixel box (u0, u1, v0, v1) of a box straddling the near plane: its edges clipped there, so that
    objects beside the camera keep a tight box. cam: (8, 3) corners in the camera frame; front: (8,) bool."""
    K, W, H = view.K, view.width, view.height
    a, b = cam[_EDGES[:, 0]], cam[_EDGES[:, 1]]
    cross = (a[:, 2] > NEAR) != (b[:, 2] > NEAR)
    w = (NEAR - a[cross, 2]) / (b[cross, 2] - a[cross, 2])
    pts = np.concatenate([cam[front], a[cross] + w[:, None] * (b[cross] - a[cross])])
    zc = np.maximum(pts[:, 2], NEAR)
    us = K[0, 0] * pts[:, 0] / zc + K[0, 2]
    vs = K[1, 1] * pts[:, 1] / zc + K[1, 2]
    u0, u1 = max(math.floor(max(us.min(), -1.0)), 0), min(math.ceil(min(us.max(), W + 1.0)) + 1, W)
    v0, v1 = max(math.floor(max(vs.min(), -1.0)), 0), min(math.ceil(min(vs.max(), H + 1.0)) + 1, H)
    return u0, u1, v0, v1


def _draw_solids(prims, solid, view: _View, buf: _HitBuffer):
    """Intersect each primitive only with the rays inside its projected bounding box (views, no copies)."""
    c, s, yaw = prims["center"][solid], prims["size"][solid], prims["yaw"][solid]
    cam, box = _screen_boxes(prims, solid, view)
    front = cam[..., 2] > NEAR
    n_front = front.sum(1)
    dists = fpmath.norm3(c - view.origin)
    radius = fpmath.norm3(s)
    order = np.argsort(dists, kind="stable")  # near first: far objects then mostly fail the depth test
    order = order[n_front[order] > 0]
    kinds = prims["kind"]
    for j in order:
        u0, u1, v0, v1 = box[j] if n_front[j] == 8 else _clipped_box(cam[j], front[j], view)
        if u0 >= u1 or v0 >= v1:
            continue
        tb = buf.depth[v0:v1, u0:u1]
        if dists[j] - radius[j] > tb.max():
            continue  # hidden: everything in its box is already nearer
        i = solid[j]
        dd = view.rays[v0:v1, u0:u1]
        oc = view.origin - c[j]
        if kinds[i] == BOX:
            t, n = _hit_box(oc, dd, s[j], yaw[j])
        elif kinds[i] == CYL:
            t, n = _hit_cyl(oc, dd, s[j])
        else:
            t, n = _hit_sphere(oc, dd, s[j][0])
        closer = t < tb
        if closer.any():
            tb[closer] = t[closer]
            buf.prim[v0:v1, u0:u1][closer] = i
            buf.normal[v0:v1, u0:u1][closer] = n[closer]


def _draw_env(env: Environment, o, d, buf: _HitBuffer):
    """Room shell (exit point of the room box) or ground plane, behind everything already drawn.

    o: (3,) camera origin; d: (P, 3) world rays; buf: flat (P,) buffers.
    """
    if env.room is not None:
        lo, hi = np.asarray(env.room["lo"]), np.asarray(env.room["hi"])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        tfar3 = np.maximum(t1, t2)
        axis = np.argmin(tfar3, axis=1)
        rows = np.arange(len(d))
        t = tfar3[rows, axis].astype(np.float32)
        sign = np.sign(d[rows, axis])
        wall = axis * 2 + (sign > 0)  # 0 -x, 1 +x, 2 -y, 3 +y, 4 floor, 5 ceiling
        closer = t < buf.depth
        buf.depth[closer] = t[closer]
        buf.prim[closer] = np.asarray(env.ids)[wall[closer]]
        n = np.zeros_like(d)
        n[rows, axis] = -sign
        buf.normal[closer] = n[closer]
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-o[2] / d[:, 2]).astype(np.float32)
        ok = (d[:, 2] < 0) & (t < buf.depth) & (t < 1e4)
        p = o[:2] + t[ok, None].astype(np.float64) * d[ok, :2]
        buf.depth[ok] = t[ok]
        buf.prim[ok] = env.road.region_ids(p)
        buf.normal[ok] = (0.0, 0.0, 1.0)


def _sky(sky: dict, d):
    """Sky colour (P, 3) of world rays d (P, 3): a gradient to the zenith and clouds."""
    dn = d / fpmath.norm3(d)[:, None]
    e = np.clip(dn[:, 2], 0, 1)[:, None]
    top, horizon = np.asarray(sky["top"], np.float32), np.asarray(sky["horizon"], np.float32)
    col = horizon + (top - horizon) * np.sqrt(e)
    # clouds on the direction sphere: a function of direction only, so consistent under any translation
    cl = value_noise(dn[:, 0] / (dn[:, 2] + 0.3) * 3, dn[:, 1] / (dn[:, 2] + 0.3) * 3, 7)
    cloud = np.clip((cl - 0.55) * 3, 0, 1)[:, None] * sky["clouds"]
    return (col * (1 - cloud) + cloud * 0.95).astype(np.float32)
