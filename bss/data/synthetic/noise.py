"""Procedural texture building blocks: a lattice hash, value noise, fractal noise and anti-aliased pulses.

Every function is elementwise over arrays of any one shape (texture coordinates `s`, `t` in metres or
lattice units, `footprint` in the same units per pixel) and returns float32 or float64 of that shape.
Octaves and pulses finer than the pixel footprint fade to their mean, so that a surface sampled from two
views at different distances looks nearly the same (the photometric assumption of the paper's eq. (2)).
"""
from __future__ import annotations

import numpy as np


def to_uint32(x) -> np.ndarray:
    """Integer-valued array -> uint32 with wrap-around (negative lattice indices included)."""
    x = np.asarray(x)
    if x.dtype == np.uint32:
        return x
    return x.astype(np.int64).astype(np.uint32) if x.dtype.kind in "iu" else x.astype(np.int32).view(np.uint32)


def lattice_hash(ix, iy, seed) -> np.ndarray:
    """Integer lattice hash -> float32 in [0, 1) (a cheap integer mix; no table, so any seed works)."""
    h = (to_uint32(ix) * np.uint32(374761393) + to_uint32(iy) * np.uint32(668265263)
         + to_uint32(seed) * np.uint32(1442695041))
    h ^= h >> np.uint32(13)
    h *= np.uint32(1274126177)
    h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / 16777216.0)


def value_noise(s: np.ndarray, t: np.ndarray, seed) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1] at lattice spacing 1."""
    fs, ft = np.floor(s), np.floor(t)
    ix, iy = to_uint32(fs), to_uint32(ft)
    one = np.uint32(1)
    us, ut = (s - fs).astype(np.float32), (t - ft).astype(np.float32)
    us = us * us * (3 - 2 * us)
    ut = ut * ut * (3 - 2 * ut)
    seed = to_uint32(seed)
    a = lattice_hash(ix, iy, seed)
    b = lattice_hash(ix + one, iy, seed)
    c = lattice_hash(ix, iy + one, seed)
    d = lattice_hash(ix + one, iy + one, seed)
    return (a + (b - a) * us) * (1 - ut) + (c + (d - c) * us) * ut


def fade(period: float | np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Weight of a pattern of this period (metres): 1 when it spans >= 3 pixels, 0 at <= 1 pixel."""
    return np.clip(period / np.maximum(footprint, 1e-6) * 0.5 - 0.5, 0.0, 1.0)


def fbm(s, t, seed, freq, footprint, octaves=4) -> np.ndarray:
    """Multi-octave value noise in ~[0, 1], octaves below the pixel footprint replaced by their mean."""
    out = np.zeros_like(s)
    amp, total = 1.0, 0.0
    for k in range(octaves):
        f = freq * 2.0 ** k
        w = fade(1.0 / f, footprint)
        out += amp * (0.5 + w * (value_noise(s * f + 17.3 * k, t * f - 5.1 * k, seed + k) - 0.5))
        total += amp
        amp *= 0.55
    return out / total


def pulse(x, period, width, footprint):
    """Box-filtered coverage of a pulse train (pulses [0, width) every period): anti-aliased lines."""
    fw = np.maximum(footprint, 1e-4)

    def integral(y):
        return np.floor(y / period) * width + np.minimum(np.mod(y, period), width)

    return np.clip((integral(x + fw / 2) - integral(x - fw / 2)) / fw, 0.0, 1.0)
