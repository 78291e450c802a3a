"""Materials (procedural albedo in each object's own coordinates) and Lambertian shading of ray hits.

Textures live in each primitive's local frame (world frame for the ground and room planes), so a static
surface has the same albedo from every view; with a fixed light the shaded colour is view-independent too.
A material is a function `(Surface, Environment) -> albedo (N, 3) float32`, picked by the id in the
primitive's `mat` column (`MATERIALS`).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from bss.data.synthetic import fpmath
from bss.data.synthetic.noise import fade, fbm, lattice_hash, pulse
from bss.data.synthetic.scene import CYL, PLANE, Environment

# material ids (the `mat` column); what `param` means for each is in its function's docstring
NOISE, FACADE, STRIPES, PLANKS, TILES, ROAD, GLASS, LEAVES, SPINES, SOFT, TWO_TONE = range(11)


@dataclass(frozen=True)
class Surface:
    """N surface samples (pixels) for a material to colour; every field's first axis is N."""

    s: np.ndarray  # (N,) texture coordinate across the face, metres (around the side of a cylinder)
    t: np.ndarray  # (N,) texture coordinate up the face (across it on top and bottom faces), metres
    axis: np.ndarray  # (N,) local axis nearest the face normal: 0 x, 1 y, 2 z (tops and bottoms)
    footprint: np.ndarray  # (N,) metres per pixel on the surface, for anti-aliasing
    colour: np.ndarray  # (N, 3) primary colour in [0, 1]
    colour2: np.ndarray  # (N, 3) secondary colour (grout, windows, markings, lower part)
    param: np.ndarray  # (N,) float32 the material's parameter (a period, frequency or height)
    seed: np.ndarray  # (N,) texture seed of the primitive
    point: np.ndarray  # (N, 3) world coordinates of the hit, metres

    def __post_init__(self):
        n = len(self.s)
        for field in fields(self):
            shape = np.shape(getattr(self, field.name))
            expected = (n, 3) if field.name in ("colour", "colour2", "point") else (n,)
            if shape != expected:
                raise ValueError(f"Surface.{field.name}: expected shape {expected} (N = {n}), got {shape}")

    def rows(self, start: int, stop: int) -> "Surface":
        """Samples start..stop-1 (views, not copies)."""
        return Surface(*(getattr(self, field.name)[start:stop] for field in fields(self)))


def _noise(sf: Surface, env: Environment):
    """Mottled colour; param: frequency (1/metres)."""
    n = fbm(sf.s * sf.param, sf.t * sf.param, sf.seed, 1.0, sf.footprint * sf.param)
    return sf.colour * (0.55 + 0.9 * n)[:, None]


def _soft(sf: Surface, env: Environment):
    """Low-contrast paint / plaster (walls, ceilings); param: frequency (1/metres)."""
    n = fbm(sf.s * sf.param, sf.t * sf.param, sf.seed, 1.0, sf.footprint * sf.param, octaves=5)
    return sf.colour * (0.8 + 0.4 * n)[:, None]


def _two_tone(sf: Surface, env: Environment):
    """colour above, colour2 below local height param on the sides (car body over tyres, shirt over trousers)."""
    n = (0.7 + 0.6 * fbm(sf.s * 4.0, sf.t * 4.0, sf.seed, 1.0, sf.footprint * 4.0, octaves=3))[:, None]
    # t < param, anti-aliased
    below = (1.0 - pulse(sf.t - sf.param, 1e6, 1e3, sf.footprint))[:, None] * (sf.axis != 2)[:, None]
    return (sf.colour + (sf.colour2 - sf.colour) * below) * n


def _leaves(sf: Surface, env: Environment):
    """Foliage and grass: colour patches over colour2; param: frequency (1/metres)."""
    n = fbm(sf.s * sf.param, sf.t * sf.param, sf.seed, 1.0, sf.footprint * sf.param, octaves=5)
    m = np.clip((n - 0.35) * 2.5, 0, 1)[:, None]
    return sf.colour2 + (sf.colour - sf.colour2) * m


def _facade(sf: Surface, env: Environment):
    """Building front: window grid (period param metres) over a noisy wall; roofs/sides plain."""
    s, t, foot = sf.s, sf.t, sf.footprint
    base = sf.colour * (0.75 + 0.5 * fbm(s * 0.7, t * 0.7, sf.seed, 1.0, foot * 0.7))[:, None]
    px = sf.param
    pz = sf.param * 1.1
    win = pulse(s + 0.3 * px, px, 0.5 * px, foot) * pulse(t - 0.35 * pz, pz, 0.55 * pz, foot)
    win = win * (sf.axis != 2) * (t > 1.0)
    lit = lattice_hash(np.floor(s / px), np.floor(t / pz), sf.seed)[:, None]
    wcol = sf.colour2 * (0.6 + 0.8 * lit)
    return base + (wcol - base) * win[:, None]


def _stripes(sf: Surface, env: Environment):
    """Vertical slats/folds along s with period param."""
    k = pulse(sf.s, sf.param, 0.5 * sf.param, sf.footprint)[:, None]
    n = (0.85 + 0.3 * fbm(sf.s * 3, sf.t * 3, sf.seed, 1.0, sf.footprint * 3))[:, None]
    return (sf.colour2 + (sf.colour - sf.colour2) * k) * n


def _planks(sf: Surface, env: Environment):
    """Wood: planks of width param along t with per-plank tone and grain along s."""
    s, t, foot, param = sf.s, sf.t, sf.footprint, sf.param
    idx = np.floor(t / param)
    tone = lattice_hash(idx, idx * 3 + 1, sf.seed)
    w = fade(param, foot)
    grain = fbm(s * 0.6, t * 25, sf.seed, 1.0, np.maximum(foot * 25, foot * 0.6), octaves=3)
    gap = pulse(t, param, 0.08 * param, foot)
    v = 0.85 + 0.3 * w * (tone - 0.5) + 0.35 * (grain - 0.5)
    return (sf.colour * v[:, None]) * (1 - 0.5 * gap[:, None])


def _tiles(sf: Surface, env: Environment):
    """Square tiles of size param with grout lines of colour colour2 (outdoors: laid along the road)."""
    s, t, foot, param = sf.s, sf.t, sf.footprint, sf.param
    if env.road is not None and env.room is None:
        s, t = env.road.road_coords(sf.point)
    g = np.maximum(pulse(s, param, 0.08 * param, foot), pulse(t, param, 0.08 * param, foot))[:, None]
    tone = (0.85 + 0.3 * lattice_hash(np.floor(s / param), np.floor(t / param), sf.seed) * fade(param, foot))[:, None]
    n = (0.85 + 0.3 * fbm(s * 2, t * 2, sf.seed, 1.0, foot * 2))[:, None]
    return (sf.colour * tone * n) * (1 - g) + sf.colour2 * g


def _road(sf: Surface, env: Environment):
    """Asphalt with lane markings (colour2) from the road layout (dashed centre line, solid edges)."""
    p, foot = sf.point, sf.footprint
    along, lat = env.road.road_coords(p)
    base = sf.colour * (0.7 + 0.6 * fbm(p[:, 0] * 2, p[:, 1] * 2, sf.seed, 1.0, foot * 2))[:, None]
    mark = np.zeros_like(foot)
    for line, dashed in env.road.markings:
        near = np.nonzero(np.abs(lat - line) < 0.1 + foot)[0]  # only pixels the line can touch
        m = pulse(lat[near] - line + 0.075, 1e6, 0.15, foot[near])
        if dashed:
            m = m * pulse(along[near], 6.0, 3.0, foot[near])
        mark[near] = np.maximum(mark[near], m)
    return base + (sf.colour2 - base) * mark[:, None]


def _glass(sf: Surface, env: Environment):
    """Windows / screens / mirrors: smooth soft blotches (low-contrast, glass-like)."""
    return sf.colour * (0.8 + 0.4 * fbm(sf.s * 1.5, sf.t * 1.5, sf.seed, 1.0, sf.footprint * 1.5))[:, None]


def _spines(sf: Surface, env: Environment):
    """Book spines: vertical strips (width param) of random colours, shelf boards of colour2 every 0.4 m."""
    idx = np.floor(sf.s / sf.param)
    w = fade(sf.param, sf.footprint)[:, None]
    rnd = np.stack([lattice_hash(idx, idx, sf.seed + c) for c in range(3)], -1)
    spine = 0.5 * sf.colour + w * (rnd * 0.9 - 0.45 + 0.5 * sf.colour) + (1 - w) * 0.45 * sf.colour
    board = pulse(sf.t, 0.4, 0.05, sf.footprint)[:, None]
    return spine * (1 - board) + sf.colour2 * board


MATERIALS = {NOISE: _noise, FACADE: _facade, STRIPES: _stripes, PLANKS: _planks, TILES: _tiles, ROAD: _road,
             GLASS: _glass, LEAVES: _leaves, SPINES: _spines, SOFT: _soft, TWO_TONE: _two_tone}


def texture_coords(kind, local_point, local_normal):
    """Texture coordinates (s, t) in metres and the face axis (N,) from local hit points and normals (N, 3)."""
    a0, a1, a2 = np.abs(local_normal[:, 0]), np.abs(local_normal[:, 1]), np.abs(local_normal[:, 2])
    axis = np.where((a2 >= a0) & (a2 >= a1), 2, np.where(a0 >= a1, 0, 1))
    s = np.where(axis == 0, local_point[:, 1], local_point[:, 0])
    t = np.where(axis == 2, local_point[:, 1], local_point[:, 2])
    cyl = (kind == CYL) & (axis != 2)
    if cyl.any():  # around the side: arc length
        rad = fpmath.hypot(local_point[cyl, 0], local_point[cyl, 1])
        s[cyl] = fpmath.arctan2(local_point[cyl, 1], local_point[cyl, 0]) * rad
    return s, t, axis


def shade(prims: dict, env: Environment, ids, points, normals, rays, depth, focal) -> np.ndarray:
    """Lit colour (N, 3) float32 of N ray hits.

    ids: (N,) primitive rows hit; points: (N, 3) float64 world hits; normals: (N, 3) world unit normals;
    rays: (N, 3) world ray directions (camera z = 1); depth: (N,) camera z; focal: K[0, 0] in pixels.
    """
    kind, mat = prims["kind"][ids], prims["mat"][ids]
    yaw = prims["yaw"][ids]
    sy, cy = fpmath.sincos(-yaw)
    q = (points - np.where((kind == PLANE)[:, None], 0.0, prims["center"][ids])).astype(np.float32)
    cy, sy = cy.astype(np.float32), sy.astype(np.float32)
    n, d = normals, rays
    local_point = np.stack([cy * q[:, 0] - sy * q[:, 1], sy * q[:, 0] + cy * q[:, 1], q[:, 2]], -1)
    local_normal = np.stack([cy * n[:, 0] - sy * n[:, 1], sy * n[:, 0] + cy * n[:, 1], n[:, 2]], -1)
    s, t, axis = texture_coords(kind, local_point, local_normal)
    dlen = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2)
    cos = np.abs(d[:, 0] * n[:, 0] + d[:, 1] * n[:, 1] + d[:, 2] * n[:, 2]) / dlen
    foot = depth * dlen / np.float32(focal) / np.sqrt(np.maximum(cos, 0.15))  # metres per pixel on the surface
    # group pixels by material once, so each material works on contiguous slices
    order = np.argsort(mat, kind="stable")
    ids_o, mat_o = ids[order], mat[order]
    surface = Surface(s[order], t[order], axis[order], foot[order], prims["col"][ids_o], prims["col2"][ids_o],
                      prims["param"][ids_o].astype(np.float32), prims["seed"][ids_o], points[order])
    albedo = np.empty_like(surface.colour)
    bounds = np.searchsorted(mat_o, np.arange(len(MATERIALS) + 1))
    for m in range(len(MATERIALS)):
        a, b = bounds[m], bounds[m + 1]
        if b > a:
            albedo[a:b] = MATERIALS[m](surface.rows(a, b), env)
    albedo[order] = albedo.copy()
    light = env.light
    L = np.asarray(light.direction, np.float32)
    L = L / fpmath.norm3(L)
    lam = np.clip(fpmath.dot3(n, L), 0, 1)[:, None]
    shading = light.ambient + (1 - light.ambient) * lam * np.asarray(light.tint, np.float32)
    return (albedo * shading).astype(np.float32)
