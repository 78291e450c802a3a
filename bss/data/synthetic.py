"""Rendered stand-in worlds for Cityscapes (`cs`), KITTI (`k`), ScanNet (`sn`) and SUN RGB-D (`sun`).

A small numpy ray caster over analytic primitives (oriented boxes, vertical cylinders, spheres, the ground
plane and room shells). Textures live in each object's own coordinates and shading is Lambertian with a
fixed light, so a static surface looks the same from every view: the photometric assumption of the paper's
eq. (2) holds exactly up to sampling. Texture octaves finer than the pixel footprint are faded out (the
footprint is known analytically from depth), which keeps sampling differences between views small.
Cars, cyclists and walking pedestrians move, so the outlier mask (eq. 6) has real violations to find.

The worlds (classes of bss.data.classes; the gap between cs and k is palette, light and object mix, not
geometry style):
- cs: a straight-ish four-lane city street between continuous facades with window grids, tiled sidewalks,
  parked and moving cars, many pedestrians, cyclists on the sidewalk path, poles with signs, street trees,
  void bins; high sun, blue sky.
- k: a curving two-lane rural road (so odometry has rotation), grass fields, many large trees, hedges and
  wooden fences, a few houses, a footpath on one side, rare pedestrians and cyclists, oncoming cars only;
  low warm sun, hazier sky.
- sn: furnished rooms (bedroom, living room, kitchen, bathroom, office) with ScanNet's 20 classes; pale
  walls, carpet or light wood; a hand-held camera (drift, 6-DoF shake) at 30 fps, ceiling is void.
- sun: the same kinds of rooms in a warmer style (tiles, dark wood), more clutter and SUN RGB-D's 37 classes
  (pillows, lamps, books, paper, mirrors, blinds, floor mats, people, ceiling ...); no otherfurniture.

Hand-written rather than a graphics library because none is installed and the worlds need exact
per-pixel depth, labels and poses; everything is vectorised per object over its screen-space bounding box.
"""
from __future__ import annotations

import functools
import math
import zlib
from dataclasses import dataclass

import numpy as np

from bss.data.classes import CLASSES, VOID

WORLDS = ("cs", "k", "sn", "sun")
OUTDOOR = ("cs", "k")
NEAR = 0.05

# primitive kinds
BOX, CYL, SPHERE, PLANE = 0, 1, 2, 3
# materials
NOISE, FACADE, STRIPES, PLANKS, TILES, ROAD, GLASS, LEAVES, SPINES, SOFT, TWO_TONE = range(11)


# ----------------------------------------------------------------------------------------------- textures
def _u32(x) -> np.ndarray:
    """Integer-valued array -> uint32 with wrap-around (negative lattice indices included)."""
    x = np.asarray(x)
    if x.dtype == np.uint32:
        return x
    return x.astype(np.int64).astype(np.uint32) if x.dtype.kind in "iu" else x.astype(np.int32).view(np.uint32)


def _hash(ix, iy, seed) -> np.ndarray:
    """Integer lattice hash -> float32 in [0, 1) (a cheap integer mix; no table, so any seed works)."""
    h = _u32(ix) * np.uint32(374761393) + _u32(iy) * np.uint32(668265263) + _u32(seed) * np.uint32(1442695041)
    h ^= h >> np.uint32(13)
    h *= np.uint32(1274126177)
    h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / 16777216.0)


def _value_noise(s: np.ndarray, t: np.ndarray, seed) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1] at lattice spacing 1."""
    fs, ft = np.floor(s), np.floor(t)
    ix, iy = _u32(fs), _u32(ft)
    one = np.uint32(1)
    us, ut = (s - fs).astype(np.float32), (t - ft).astype(np.float32)
    us = us * us * (3 - 2 * us)
    ut = ut * ut * (3 - 2 * ut)
    seed = _u32(seed)
    a = _hash(ix, iy, seed)
    b = _hash(ix + one, iy, seed)
    c = _hash(ix, iy + one, seed)
    d = _hash(ix + one, iy + one, seed)
    return (a + (b - a) * us) * (1 - ut) + (c + (d - c) * us) * ut


def _fade(period: float | np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Weight of a pattern of this period (metres): 1 when it spans >= 3 pixels, 0 at <= 1 pixel."""
    return np.clip(period / np.maximum(footprint, 1e-6) * 0.5 - 0.5, 0.0, 1.0)


def fbm(s, t, seed, freq, footprint, octaves=4) -> np.ndarray:
    """Multi-octave value noise in ~[0, 1], octaves below the pixel footprint replaced by their mean."""
    out = np.zeros_like(s)
    amp, total = 1.0, 0.0
    for k in range(octaves):
        f = freq * 2.0 ** k
        w = _fade(1.0 / f, footprint)
        out += amp * (0.5 + w * (_value_noise(s * f + 17.3 * k, t * f - 5.1 * k, seed + k) - 0.5))
        total += amp
        amp *= 0.55
    return out / total


def _pulse(x, period, width, footprint):
    """Box-filtered coverage of a pulse train (pulses [0, width) every period): anti-aliased lines."""
    fw = np.maximum(footprint, 1e-4)

    def integral(y):
        return np.floor(y / period) * width + np.minimum(np.mod(y, period), width)

    return np.clip((integral(x + fw / 2) - integral(x - fw / 2)) / fw, 0.0, 1.0)


# --------------------------------------------------------------------------------------------- primitives
class Prims:
    """Builder of a scene's primitives; `arrays()` packs them for the renderer."""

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
        cols = list(zip(*self.rows)) if self.rows else [[]] * 10
        names = ("kind", "center", "size", "yaw", "cls", "mat", "col", "col2", "param", "seed")
        out = {n: np.asarray(c) for n, c in zip(names, cols)}
        out["center"] = out["center"].reshape(-1, 3)
        out["size"] = out["size"].reshape(-1, 3)
        out["col"] = out["col"].reshape(-1, 3).astype(np.float32)
        out["col2"] = out["col2"].reshape(-1, 3).astype(np.float32)
        return out


def _rot_z(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _hit_box(oc, d, half, yaw):
    """Ray/oriented-box slab test for rays d (..., 3) from oc = origin - centre -> (t, normal), t = inf on a miss.

    Written per axis on (h, w) planes: reductions over a length-3 last axis are slow in numpy.
    """
    c, s = np.float32(math.cos(yaw)), np.float32(math.sin(yaw))
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    ol = _rot_z(-yaw) @ oc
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
    oc = oc.astype(np.float32)
    a = (d * d).sum(-1)
    b = 2 * (d @ oc)
    c = np.float32(oc @ oc - radius * radius)
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    t = np.where((disc > 0) & (t > NEAR), t, np.float32(np.inf))
    n = (oc + np.where(np.isfinite(t), t, 0)[..., None] * d) / np.float32(radius)
    return t, n


@dataclass(frozen=True)
class Light:
    direction: tuple  # towards the light, world frame
    ambient: float
    tint: tuple  # multiplies the lit colour


class Env:
    """What rays hit when no primitive does: ground plane + sky (outdoor) or a room shell (indoor)."""

    def __init__(self, light: Light, sky=None, road=None, room=None, ids=None):
        self.light, self.sky, self.road, self.room, self.ids = light, sky, road, room, ids


@functools.lru_cache(maxsize=16)
def _camera_rays(height, width, k_flat) -> np.ndarray:
    """Rays K^-1 (u, v, 1) of every pixel (H, W, 3) in the camera frame: z = 1, so t is the depth."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u, v, np.ones_like(u)], -1)
    return (pix @ np.linalg.inv(np.asarray(k_flat).reshape(3, 3)).T).astype(np.float32)


def render(prims: dict, env: Env, K: np.ndarray, c2w: np.ndarray, height: int, width: int):
    """Ray-cast one view -> (rgb (H, W, 3) uint8, depth (H, W) float32 metres, 0 = sky, labels (H, W) uint8).

    Depth is the camera-z distance (what depth sensors and the projection of eq. (1) use).
    """
    R, o = c2w[:3, :3], c2w[:3, 3].astype(np.float64)
    d = _camera_rays(height, width, tuple(np.asarray(K, np.float64).ravel())) @ R.T.astype(np.float32)
    tbuf = np.full((height, width), np.inf, np.float32)
    ibuf = np.full((height, width), -1, np.int64)
    nbuf = np.zeros((height, width, 3), np.float32)

    solid = np.nonzero(prims["kind"] != PLANE)[0]
    if len(solid):
        _draw_solids(prims, solid, o, d, R, K, height, width, tbuf, ibuf, nbuf)
    d, tbuf, ibuf, nbuf = d.reshape(-1, 3), tbuf.reshape(-1), ibuf.reshape(-1), nbuf.reshape(-1, 3)
    _draw_env(env, o, d, tbuf, ibuf, nbuf)

    hit = ibuf >= 0
    n_pix = height * width
    rgb = np.zeros((n_pix, 3), np.float32)
    labels = np.full(n_pix, VOID, np.uint8)
    if hit.any():
        idx = np.nonzero(hit)[0]
        p = o + tbuf[idx, None].astype(np.float64) * d[idx]
        rgb[idx] = _shade(prims, env, ibuf[idx], p, nbuf[idx], d[idx], tbuf[idx], K[0, 0])
        labels[idx] = prims["cls"][ibuf[idx]]
    if env.sky is not None:
        miss = ~hit
        rgb[miss] = _sky(env.sky, d[miss])
        labels[miss] = env.sky["cls"]
    depth = np.where(hit, tbuf, 0.0).astype(np.float32)
    img = np.clip(rgb * 255 + 0.5, 0, 255).astype(np.uint8)
    return img.reshape(height, width, 3), depth.reshape(height, width), labels.reshape(height, width)


_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1])


def _draw_solids(prims, solid, o, d, R, K, H, W, tbuf, ibuf, nbuf):
    """Intersect each primitive only with the rays inside its projected bounding box (views, no copies)."""
    c, s, yaw = prims["center"][solid], prims["size"][solid], prims["yaw"][solid]
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], np.float64)
    cy, sy = np.cos(yaw), np.sin(yaw)
    local = corners[None] * s[:, None]  # (N, 8, 3)
    world = np.stack([cy[:, None] * local[..., 0] - sy[:, None] * local[..., 1],
                      sy[:, None] * local[..., 0] + cy[:, None] * local[..., 1], local[..., 2]], -1) + c[:, None]
    cam = (world - o) @ R  # world -> camera: R^T (p - o)
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uu = K[0, 0] * cam[..., 0] / z + K[0, 2]
        vv = K[1, 1] * cam[..., 1] / z + K[1, 2]
    front = z > NEAR
    n_front = front.sum(1)
    # screen boxes of primitives entirely in front, all at once; the few straddling the near plane are clipped
    box = np.stack([np.floor(uu.min(1)), np.ceil(uu.max(1)) + 1, np.floor(vv.min(1)), np.ceil(vv.max(1)) + 1], 1)
    box = np.nan_to_num(box, nan=0.0, posinf=1e6, neginf=-1e6)
    lim = np.array([W, W, H, H], np.float64)
    box = np.clip(box, 0, lim).astype(np.int64)
    dists = np.linalg.norm(c - o, axis=1)
    radius = np.linalg.norm(s, axis=1)
    order = np.argsort(dists, kind="stable")  # near first: far objects then mostly fail the depth test
    order = order[n_front[order] > 0]
    kinds = prims["kind"]
    for j in order:
        if n_front[j] == 8:
            u0, u1, v0, v1 = box[j]
        else:  # clip the box edges at the near plane so objects beside the camera keep a tight box
            a, b = cam[j][_EDGES[:, 0]], cam[j][_EDGES[:, 1]]
            cross = (a[:, 2] > NEAR) != (b[:, 2] > NEAR)
            w = (NEAR - a[cross, 2]) / (b[cross, 2] - a[cross, 2])
            pts = np.concatenate([cam[j][front[j]], a[cross] + w[:, None] * (b[cross] - a[cross])])
            zc = np.maximum(pts[:, 2], NEAR)
            us = K[0, 0] * pts[:, 0] / zc + K[0, 2]
            vs = K[1, 1] * pts[:, 1] / zc + K[1, 2]
            u0, u1 = max(math.floor(max(us.min(), -1.0)), 0), min(math.ceil(min(us.max(), W + 1.0)) + 1, W)
            v0, v1 = max(math.floor(max(vs.min(), -1.0)), 0), min(math.ceil(min(vs.max(), H + 1.0)) + 1, H)
        if u0 >= u1 or v0 >= v1:
            continue
        tb = tbuf[v0:v1, u0:u1]
        if dists[j] - radius[j] > tb.max():
            continue  # hidden: everything in its box is already nearer
        i = solid[j]
        dd = d[v0:v1, u0:u1]
        oc = o - c[j]
        if kinds[i] == BOX:
            t, n = _hit_box(oc, dd, s[j], yaw[j])
        elif kinds[i] == CYL:
            t, n = _hit_cyl(oc, dd, s[j])
        else:
            t, n = _hit_sphere(oc, dd, s[j][0])
        closer = t < tb
        if closer.any():
            tb[closer] = t[closer]
            ibuf[v0:v1, u0:u1][closer] = i
            nbuf[v0:v1, u0:u1][closer] = n[closer]


def _draw_env(env, o, d, tbuf, ibuf, nbuf):
    """Room shell (exit point of the room box) or ground plane, behind everything already drawn."""
    if env.room is not None:
        lo, hi = np.asarray(env.room["lo"]), np.asarray(env.room["hi"])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        tfar3 = np.maximum(t1, t2)
        axis = np.argmin(tfar3, axis=1)
        rng = np.arange(len(d))
        t = tfar3[rng, axis].astype(np.float32)
        sign = np.sign(d[rng, axis])
        wall = axis * 2 + (sign > 0)  # 0 -x, 1 +x, 2 -y, 3 +y, 4 floor, 5 ceiling
        closer = t < tbuf
        tbuf[closer] = t[closer]
        ibuf[closer] = np.asarray(env.ids)[wall[closer]]
        n = np.zeros_like(d)
        n[rng, axis] = -sign
        nbuf[closer] = n[closer]
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-o[2] / d[:, 2]).astype(np.float32)
        ok = (d[:, 2] < 0) & (t < tbuf) & (t < 1e4)
        p = o[:2] + t[ok, None].astype(np.float64) * d[ok, :2]
        tbuf[ok] = t[ok]
        ibuf[ok] = env.road.region_ids(p)
        nbuf[ok] = (0.0, 0.0, 1.0)


def _sky(sky, d):
    dn = d / np.linalg.norm(d, axis=1, keepdims=True)
    e = np.clip(dn[:, 2], 0, 1)[:, None]
    top, horizon = np.asarray(sky["top"], np.float32), np.asarray(sky["horizon"], np.float32)
    col = horizon + (top - horizon) * np.sqrt(e)
    # clouds on the direction sphere: a function of direction only, so consistent under any translation
    cl = _value_noise(dn[:, 0] / (dn[:, 2] + 0.3) * 3, dn[:, 1] / (dn[:, 2] + 0.3) * 3, 7)
    cloud = np.clip((cl - 0.55) * 3, 0, 1)[:, None] * sky["clouds"]
    return (col * (1 - cloud) + cloud * 0.95).astype(np.float32)


def _uv(kind, pl, nl):
    """Texture coordinates on the surface (metres) from the local hit point and local normal."""
    a0, a1, a2 = np.abs(nl[:, 0]), np.abs(nl[:, 1]), np.abs(nl[:, 2])
    ax = np.where((a2 >= a0) & (a2 >= a1), 2, np.where(a0 >= a1, 0, 1))
    s = np.where(ax == 0, pl[:, 1], pl[:, 0])
    t = np.where(ax == 2, pl[:, 1], pl[:, 2])
    cyl = (kind == CYL) & (ax != 2)
    if cyl.any():
        rad = np.hypot(pl[cyl, 0], pl[cyl, 1])
        s[cyl] = np.arctan2(pl[cyl, 1], pl[cyl, 0]) * rad
    return s, t, ax


def _shade(prims, env, ids, p, n, d, depth, f):
    kind, mat = prims["kind"][ids], prims["mat"][ids]
    yaw = prims["yaw"][ids]
    cy, sy = np.cos(-yaw), np.sin(-yaw)
    q = (p - np.where((kind == PLANE)[:, None], 0.0, prims["center"][ids])).astype(np.float32)
    cy, sy = cy.astype(np.float32), sy.astype(np.float32)
    pl = np.stack([cy * q[:, 0] - sy * q[:, 1], sy * q[:, 0] + cy * q[:, 1], q[:, 2]], -1)
    nl = np.stack([cy * n[:, 0] - sy * n[:, 1], sy * n[:, 0] + cy * n[:, 1], n[:, 2]], -1)
    s, t, ax = _uv(kind, pl, nl)
    dlen = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2)
    cos = np.abs(d[:, 0] * n[:, 0] + d[:, 1] * n[:, 1] + d[:, 2] * n[:, 2]) / dlen
    foot = depth * dlen / np.float32(f) / np.sqrt(np.maximum(cos, 0.15))  # metres per pixel on the surface
    # group pixels by material once, so each material works on contiguous slices
    order = np.argsort(mat, kind="stable")
    ids_o, mat_o = ids[order], mat[order]
    s, t, ax, foot, p = s[order], t[order], ax[order], foot[order], p[order]
    col, col2 = prims["col"][ids_o], prims["col2"][ids_o]
    param, seed = prims["param"][ids_o].astype(np.float32), prims["seed"][ids_o]
    albedo = np.empty_like(col)
    bounds = np.searchsorted(mat_o, np.arange(len(_MATERIALS) + 1))
    for m in range(len(_MATERIALS)):
        a, b = bounds[m], bounds[m + 1]
        if b > a:
            albedo[a:b] = _MATERIALS[m](s[a:b], t[a:b], ax[a:b], foot[a:b], col[a:b], col2[a:b], param[a:b],
                                        seed[a:b], p[a:b], env)
    albedo[order] = albedo.copy()
    light = env.light
    L = np.asarray(light.direction, np.float32)
    L = L / np.linalg.norm(L)
    lam = np.clip(n @ L, 0, 1)[:, None]
    shade = light.ambient + (1 - light.ambient) * lam * np.asarray(light.tint, np.float32)
    return (albedo * shade).astype(np.float32)


def _m_noise(s, t, ax, foot, col, col2, param, seed, p, env):
    n = fbm(s * param, t * param, seed, 1.0, foot * param)
    return col * (0.55 + 0.9 * n)[:, None]


def _m_soft(s, t, ax, foot, col, col2, param, seed, p, env):
    """Low-contrast paint / plaster (walls, ceilings)."""
    n = fbm(s * param, t * param, seed, 1.0, foot * param, octaves=5)
    return col * (0.8 + 0.4 * n)[:, None]


def _m_two_tone(s, t, ax, foot, col, col2, param, seed, p, env):
    """col above, col2 below local height `param` on the sides (car body over tyres, shirt over trousers)."""
    n = (0.7 + 0.6 * fbm(s * 4.0, t * 4.0, seed, 1.0, foot * 4.0, octaves=3))[:, None]
    below = (1.0 - _pulse(t - param, 1e6, 1e3, foot))[:, None] * (ax != 2)[:, None]  # t < param, anti-aliased
    return (col + (col2 - col) * below) * n


def _m_leaves(s, t, ax, foot, col, col2, param, seed, p, env):
    n = fbm(s * param, t * param, seed, 1.0, foot * param, octaves=5)
    m = np.clip((n - 0.35) * 2.5, 0, 1)[:, None]
    return col2 + (col - col2) * m


def _m_facade(s, t, ax, foot, col, col2, param, seed, p, env):
    """Building front: window grid (period param metres) over a noisy wall; roofs/sides plain."""
    base = col * (0.75 + 0.5 * fbm(s * 0.7, t * 0.7, seed, 1.0, foot * 0.7))[:, None]
    px = param
    pz = param * 1.1
    win = _pulse(s + 0.3 * px, px, 0.5 * px, foot) * _pulse(t - 0.35 * pz, pz, 0.55 * pz, foot)
    win = win * (ax != 2) * (t > 1.0)
    lit = _hash(np.floor(s / px), np.floor(t / pz), seed)[:, None]
    wcol = col2 * (0.6 + 0.8 * lit)
    return base + (wcol - base) * win[:, None]


def _m_stripes(s, t, ax, foot, col, col2, param, seed, p, env):
    """Vertical slats/folds along s with period param."""
    k = _pulse(s, param, 0.5 * param, foot)[:, None]
    n = (0.85 + 0.3 * fbm(s * 3, t * 3, seed, 1.0, foot * 3))[:, None]
    return (col2 + (col - col2) * k) * n


def _m_planks(s, t, ax, foot, col, col2, param, seed, p, env):
    """Wood: planks of width param along t with per-plank tone and grain along s."""
    idx = np.floor(t / param)
    tone = _hash(idx, idx * 3 + 1, seed)
    w = _fade(param, foot)
    grain = fbm(s * 0.6, t * 25, seed, 1.0, np.maximum(foot * 25, foot * 0.6), octaves=3)
    gap = _pulse(t, param, 0.08 * param, foot)
    v = 0.85 + 0.3 * w * (tone - 0.5) + 0.35 * (grain - 0.5)
    return (col * v[:, None]) * (1 - 0.5 * gap[:, None])


def _m_tiles(s, t, ax, foot, col, col2, param, seed, p, env):
    """Square tiles of size param with grout lines of colour col2."""
    if env.road is not None and env.room is None:
        s, t = env.road.road_coords(p)
    g = np.maximum(_pulse(s, param, 0.08 * param, foot), _pulse(t, param, 0.08 * param, foot))[:, None]
    tone = (0.85 + 0.3 * _hash(np.floor(s / param), np.floor(t / param), seed) * _fade(param, foot))[:, None]
    n = (0.85 + 0.3 * fbm(s * 2, t * 2, seed, 1.0, foot * 2))[:, None]
    return (col * tone * n) * (1 - g) + col2 * g


def _m_road(s, t, ax, foot, col, col2, param, seed, p, env):
    """Asphalt with lane markings from the road layout (dashed centre line, solid edges)."""
    along, lat = env.road.road_coords(p)
    base = col * (0.7 + 0.6 * fbm(p[:, 0] * 2, p[:, 1] * 2, seed, 1.0, foot * 2))[:, None]
    mark = np.zeros_like(foot)
    for line, dashed in env.road.markings:
        near = np.nonzero(np.abs(lat - line) < 0.1 + foot)[0]  # only pixels the line can touch
        m = _pulse(lat[near] - line + 0.075, 1e6, 0.15, foot[near])
        if dashed:
            m = m * _pulse(along[near], 6.0, 3.0, foot[near])
        mark[near] = np.maximum(mark[near], m)
    return base + (col2 - base) * mark[:, None]


def _m_glass(s, t, ax, foot, col, col2, param, seed, p, env):
    """Windows / screens / mirrors: smooth soft blotches (low-contrast, glass-like)."""
    g = col * (0.8 + 0.4 * fbm(s * 1.5, t * 1.5, seed, 1.0, foot * 1.5))[:, None]
    return g


def _m_spines(s, t, ax, foot, col, col2, param, seed, p, env):
    """Book spines: vertical strips of random colours, shelves boards of colour col2 every 0.4 m."""
    idx = np.floor(s / param)
    w = _fade(param, foot)[:, None]
    rnd = np.stack([_hash(idx, idx, seed + c) for c in range(3)], -1)
    spine = 0.5 * col + w * (rnd * 0.9 - 0.45 + 0.5 * col) + (1 - w) * 0.45 * col
    board = _pulse(t, 0.4, 0.05, foot)[:, None]
    return spine * (1 - board) + col2 * board


_MATERIALS = {NOISE: _m_noise, FACADE: _m_facade, STRIPES: _m_stripes, PLANKS: _m_planks, TILES: _m_tiles,
              ROAD: _m_road, GLASS: _m_glass, LEAVES: _m_leaves, SPINES: _m_spines,
              SOFT: _m_soft, TWO_TONE: _m_two_tone}


# ------------------------------------------------------------------------------------------ outdoor worlds
def _cls(world: str, name: str) -> int:
    names = CLASSES[world]
    return names.index(name) if name in names else VOID


@dataclass(frozen=True)
class RoadLayout:
    """A road along +y whose centre line is x = amp * sin(2 pi y / wavelength + phase)."""

    amp: float
    wavelength: float
    phase: float
    regions: tuple  # ((lat_lo, lat_hi, prim id), ...) signed lateral offsets, first match wins
    outside: int  # prim id beyond every region
    markings: tuple  # ((lateral offset, dashed), ...)

    def centre(self, y):
        return self.amp * np.sin(2 * np.pi * y / self.wavelength + self.phase)

    def heading(self, y):
        """Angle of the road direction from +y towards +x."""
        return np.arctan(self.amp * 2 * np.pi / self.wavelength * np.cos(2 * np.pi * y / self.wavelength + self.phase))

    def place(self, along, lat):
        """World (x, y) and box yaw of a point `lat` metres right of the centre line at `along`."""
        psi = self.heading(along)
        return self.centre(along) + lat * np.cos(psi), along - lat * np.sin(psi), -psi

    def road_coords(self, p):
        """(along, signed lateral offset) of world points (n, 2 or 3); exact enough for gentle curves."""
        along = p[:, 1]
        return along, (p[:, 0] - self.centre(along)) * np.cos(self.heading(along))

    def region_ids(self, p):
        _, lat = self.road_coords(p)
        ids = np.full(len(p), self.outside, np.int64)
        for lo, hi, pid in reversed(self.regions):
            ids[(lat >= lo) & (lat < hi)] = pid
        return ids


CELL = 12.0  # metres of road per procedurally generated cell

_OUTDOOR_STYLE = {
    # cs: dense city blocks, wide 4-lane street, busy with parked and moving cars, pedestrians, cyclists
    "cs": dict(road_half=7.5, sidewalk=4.5, amp=(0.0, 6.0), wavelength=(500.0, 900.0), cam_height=1.6,
               hfov=75.0, lane=1.75, building_p=0.95, building_h=(9, 26), building_lat=12.0,
               building_cols=((0.75, 0.68, 0.55), (0.6, 0.6, 0.62), (0.7, 0.45, 0.38), (0.82, 0.78, 0.7),
                              (0.5, 0.52, 0.58)),
               window_col=(0.25, 0.32, 0.45), tree_p=0.35, trees_far=0, hedge_p=0.0, fence_p=0.2,
               pole_p=0.55, sign_p=0.45, parked=0.45, peds=2.5, cyclist_p=0.3,
               moving=((-1.75, -8.0, 0.5), (-4.9, -6.0, 0.45), (4.9, 6.5, 0.4)), bin_p=0.3,
               road_col=(0.33, 0.33, 0.35), mark_col=(0.92, 0.92, 0.88), side_col=(0.68, 0.62, 0.58),
               side_grout=(0.45, 0.42, 0.4), grass_col=((0.22, 0.4, 0.16), (0.1, 0.22, 0.08)),
               leaf_col=((0.2, 0.42, 0.15), (0.06, 0.18, 0.05)),
               light=Light((0.4, -0.5, 0.75), 0.45, (1.0, 0.98, 0.92)),
               sky=dict(top=(0.33, 0.52, 0.85), horizon=(0.75, 0.82, 0.92), clouds=0.6)),
    # k: rural two-lane road with curves, fields, many trees and hedges, few houses, few pedestrians
    "k": dict(road_half=3.5, sidewalk=1.8, amp=(10.0, 25.0), wavelength=(250.0, 500.0), cam_height=1.65,
              hfov=80.0, lane=1.75, building_p=0.18, building_h=(4, 9), building_lat=16.0,
              building_cols=((0.9, 0.88, 0.82), (0.72, 0.36, 0.28), (0.85, 0.75, 0.55), (0.6, 0.62, 0.55)),
              window_col=(0.3, 0.3, 0.35), tree_p=0.9, trees_far=3, hedge_p=0.35, fence_p=0.45,
              pole_p=0.35, sign_p=0.35, parked=0.15, peds=0.15, cyclist_p=0.08,
              moving=((-1.75, -12.0, 0.25),), bin_p=0.0,
              road_col=(0.42, 0.41, 0.4), mark_col=(0.95, 0.95, 0.9), side_col=(0.6, 0.6, 0.6),
              side_grout=(0.4, 0.4, 0.4), grass_col=((0.45, 0.55, 0.22), (0.28, 0.35, 0.12)),
              leaf_col=((0.35, 0.52, 0.18), (0.14, 0.26, 0.06)),
              light=Light((-0.6, 0.3, 0.45), 0.38, (1.05, 0.95, 0.8)),
              sky=dict(top=(0.45, 0.6, 0.82), horizon=(0.86, 0.86, 0.82), clouds=0.9)),
}

_CAR_COLS = ((0.75, 0.1, 0.1), (0.1, 0.2, 0.6), (0.9, 0.9, 0.9), (0.1, 0.1, 0.1), (0.5, 0.5, 0.55),
             (0.1, 0.45, 0.2), (0.85, 0.7, 0.1))
_SIGN_COLS = ((0.95, 0.8, 0.1), (0.1, 0.3, 0.8), (0.85, 0.1, 0.1), (0.95, 0.95, 0.95))
_CLOTHES = ((0.8, 0.1, 0.1), (0.1, 0.1, 0.5), (0.2, 0.2, 0.2), (0.9, 0.85, 0.7), (0.1, 0.5, 0.6),
            (0.6, 0.2, 0.6), (0.95, 0.6, 0.1))
_SKIN = ((0.9, 0.72, 0.6), (0.6, 0.42, 0.3), (0.4, 0.28, 0.2))


class OutdoorWorld:
    """An endless road with objects generated per 12 m cell from (seed, cell): any stretch can be rendered."""

    def __init__(self, world: str, seed: int):
        self.world, self.seed = world, seed
        st = self.style = _OUTDOOR_STYLE[world]
        rng = np.random.default_rng([seed, 99])
        self.c = {n: _cls(world, n) for n in CLASSES[world]}
        base = Prims()
        rh, sw = st["road_half"], st["sidewalk"]
        base.plane(self.c["road"], ROAD, st["road_col"], col2=st["mark_col"], seed=seed)  # id 0
        base.plane(self.c["sidewalk"], TILES, st["side_col"], col2=st["side_grout"], param=0.6, seed=seed + 1)
        base.plane(self.c["vegetation"], LEAVES, st["grass_col"][0], col2=st["grass_col"][1], param=1.2,
                   seed=seed + 2)
        if world == "cs":
            regions = ((-rh, rh, 0), (-rh - sw - 50, -rh, 1), (rh, rh + sw + 50, 1))
            markings = ((0.0, False), (-3.3, True), (3.3, True), (-rh + 0.3, False), (rh - 0.3, False))
        else:  # a footpath on the right only; fields beyond
            regions = ((-rh, rh, 0), (rh + 0.6, rh + 0.6 + sw, 1))
            markings = ((0.0, True), (-rh + 0.25, False), (rh - 0.25, False))
        self.road = RoadLayout(float(rng.uniform(*st["amp"])), float(rng.uniform(*st["wavelength"])),
                               float(rng.uniform(0, 2 * np.pi)), regions, 2, markings)
        self.base = base
        self.env = Env(st["light"], sky=dict(st["sky"], cls=self.c["sky"]), road=self.road)
        self._cells = {}
        self.vmax = max([abs(m[1]) for m in st["moving"]] + [6.0])

    # -- cells: static objects as Prims rows; moving objects as (kind, along0, lat, speed, params)
    def cell(self, j: int):
        if j not in self._cells:
            self._cells[j] = self._make_cell(j)
        return self._cells[j]

    def _make_cell(self, j):
        st, c, road = self.style, self.c, self.road
        rng = np.random.default_rng([self.seed, j & 0xFFFFFFFF, 7])
        p = Prims()
        moving = []
        y0 = j * CELL
        rh, sw = st["road_half"], st["sidewalk"]
        for side in (-1, 1):
            if rng.random() < st["building_p"]:
                length = rng.uniform(0.7, 1.0) * CELL if self.world == "cs" else rng.uniform(7, 12)
                depth = rng.uniform(8, 14)
                h = rng.uniform(*st["building_h"])
                lat = side * (st["building_lat"] + rng.uniform(0, 0.5 if self.world == "cs" else 12) + depth / 2)
                along = y0 + CELL / 2 + rng.uniform(-0.5, 0.5) * (CELL - length)
                x, y, yaw = road.place(along, lat)
                col = np.asarray(st["building_cols"][rng.integers(len(st["building_cols"]))]) * rng.uniform(0.85, 1.1)
                p.box((x, y, h / 2), (depth / 2, length / 2, h / 2), c["building"], FACADE, col,
                      yaw=yaw, col2=st["window_col"], param=rng.uniform(2.4, 3.4), seed=rng.integers(1 << 30))
            if rng.random() < st["fence_p"]:
                lat = side * (st["building_lat"] - 0.4 if self.world == "cs" else rh + sw + 1.5)
                x, y, yaw = road.place(y0 + CELL / 2, lat)
                h = rng.uniform(0.9, 1.4)
                p.box((x, y, h / 2), (0.04, CELL / 2 * 0.95, h / 2), c["fence"], STRIPES, (0.55, 0.4, 0.25),
                      yaw=yaw, col2=(0.3, 0.2, 0.12), param=0.3, seed=rng.integers(1 << 30))
            ntrees = int(rng.random() < st["tree_p"]) + (rng.integers(0, st["trees_far"] + 1) if st["trees_far"] else 0)
            for k in range(ntrees):
                near = rh + sw - 1.0 if self.world == "cs" else rh + sw + 2.5  # street trees / roadside trees
                lat = side * (near if k == 0 else rng.uniform(rh + sw + 4, 35))
                x, y, _ = road.place(y0 + rng.uniform(0, CELL), lat)
                trunk = rng.uniform(2.0, 3.5)
                r = rng.uniform(1.4, 2.4) if self.world == "cs" else rng.uniform(1.8, 3.2)
                leaf = st["leaf_col"]
                p.cyl((x, y, 0), 0.18, trunk + r * 0.5, c["vegetation"], NOISE, (0.35, 0.25, 0.15), param=4.0,
                      seed=rng.integers(1 << 30))
                p.sphere((x, y, trunk + r * 0.8), r, c["vegetation"], LEAVES, leaf[0], col2=leaf[1], param=2.0,
                         seed=rng.integers(1 << 30))
            if rng.random() < st["hedge_p"]:
                lat = side * (rh + sw + rng.uniform(0.5, 2.5))
                x, y, yaw = road.place(y0 + CELL / 2, lat)
                h = rng.uniform(0.8, 1.8)
                p.box((x, y, h / 2), (0.6, CELL * rng.uniform(0.25, 0.48), h / 2), c["vegetation"], LEAVES,
                      st["leaf_col"][0], yaw=yaw, col2=st["leaf_col"][1], param=2.5, seed=rng.integers(1 << 30))
            if rng.random() < st["pole_p"]:
                lat = side * (rh + 0.5)
                along = y0 + rng.uniform(0, CELL)
                x, y, yaw = road.place(along, lat)
                h = rng.uniform(5, 8)
                p.cyl((x, y, 0), 0.12, h, c["pole"], NOISE, (0.35, 0.36, 0.38), param=3.0, seed=rng.integers(1 << 30))
                if rng.random() < st["sign_p"] / st["pole_p"]:
                    sx, sy, _ = road.place(along, lat - side * 0.35)
                    col = _SIGN_COLS[rng.integers(len(_SIGN_COLS))]
                    p.box((sx, sy, rng.uniform(2.4, 3.4)), (0.35, 0.04, 0.35), c["sign"], NOISE, col, yaw=yaw,
                          param=2.0, seed=rng.integers(1 << 30))
            if rng.random() < st["parked"]:
                lat = side * (rh - 0.95 if self.world == "cs" else rh + 1.2)
                self._car(p, self._car_look(rng), y0 + rng.uniform(0, CELL), lat)
            if rng.random() < st["bin_p"]:
                x, y, _ = road.place(y0 + rng.uniform(0, CELL), side * (rh + sw - 0.5))
                p.cyl((x, y, 0), 0.3, 0.9, VOID, NOISE, (0.2, 0.35, 0.25), param=3.0, seed=rng.integers(1 << 30))
            for _ in range(rng.poisson(st["peds"])):
                if self.world == "cs":  # sidewalks on both sides, clear of the cycle path
                    lat = side * (rh + rng.uniform(1.5, sw - 0.4))
                else:  # the footpath on the right, or the left verge
                    lat = rh + 0.6 + rng.uniform(0.3, sw - 0.3) if side > 0 else -(rh + 0.5)
                speed = rng.choice((-1, 1)) * rng.uniform(1.0, 1.6) if rng.random() < 0.65 else 0.0
                moving.append(("ped", y0 + rng.uniform(0, CELL), lat, speed, rng.integers(1 << 30)))
            if rng.random() < st["cyclist_p"]:
                lat = side * (rh + 1.0 if self.world == "cs" else rh - 0.6)  # cs: a cycle path on the sidewalk
                moving.append(("cyclist", y0 + rng.uniform(0, CELL), lat, side * rng.uniform(3.5, 6.0),
                               rng.integers(1 << 30)))
        for lat, speed, prob in st["moving"]:
            if rng.random() < prob:
                moving.append(("car", y0 + rng.uniform(0, CELL), lat, speed, rng.integers(1 << 30)))
        return p.rows, moving

    @staticmethod
    def _car_look(rng):
        col = np.asarray(_CAR_COLS[rng.integers(len(_CAR_COLS))]) * rng.uniform(0.85, 1.1)
        return col, rng.uniform(1.9, 2.4), int(rng.integers(1 << 30))

    def _car(self, p, look, along, lat):
        x, y, yaw = self.road.place(along, lat)
        col, length, s = look
        car = self.c["car"]
        p.box((x, y, 0.58), (0.9, length, 0.5), car, TWO_TONE, col, col2=(0.06, 0.06, 0.06), yaw=yaw, param=-0.18,
              seed=s)
        cx, cy, _ = self.road.place(along - 0.25, lat)
        p.box((cx, cy, 1.3), (0.8, length * 0.55, 0.26), car, GLASS, (0.12, 0.15, 0.2), yaw=yaw, param=1.0,
              seed=s + 1)

    @functools.lru_cache(maxsize=4096)
    def _appearance(self, kind, s):
        """Appearance of a moving object, drawn once from its seed (frames only move it)."""
        rng = np.random.default_rng([s, 3])
        if kind == "car":
            return self._car_look(rng)
        return (np.asarray(_CLOTHES[rng.integers(len(_CLOTHES))]), rng.uniform(1.5, 1.85), _SKIN[rng.integers(3)])

    def _moving(self, p, kind, along, lat, s):
        look = self._appearance(kind, s)
        if kind == "car":
            return self._car(p, look, along, lat)
        x, y, yaw = self.road.place(along, lat)
        cloth, h, skin = look
        c = self.c
        if kind == "ped":
            p.cyl((x, y, 0), 0.22, h * 0.86, c["pedestrian"], TWO_TONE, cloth, col2=cloth[::-1] * 0.5,
                  param=h * 0.07, seed=s)
            p.sphere((x, y, h * 0.92), 0.12, c["pedestrian"], NOISE, skin, param=4.0, seed=s)
        else:
            p.box((x, y, 0.45), (0.05, 0.85, 0.35), c["cyclist"], STRIPES, (0.15, 0.15, 0.15), yaw=yaw,
                  col2=(0.6, 0.6, 0.6), param=0.2, seed=s)
            p.cyl((x, y, 0.85), 0.22, 0.75, c["cyclist"], NOISE, cloth, param=4.0, seed=s)
            p.sphere((x, y, 1.75), 0.14, c["cyclist"], NOISE, (0.9, 0.9, 0.2), param=4.0, seed=s)

    def scene(self, along: float, t: float, span: float = 0.0) -> dict:
        """Primitives for cameras in [along, along + span] (metres) at time `t` (seconds).

        The static objects depend only on that range (never on t), so the frames of one snippet share them.
        """
        lo, hi = along - 25.0, along + span + 110.0
        margin = self.vmax * abs(t)  # a mover seen now may have started in a farther cell
        p = Prims()
        p.rows = list(self.base.rows)
        for j in range(int(math.floor((lo - margin) / CELL)), int(math.floor((hi + margin) / CELL)) + 1):
            rows, moving = self.cell(j)
            if lo <= (j + 1) * CELL and j * CELL <= hi:
                p.rows.extend(rows)
            for kind, a0, lat, speed, s in moving:
                a = a0 + speed * t
                if lo < a < hi:
                    self._moving(p, kind, a, lat, s)
        return p.arrays()

    def camera(self, along: float, lat: float, pitch=0.0, roll=0.0, dyaw=0.0) -> np.ndarray:
        """Camera-to-world pose (4, 4) of a car camera driving along the road."""
        x, y, _ = self.road.place(along, lat)
        psi = float(self.road.heading(along)) + dyaw
        return look_pose(np.array([x, y, self.style["cam_height"]]), psi, pitch, roll)


def look_pose(pos, yaw, pitch, roll) -> np.ndarray:
    """Camera-to-world (4, 4): forward at heading `yaw` (from +y towards +x), `pitch` > 0 looks down."""
    fwd = np.array([math.sin(yaw), math.cos(yaw), 0.0])
    right = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    R = np.stack([right, down, fwd], 1)  # columns: camera x, y, z in world
    cp, sp = math.cos(pitch), math.sin(pitch)
    pitch_m = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])  # about camera x: optical axis tilts towards down
    cr, sr = math.cos(roll), math.sin(roll)
    roll_m = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = R @ pitch_m @ roll_m
    T[:3, 3] = pos
    return T


def intrinsics(height: int, width: int, hfov_deg: float) -> np.ndarray:
    """Pinhole K (3, 3) with square pixels and the principal point at the image centre."""
    f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], np.float64)


# ------------------------------------------------------------------------------------------- indoor worlds
_INDOOR_STYLE = {
    # sn: ScanNet-like apartments: cool, pale walls, grey carpet or light wood, lit from a ceiling window
    "sn": dict(size=((3.5, 6.5), (3.5, 6.5), (2.5, 2.9)), hfov=70.0, pitch=(0.1, 0.5),
               walls=((0.85, 0.86, 0.88), (0.75, 0.8, 0.85), (0.88, 0.87, 0.82), (0.7, 0.72, 0.74)),
               floors=((NOISE, (0.45, 0.45, 0.48), 3.0), (PLANKS, (0.7, 0.58, 0.42), 0.15)),
               ceiling=(0.93, 0.93, 0.93), wood=((0.55, 0.4, 0.25), (0.75, 0.62, 0.45), (0.35, 0.25, 0.18)),
               fabric=((0.25, 0.3, 0.5), (0.5, 0.5, 0.52), (0.3, 0.45, 0.35), (0.6, 0.25, 0.2)),
               rooms=("bedroom", "living", "kitchen", "bathroom", "office"),
               light=Light((0.3, 0.45, 0.85), 0.55, (1.0, 1.0, 1.0))),
    # sun: SUN RGB-D-like: warmer palette, tiles and dark wood, more clutter, light from the side
    "sun": dict(size=((3.0, 7.5), (3.0, 7.5), (2.4, 3.2)), hfov=65.0, pitch=(-0.2, 0.4),
                walls=((0.9, 0.82, 0.66), (0.78, 0.84, 0.7), (0.92, 0.9, 0.85), (0.85, 0.72, 0.6)),
                floors=((PLANKS, (0.5, 0.34, 0.2), 0.12), (TILES, (0.8, 0.78, 0.72), 0.45),
                        (NOISE, (0.55, 0.42, 0.35), 3.0)),
                ceiling=(0.96, 0.95, 0.9), wood=((0.4, 0.26, 0.15), (0.62, 0.45, 0.28), (0.25, 0.17, 0.1)),
                fabric=((0.6, 0.15, 0.15), (0.2, 0.35, 0.55), (0.75, 0.65, 0.4), (0.35, 0.5, 0.25)),
                rooms=("bedroom", "living", "kitchen", "bathroom", "office"),
                light=Light((-0.6, 0.3, 0.7), 0.5, (1.05, 1.0, 0.9))),
}

# furniture along walls per room type: (item, probability per wall slot)
_ROOM_ITEMS = {
    "bedroom": ("bed", "cabinet", "desk", "bookshelf", "dresser", "night stand", "otherfurniture", "sofa",
                "shelves"),
    "living": ("sofa", "bookshelf", "cabinet", "otherfurniture", "television", "shelves", "table", "box"),
    "kitchen": ("counter", "refrigerator", "cabinet", "counter", "otherfurniture", "shelves"),
    "bathroom": ("toilet", "bathtub", "counter", "cabinet", "otherfurniture"),
    "office": ("desk", "bookshelf", "cabinet", "desk", "otherfurniture", "shelves", "box"),
}
_SUN_ONLY = {"dresser", "night stand", "shelves", "television", "box", "blinds", "pillow", "mirror",
             "floor mat", "clothes", "ceiling", "books", "paper", "towel", "whiteboard", "person", "lamp", "bag"}


class _Frame:
    """Local frame of a wall: a along the wall, b away from it into the room, z up."""

    def __init__(self, prims, origin, ex, ey, world):
        self.p, self.o, self.ex, self.ey, self.world = prims, np.asarray(origin, float), ex, ey, world
        self.yaw = math.atan2(-ey[0], ey[1])

    def box(self, a, b, z, half, name, mat, col, **kw):
        """Box centred at (a, b, z) local; half = (along, out, up)."""
        c = self.o + a * self.ex + b * self.ey
        self.p.box((c[0], c[1], z), half, _cls(self.world, name), mat, col, yaw=self.yaw, **kw)

    def cyl(self, a, b, z0, r, h, name, mat, col, **kw):
        c = self.o + a * self.ex + b * self.ey
        self.p.cyl((c[0], c[1], z0), r, h, _cls(self.world, name), mat, col, **kw)


def _item(f: _Frame, name, a, w, rng, st):
    """Build one piece of furniture of width w centred at a along the wall; returns its depth from the wall."""
    sd = int(rng.integers(1 << 30))
    wood = st["wood"][rng.integers(len(st["wood"]))]
    fab = st["fabric"][rng.integers(len(st["fabric"]))]
    sun = f.world == "sun"
    if name == "bed":
        dpt = 2.0
        f.box(a, dpt / 2, 0.25, (w / 2, dpt / 2, 0.25), "bed", NOISE, (0.88, 0.88, 0.9), param=3.0, seed=sd)
        f.box(a, 0.04, 0.6, (w / 2, 0.04, 0.6), "bed", PLANKS, wood, param=0.1, seed=sd)
        if sun:
            for k in (-1, 1):
                f.box(a + k * w / 4, 0.3, 0.56, (w / 5, 0.18, 0.07), "pillow", NOISE, fab, param=6.0, seed=sd + k)
            if rng.random() < 0.5:
                f.box(a + rng.uniform(-0.3, 0.3) * w, 1.3, 0.53, (0.3, 0.25, 0.03), "clothes", STRIPES,
                      (0.3, 0.4, 0.6), col2=(0.2, 0.25, 0.4), param=0.08, seed=sd)
        return dpt
    if name in ("cabinet", "dresser", "night stand", "otherfurniture"):
        h = {"cabinet": rng.uniform(0.8, 2.0), "dresser": rng.uniform(0.8, 1.1), "night stand": 0.55,
             "otherfurniture": rng.uniform(0.4, 1.2)}[name]
        dpt = 0.45 if name != "otherfurniture" else rng.uniform(0.3, 0.7)
        col = wood if name != "otherfurniture" else np.asarray(st["fabric"][rng.integers(4)]) * 0.8 + 0.15
        mat = TILES if name in ("cabinet", "dresser") else NOISE
        f.box(a, dpt / 2, h / 2, (w / 2, dpt / 2, h / 2), name, mat, col, col2=np.asarray(col) * 0.4,
              param=0.45 if mat == TILES else 4.0, seed=sd)
        if sun and name in ("night stand", "dresser") and rng.random() < 0.7:
            f.cyl(a, dpt / 2, h, 0.06, 0.35, "lamp", NOISE, (0.8, 0.75, 0.6), param=5.0, seed=sd)
            f.cyl(a, dpt / 2, h + 0.35, 0.16, 0.2, "lamp", NOISE, (0.98, 0.92, 0.7), param=5.0, seed=sd)
        if sun and name == "dresser" and rng.random() < 0.5:
            f.box(a, 0.02, h + 0.5, (0.35, 0.015, 0.4), "mirror", GLASS, (0.7, 0.78, 0.8), param=1.0, seed=sd)
        return dpt
    if name in ("bookshelf", "shelves"):
        h = rng.uniform(1.4, 2.1)
        dpt = 0.35
        if name == "bookshelf":
            f.box(a, dpt / 2, h / 2, (w / 2, dpt / 2, h / 2), name, SPINES, wood, col2=wood, param=0.05, seed=sd)
        else:  # open shelves: boards with a few books and boxes on them
            f.box(a, dpt / 2, h / 2, (w / 2, dpt / 2, h / 2), name, STRIPES, (0.85, 0.85, 0.82),
                  col2=np.asarray(wood) * 0.8, param=0.5, seed=sd)
            for k in range(int(h / 0.5)):
                f.box(a + rng.uniform(-0.3, 0.3) * w, dpt + 0.1, 0.5 * k + 0.15, (0.15, 0.1, 0.1), "books",
                      SPINES, (0.6, 0.3, 0.3), col2=(0.6, 0.3, 0.3), param=0.04, seed=sd + k)
        return dpt
    if name == "desk":
        dpt, h = 0.7, 0.75
        f.box(a, dpt / 2, h - 0.03, (w / 2, dpt / 2, 0.03), "desk", PLANKS, np.asarray(wood) * 0.7, param=0.2, seed=sd)
        f.box(a - w / 2 + 0.2, dpt / 2, (h - 0.06) / 2, (0.2, dpt / 2 - 0.02, (h - 0.06) / 2), "desk", NOISE,
              np.asarray(wood) * 0.6, param=4.0, seed=sd)
        f.box(a + w / 2 - 0.03, dpt / 2, (h - 0.06) / 2, (0.03, dpt / 2 - 0.02, (h - 0.06) / 2), "desk", NOISE,
              np.asarray(wood) * 0.6, param=4.0, seed=sd)
        _chair(f, a, dpt + 0.25, rng, st, sd)
        if sun:
            f.box(a + 0.2, 0.3, h + 0.005, (0.15, 0.11, 0.005), "paper", NOISE, (0.97, 0.97, 0.97), param=8.0, seed=sd)
            if rng.random() < 0.5:
                f.box(a - 0.2, 0.2, h + 0.04, (0.12, 0.08, 0.04), "books", SPINES, (0.5, 0.3, 0.2),
                      col2=(0.5, 0.3, 0.2), param=0.03, seed=sd)
        return dpt + 0.6
    if name == "sofa":
        dpt = 0.9
        f.box(a, dpt / 2, 0.22, (w / 2, dpt / 2, 0.22), "sofa", NOISE, fab, param=5.0, seed=sd)
        f.box(a, 0.12, 0.55, (w / 2, 0.12, 0.35), "sofa", NOISE, np.asarray(fab) * 0.85, param=5.0, seed=sd)
        if sun:
            f.box(a - w / 4, 0.35, 0.55, (0.2, 0.08, 0.16), "pillow", NOISE, (0.9, 0.8, 0.4), param=6.0, seed=sd)
        return dpt
    if name == "table":
        return _table(f, a, 0.6, w, rng, st, sd) + 0.6
    if name == "television":
        f.box(a, 0.25, 0.25, (w / 2, 0.22, 0.25), "cabinet", TILES, wood, col2=np.asarray(wood) * 0.4, param=0.45,
              seed=sd)
        f.box(a, 0.1, 0.85, (min(0.6, w / 2), 0.03, 0.34), "television", GLASS, (0.08, 0.09, 0.12), param=2.0,
              seed=sd)
        return 0.5
    if name == "counter":
        dpt, h = 0.6, 0.9
        f.box(a, dpt / 2, h / 2 - 0.02, (w / 2, dpt / 2 - 0.02, h / 2 - 0.02), "cabinet", TILES, wood,
              col2=np.asarray(wood) * 0.4, param=0.5, seed=sd)
        f.box(a, dpt / 2, h - 0.02, (w / 2, dpt / 2, 0.02), "counter", NOISE, (0.3, 0.3, 0.32), param=6.0, seed=sd)
        if rng.random() < 0.6:
            f.box(a + rng.uniform(-0.2, 0.2) * w, dpt / 2, h + 0.06, (0.25, 0.2, 0.06), "sink", NOISE,
                  (0.92, 0.92, 0.95), param=5.0, seed=sd)
        if f.world == "sun" and rng.random() < 0.5:
            f.box(a, 0.05, h + 0.6, (0.15, 0.02, 0.25), "towel", STRIPES, (0.85, 0.5, 0.5), col2=(0.95, 0.9, 0.9),
                  param=0.06, seed=sd)
        return dpt
    if name == "refrigerator":
        f.box(a, 0.35, 0.9, (min(w / 2, 0.4), 0.35, 0.9), "refrigerator", NOISE, (0.93, 0.93, 0.95), param=2.0,
              seed=sd)
        return 0.7
    if name == "toilet":
        f.box(a, 0.1, 0.6, (0.2, 0.1, 0.2), "toilet", NOISE, (0.95, 0.95, 0.97), param=5.0, seed=sd)
        f.cyl(a, 0.45, 0.0, 0.2, 0.42, "toilet", NOISE, (0.95, 0.95, 0.97), param=5.0, seed=sd)
        return 0.7
    if name == "bathtub":
        dpt = 0.75
        f.box(a, dpt / 2, 0.28, (w / 2, dpt / 2, 0.28), "bathtub", NOISE, (0.96, 0.96, 0.98), param=3.0, seed=sd)
        f.box(a, dpt + 0.02, 1.1, (w / 2, 0.015, 0.8), "shower curtain", STRIPES, (0.7, 0.85, 0.9),
              col2=(0.9, 0.95, 0.97), param=0.12, seed=sd)
        return dpt + 0.1
    if name == "box":
        s_ = rng.uniform(0.2, 0.4)
        f.box(a, s_ + 0.05, s_, (s_, s_, s_), "box", NOISE, (0.7, 0.55, 0.35), param=4.0, seed=sd)
        return 2 * s_ + 0.1
    raise ValueError(f"unknown furniture {name!r}")


def _chair(f, a, b, rng, st, sd):
    col = st["fabric"][rng.integers(len(st["fabric"]))]
    f.box(a, b, 0.45, (0.22, 0.22, 0.03), "chair", NOISE, col, param=6.0, seed=sd)
    f.box(a, b + 0.2, 0.72, (0.22, 0.03, 0.25), "chair", NOISE, col, param=6.0, seed=sd)
    for da in (-0.18, 0.18):
        for db in (-0.18, 0.18):
            f.cyl(a + da, b + db, 0.0, 0.025, 0.42, "chair", NOISE, (0.2, 0.2, 0.2), param=5.0, seed=sd)


def _table(f, a, b, w, rng, st, sd):
    """A table with four legs and two chairs; returns its depth."""
    dpt, h = rng.uniform(0.7, 1.0), 0.74
    wood = st["wood"][rng.integers(len(st["wood"]))]
    f.box(a, b + dpt / 2, h - 0.03, (w / 2, dpt / 2, 0.03), "table", PLANKS, wood, param=0.12, seed=sd)
    for da in (-w / 2 + 0.06, w / 2 - 0.06):
        for db in (0.06, dpt - 0.06):
            f.cyl(a + da, b + db, 0.0, 0.035, h - 0.06, "table", NOISE, np.asarray(wood) * 0.7, param=5.0, seed=sd)
    if f.world == "sun" and rng.random() < 0.5:
        f.box(a, b + dpt / 2, h + 0.03, (0.12, 0.09, 0.03), "books", SPINES, (0.3, 0.4, 0.6), col2=(0.3, 0.4, 0.6),
              param=0.03, seed=sd)
        f.box(a + 0.3, b + dpt / 2 - 0.1, h + 0.1, (0.15, 0.08, 0.1), "bag", NOISE, (0.35, 0.2, 0.12), param=6.0,
              seed=sd)
    for db in (-0.35, dpt + 0.35):
        if rng.random() < 0.8:
            _chair(f, a + rng.uniform(-0.2, 0.2) * w, b + db, rng, st, sd + 1)
    return dpt


class IndoorRoom:
    """One furnished room (seeded); views and hand-held trajectories inside it."""

    def __init__(self, world: str, seed: int):
        self.world = world
        st = self.style = _INDOOR_STYLE[world]
        rng = np.random.default_rng([seed, 5])
        sx, sy, sz = (rng.uniform(*r) for r in st["size"])
        self.size = (sx, sy, sz)
        self.kind = st["rooms"][rng.integers(len(st["rooms"]))]
        p = Prims()
        wall_col = np.asarray(st["walls"][rng.integers(len(st["walls"]))])
        for k in range(4):
            p.plane(_cls(world, "wall"), SOFT, wall_col * rng.uniform(0.93, 1.05), param=1.5,
                    seed=int(rng.integers(1 << 30)))
        fmat, fcol, fpar = st["floors"][rng.integers(len(st["floors"]))]
        p.plane(_cls(world, "floor"), fmat, fcol, col2=np.asarray(fcol) * 0.6, param=fpar,
                seed=int(rng.integers(1 << 30)))
        p.plane(_cls(world, "ceiling"), SOFT, st["ceiling"], param=1.0, seed=int(rng.integers(1 << 30)))
        self.env = Env(st["light"], room=dict(lo=(0.0, 0.0, 0.0), hi=(sx, sy, sz)), ids=(0, 1, 2, 3, 4, 5))
        walls = [((0, 0), (0, 1), (1, 0), sy), ((sx, sy), (0, -1), (-1, 0), sy), ((sx, 0), (-1, 0), (0, 1), sx),
                 ((0, sy), (1, 0), (0, -1), sx)]  # (origin, along, inward, length)
        self.keepout = []  # (x0, y0, x1, y1) of furniture, to keep the camera out
        items = [n for n in _ROOM_ITEMS[self.kind] if world == "sun" or n not in _SUN_ONLY]
        if world == "sun":
            items = [n for n in items if n != "otherfurniture"]
        door_wall = int(rng.integers(4))
        for k, (o, ex, ey, length) in enumerate(walls):
            f = _Frame(p, o, np.asarray(ex, float), np.asarray(ey, float), world)
            cursor = 0.15
            if k == door_wall:
                f.box(0.6, 0.03, 1.05, (0.45, 0.03, 1.05), "door", PLANKS, st["wood"][0], param=0.25,
                      seed=int(rng.integers(1 << 30)))
                cursor = 1.3
            self._wall_decor(f, length, rng, st, k == door_wall)
            while cursor < length - 0.6:
                w = rng.uniform(0.6, 2.0)
                if cursor + w > length - 0.15:
                    w = length - 0.15 - cursor
                if rng.random() < 0.75:
                    name = items[rng.integers(len(items))]
                    if name == "bed":
                        w = max(w, 1.4)
                    if cursor + w <= length - 0.1:
                        dpt = _item(f, name, cursor + w / 2, w, rng, st)
                        a0, a1 = np.asarray(o) + cursor * f.ex, np.asarray(o) + (cursor + w) * f.ex + dpt * f.ey
                        self.keepout.append((min(a0[0], a1[0]), min(a0[1], a1[1]), max(a0[0], a1[0]),
                                             max(a0[1], a1[1])))
                cursor += w + rng.uniform(0.05, 0.5)
        if rng.random() < 0.6 and min(sx, sy) > 3.2:  # a table in the middle
            f = _Frame(p, (sx / 2 - 0.6, sy / 2 - 0.45), np.array([1.0, 0]), np.array([0, 1.0]), world)
            _table(f, 0.6, 0.0, 1.2, rng, st, int(rng.integers(1 << 30)))
            self.keepout.append((sx / 2 - 0.9, sy / 2 - 1.2, sx / 2 + 0.9, sy / 2 + 1.2))
        if world == "sun":
            if rng.random() < 0.5:
                cx, cy = rng.uniform(1.0, sx - 1.0), rng.uniform(1.0, sy - 1.0)
                p.box((cx, cy, 0.005), (0.8, 0.55, 0.005), _cls(world, "floor mat"), STRIPES, (0.6, 0.2, 0.2),
                      col2=(0.8, 0.6, 0.3), param=0.2, seed=int(rng.integers(1 << 30)))
            if rng.random() < 0.4:
                cx, cy = rng.uniform(0.6, sx - 0.6), rng.uniform(0.6, sy - 0.6)
                self._person(p, cx, cy, rng)
                self.keepout.append((cx - 0.5, cy - 0.5, cx + 0.5, cy + 0.5))
        self.prims = p.arrays()

    def _wall_decor(self, f, length, rng, st, has_door):
        sd = int(rng.integers(1 << 30))
        w = self.world
        if rng.random() < 0.55:  # window (+ curtains or blinds)
            a = rng.uniform(1.8 if has_door else 0.9, max(length - 0.9, 2.0))
            ww = rng.uniform(0.8, 1.4)
            if w == "sun" and rng.random() < 0.4:
                f.box(a, 0.03, 1.55, (ww / 2, 0.025, 0.6), "blinds", STRIPES, (0.92, 0.9, 0.85),
                      col2=(0.7, 0.68, 0.62), param=0.08, seed=sd)
            else:
                f.box(a, 0.02, 1.55, (ww / 2, 0.02, 0.6), "window", GLASS, (0.75, 0.88, 1.0), param=1.0, seed=sd)
                if rng.random() < 0.6:
                    curtain = st["fabric"][rng.integers(len(st["fabric"]))]
                    for k in (-1, 1):
                        f.box(a + k * (ww / 2 + 0.2), 0.06, 1.3, (0.2, 0.04, 1.1), "curtain", STRIPES, curtain,
                              col2=np.asarray(curtain) * 0.7, param=0.12, seed=sd + k)
        for k in range(rng.integers(0, 3)):  # pictures
            a = rng.uniform(0.6, max(length - 0.6, 0.7))
            f.box(a, 0.015, rng.uniform(1.4, 1.8), (rng.uniform(0.15, 0.4), 0.015, rng.uniform(0.15, 0.3)),
                  "picture", LEAVES, st["fabric"][rng.integers(4)], col2=(0.9, 0.8, 0.5), param=4.0, seed=sd + k)
        if w == "sun" and self.kind in ("office", "living") and rng.random() < 0.3:
            f.box(length / 2, 0.015, 1.5, (0.8, 0.015, 0.5), "whiteboard", NOISE, (0.97, 0.97, 0.97), param=1.0,
                  seed=sd)
        if w == "sun" and self.kind == "bathroom" and rng.random() < 0.5:
            f.box(length / 2, 0.015, 1.5, (0.3, 0.015, 0.4), "mirror", GLASS, (0.7, 0.78, 0.8), param=1.0, seed=sd)

    def _person(self, p, x, y, rng):
        c = _cls(self.world, "person")
        cloth = np.asarray(_CLOTHES[rng.integers(len(_CLOTHES))])
        s = int(rng.integers(1 << 30))
        p.cyl((x, y, 0), 0.18, 0.85, c, NOISE, cloth * 0.6, param=4.0, seed=s)
        p.cyl((x, y, 0.85), 0.22, 0.65, c, NOISE, cloth, param=4.0, seed=s)
        p.sphere((x, y, 1.62), 0.12, c, NOISE, _SKIN[rng.integers(3)], param=4.0, seed=s)

    def free(self, x, y, margin=0.35) -> bool:
        sx, sy, _ = self.size
        if not (0.7 < x < sx - 0.7 and 0.7 < y < sy - 0.7):
            return False
        return all(not (x0 - margin < x < x1 + margin and y0 - margin < y < y1 + margin)
                   for x0, y0, x1, y1 in self.keepout)

    def trajectory(self, rng):
        """A hand-held camera path: smooth drift with 6-DoF jitter; returns pose(tau seconds) -> (4, 4)."""
        for _ in range(200):
            x, y = rng.uniform(0.7, self.size[0] - 0.7), rng.uniform(0.7, self.size[1] - 0.7)
            if self.free(x, y):
                break
        z = rng.uniform(1.2, 1.6)
        # look roughly across the room (as people scanning a room do), not into the nearest wall
        yaw0 = math.atan2(self.size[0] / 2 - x, self.size[1] / 2 - y) + rng.uniform(-0.9, 0.9)
        pitch0 = rng.uniform(*self.style["pitch"])
        speed, heading = rng.uniform(0.25, 0.5), rng.uniform(-np.pi, np.pi)
        yaw_rate = rng.uniform(-0.25, 0.25)
        freq = rng.uniform(0.4, 1.6, size=(6, 2))
        phase = rng.uniform(0, 2 * np.pi, size=(6, 2))
        amp = np.array([0.015, 0.015, 0.01, 0.02, 0.015, 0.01])  # metres / radians of hand shake

        def pose(tau):
            j = (amp[:, None] * np.sin(2 * np.pi * freq * tau + phase)).sum(1)
            pos = np.array([x + speed * tau * math.sin(heading) + j[0], y + speed * tau * math.cos(heading) + j[1],
                            z + j[2]])
            return look_pose(pos, yaw0 + yaw_rate * tau + j[3], pitch0 + j[4], j[5])

        return pose


# ------------------------------------------------------------------------------------------------- items
FPS_OUTDOOR = 10.0  # KITTI / Cityscapes frame rate
FPS_INDOOR = 30.0  # ScanNet's


@dataclass(frozen=True)
class WorldSpec:
    """Everything an item's rendering depends on besides its reference (picklable, stable repr)."""

    world: str
    seed: int
    height: int
    width: int
    frame_skip: int = 10  # indoor snippets: frames between snippet frames at 30 fps


def _split_seed(seed: int, split: str) -> int:
    return (int(seed) * 1000003 + zlib.crc32(split.encode())) & 0x7FFFFFFF


@functools.lru_cache(maxsize=8)
def _outdoor(world: str, seed: int) -> OutdoorWorld:
    return OutdoorWorld(world, seed)


@functools.lru_cache(maxsize=64)
def _room(world: str, seed: int) -> IndoorRoom:
    return IndoorRoom(world, seed)


def render_item(spec: WorldSpec, ref: tuple):
    """Render item `ref` = (split, kind, index) of a world -> Sample.

    frames: one labeled view (depth, labels, pose); snippets: 3 consecutive views (poses only, like unlabeled
    video); sequence: frame `index` of one continuous drive (pose only).
    """
    from bss.data.snippets import Sample

    split, kind, index = ref
    sseed = _split_seed(spec.seed, split)
    rng = np.random.default_rng([sseed, int(index)])
    H, W = spec.height, spec.width
    if spec.world in OUTDOOR:
        world = _outdoor(spec.world, sseed)
        K = intrinsics(H, W, world.style["hfov"])
        lane = world.style["lane"]
        if kind == "sequence":  # one drive per split: frame index at 10 Hz, ~9 m/s with gentle speed changes
            along = 60.0 + 0.9 * index + 4.0 * math.sin(index / 40.0)
            lat = lane + 0.3 * math.sin(index / 25.0)
            views, span = [(along, lat, 0.0, 0.0, 0.0, index / FPS_OUTDOOR)], 0.0
        else:
            along0 = rng.uniform(50.0, 3000.0)
            lat0 = lane + rng.uniform(-0.3, 0.3)
            pitch, roll, dyaw = rng.normal(0, 0.01), rng.normal(0, 0.005), rng.normal(0, 0.03)
            step = rng.uniform(0.5, 1.0)  # metres per frame: the baseline the photometric loss needs
            n = 3 if kind == "snippets" else 1
            views = [(along0 + k * step, lat0, pitch + rng.normal(0, 0.003), roll, dyaw + rng.normal(0, 0.004),
                      k / FPS_OUTDOOR) for k in range(n)]
            span = (n - 1) * step
        out = []
        for along, lat, pitch, roll, dyaw, t in views:
            pose = world.camera(along, lat, pitch, roll, dyaw)
            out.append((pose, *render(world.scene(views[0][0], t, span), world.env, K, pose, H, W)))
    else:
        per_room = 2  # views (or snippets) per furnished room
        room = _room(spec.world, _split_seed(sseed, f"room{index // per_room}"))
        K = intrinsics(H, W, room.style["hfov"])
        pose_at = room.trajectory(rng)
        n = 3 if kind == "snippets" else 1
        out = []
        for k in range(n):
            pose = pose_at(k * spec.frame_skip / FPS_INDOOR)
            out.append((pose, *render(room.prims, room.env, K, pose, H, W)))
    poses = np.stack([o[0] for o in out]).astype(np.float32)
    images = np.stack([o[1] for o in out])
    if kind == "frames":
        return Sample(images, K.astype(np.float32), poses, np.stack([o[2] for o in out]), np.stack([o[3] for o in out]))
    return Sample(images, K.astype(np.float32), poses)
