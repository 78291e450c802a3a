"""Each stand-in dataset's camera: what turns the renderer's radiance into the stored 8-bit frames.

The renderer's surfaces look the same from every view, so a network's mistake on one is the same in every
frame. A real camera's errors move with the image instead: its auto-exposure follows the scene with a lag and
hunts, its white balance drifts, its sensor adds noise that is new every frame, motion blurs the image along the
flow during the exposure, the lens darkens the corners and the sun flares into it, and bright windows and sky
saturate and bloom. `expose` applies these to the views of one item in that order (optics, exposure, sensor,
read-out); each dataset's values and their sources are in `CAMERAS` and docs/worlds.md. Depth, labels and poses
are untouched.

Everything is numpy +, -, *, / and sqrt (and bss.data.synthetic.fpmath), so a camera frame has the same bytes
on every x86-64 CPU, as the renderer's: random numbers are uniform draws (bit operations), the Gaussian noise is
the Irwin-Hall sum of four of them, and the metering sums integers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bss.data.synthetic import fpmath

_STREAM = 0xCA3E  # the camera's own random stream: a camera does not move anything the renderer draws


@dataclass(frozen=True)
class Camera:
    """One dataset's camera. Fractions are of the signal; times in seconds; pixel values in [0, 1]."""

    model: str  # the real camera it stands in for (docs/worlds.md gives the sources)
    exposure_s: float  # shutter time: the image integrates the motion of this long before the frame's time
    key: float  # the mean (centre-weighted) brightness the auto-exposure aims the metered image at
    ae_lag: float  # share of the auto-exposure's error left after one video frame (0: instant)
    ae_hunt: float  # amplitude of the auto-exposure's slow error around its target (hunting, scene changes)
    wb_drift: float  # amplitude of the white balance's per-channel error, new every frame
    read_noise: float  # sensor noise: sigma^2 = read_noise^2 + shot_noise * signal
    shot_noise: float
    vignetting: float  # brightness lost in the image corners (cos^4 falloff and the lens's own)
    flare: float  # veiling glare when the camera faces the sun (outdoor worlds; 0 indoors)
    bloom: float  # share of the light above saturation that spreads into the neighbouring pixels
    tone: float  # highlight compression of the read-out curve (0: linear, clipped at 1; cs's tone-mapped HDR)


CAMERAS = {
    # KITTI: Point Grey Flea2 FL2-14S3C-C, 1/2" Sony ICX267 CCD, global shutter, 10 Hz, auto-exposure with the
    # shutter held to 2 ms or less (Geiger et al., IJRR 2013); its wide 4 mm lens darkens the corners visibly
    # and the sky saturates under the ground-metered exposure.
    "k": Camera(model="Point Grey Flea2 (KITTI)", exposure_s=0.002, key=0.42, ae_lag=0.5, ae_hunt=0.05,
                wb_drift=0.01, read_noise=0.012, shot_noise=0.0008, vignetting=0.35, flare=0.35, bloom=0.2,
                tone=0.0),
    # Cityscapes: automotive OnSemi AR0331 1/3" CMOS, 17 Hz, 16-bit HDR tone-mapped to the 8-bit images
    # (Cordts et al., CVPR 2016): highlights compress instead of clipping; a narrower lens vignettes less.
    "cs": Camera(model="OnSemi AR0331 HDR (Cityscapes)", exposure_s=0.004, key=0.33, ae_lag=0.4, ae_hunt=0.05,
                 wb_drift=0.01, read_noise=0.008, shot_noise=0.0005, vignetting=0.2, flare=0.2, bloom=0.1,
                 tone=0.6),
    # ScanNet: the iPad Air 2's colour camera at 30 Hz under indoor light, auto-exposure and white balance on
    # (Dai et al., CVPR 2017): long exposures blur the hand-held motion; windows saturate and bloom.
    "sn": Camera(model="iPad Air 2 colour camera (ScanNet)", exposure_s=0.02, key=0.45, ae_lag=0.8, ae_hunt=0.08,
                 wb_drift=0.02, read_noise=0.015, shot_noise=0.001, vignetting=0.25, flare=0.0, bloom=0.3,
                 tone=0.0),
    # SUN RGB-D: the colour cameras of Kinect v1, Asus Xtion, Intel RealSense and Kinect v2 (Song et al.,
    # CVPR 2015): low-cost sensors, noisier, with a stronger white-balance error and vignetting.
    "sun": Camera(model="Kinect v1 / Xtion / RealSense colour (SUN RGB-D)", exposure_s=0.03, key=0.45, ae_lag=0.8,
                  ae_hunt=0.1, wb_drift=0.03, read_noise=0.02, shot_noise=0.0015, vignetting=0.3, flare=0.0,
                  bloom=0.3, tone=0.0),
}

_HUNT_TERMS = 3  # sinusoids of the auto-exposure's slow error
_HUNT_HZ = (0.1, 1.0)  # their frequencies
_FLARE_VEIL = 0.25  # share of the flare spread evenly over the frame (the rest is a glow around the sun)
_BLUR_TAPS_MAX = 9  # samples along the blur path at most


@dataclass(frozen=True)
class View:
    """One rendered view as the camera sees it: linear radiance (H, W, 3) float32, depth (H, W) metres (0 =
    sky), camera-to-world pose (4, 4) at the frame's time and at the frame before it (the exposure's motion)."""

    radiance: np.ndarray
    depth: np.ndarray
    pose: np.ndarray
    earlier_pose: np.ndarray
    time_s: float  # the frame's time on the item's clock


def camera_rng(*seed: int) -> np.random.Generator:
    """The camera's random stream for an item (or a drive), apart from the renderer's."""
    return np.random.default_rng([*seed, _STREAM])


def quantise(image: np.ndarray) -> np.ndarray:
    """[0, 1] float image -> uint8, rounded to nearest."""
    return np.clip(image * 255 + 0.5, 0, 255).astype(np.uint8)


def hunting(camera: Camera, rng: np.random.Generator):
    """The auto-exposure's slow relative error e(t), a sum of sinusoids with random phases and rates."""
    freq = _HUNT_HZ[0] + (_HUNT_HZ[1] - _HUNT_HZ[0]) * rng.random(_HUNT_TERMS)
    phase = 2 * fpmath.PI * rng.random(_HUNT_TERMS)
    amp = camera.ae_hunt / _HUNT_TERMS

    def error(t: float) -> float:
        return float(amp * fpmath.sin(2 * fpmath.PI * freq * t + phase).sum())

    return error


def expose(camera: Camera, views: list[View], K: np.ndarray, fps: float, frames_between: int,
           rng: np.random.Generator, hunt=None, sun: tuple | None = None) -> np.ndarray:
    """The stored frames (n, H, W, 3) uint8 of consecutive views `views`, `frames_between` video frames apart
    at `fps`, through `camera`. `hunt`: the auto-exposure's slow error e(t) (default: drawn from `rng`, as for
    an item of its own); `sun`: direction towards the sun, world frame (outdoors), for the flare."""
    hunt = hunting(camera, rng) if hunt is None else hunt
    H, W = views[0].depth.shape
    falloff = _vignette(camera, H, W)
    metering = _metering_weights(H, W)
    out, meter = [], None
    for view in views:
        light = motion_blur(view, K, camera.exposure_s * fps)
        if sun is not None and camera.flare > 0:
            light = light + flare(camera, view.pose, K, sun, H, W)
        light = light * falloff
        target = camera.key / _metered(light, metering)
        # auto-exposure: the gain closes `1 - ae_lag` of its gap to the target every video frame
        if meter is None:
            meter = target
        else:
            left = 1.0
            for _ in range(frames_between):
                left *= camera.ae_lag
            meter = target + left * (meter - target)
        gain = meter * (1 + hunt(view.time_s))
        white = 1 + camera.wb_drift * (2 * rng.random(3, dtype=np.float32) - 1)
        signal = light * np.float32(gain) * white
        if camera.bloom > 0 and (signal > 1).any():
            signal = signal + np.float32(camera.bloom) * _spread(np.maximum(signal - 1, 0))
        sigma = np.sqrt(np.float32(camera.read_noise * camera.read_noise)
                        + np.float32(camera.shot_noise) * np.minimum(np.maximum(signal, 0), 1))
        signal = signal + sigma * _gaussian(rng, signal.shape)
        out.append(quantise(_read_out(camera, np.maximum(signal, 0))))
    return np.stack(out)


def motion_blur(view: View, K: np.ndarray, fraction: float) -> np.ndarray:
    """The radiance (H, W, 3) integrated over the exposure: `fraction` of the way from the frame's camera back to
    the earlier one, sampled along each pixel's flow (the camera's motion; a moving object's own is left out)."""
    depth = view.depth
    H, W = depth.shape
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], -1)
    R1, R0 = view.pose[:3, :3], view.earlier_pose[:3, :3]
    rotation = fpmath.matmul3(R0.T, R1)  # this camera -> the earlier one
    shift = fpmath.rotate(view.pose[:3, 3] - view.earlier_pose[:3, 3], R0.T)
    sky = depth <= 0
    points = rays * np.where(sky, 1.0, depth)[..., None]
    moved = fpmath.rotate(points, rotation) + np.where(sky[..., None], 0.0, shift)  # sky: at infinity
    z = moved[..., 2]
    ahead = z > 1e-3
    safe = np.where(ahead, z, 1.0)
    du = np.where(ahead, fx * moved[..., 0] / safe + cx - u, 0.0)
    dv = np.where(ahead, fy * moved[..., 1] / safe + cy - v, 0.0)
    longest = float(np.sqrt(du * du + dv * dv).max()) * abs(fraction)
    taps = min(_BLUR_TAPS_MAX, 2 + int(longest))
    if longest < 0.05:
        return view.radiance
    acc = np.zeros_like(view.radiance)
    for j in range(taps):
        s = fraction * j / (taps - 1)  # the point seen at time t - s * dt is where the flow carries it
        acc += _bilinear(view.radiance, u + s * du, v + s * dv)
    return acc * np.float32(1.0 / taps)


def flare(camera: Camera, pose: np.ndarray, K: np.ndarray, sun: tuple, H: int, W: int) -> np.ndarray:
    """Veiling glare (H, W, 1) when the sun is ahead: a glow around its image point (in view or not) and a
    veil over the frame, both growing as the camera faces it."""
    toward = np.asarray(sun, np.float64) / fpmath.norm3(np.asarray(sun, np.float64))
    s = fpmath.rotate(toward, pose[:3, :3].T)  # in the camera frame
    if s[2] <= 0:
        return np.zeros((H, W, 1), np.float32)
    f = float(K[0, 0])
    us, vs = f * s[0] / s[2] + K[0, 2], f * s[1] / s[2] + K[1, 2]
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    r2 = (u - us) * (u - us) + (v - vs) * (v - vs)
    facing = s[2] * s[2]
    glow = (1 - _FLARE_VEIL) * f * f / (f * f + 4 * r2) + _FLARE_VEIL
    return (camera.flare * facing * glow)[..., None].astype(np.float32)


def _vignette(camera: Camera, H: int, W: int) -> np.ndarray:
    """Relative illumination (H, W, 1): 1 at the centre, 1 - vignetting in the corners (a quartic falloff)."""
    u, v = np.meshgrid(np.linspace(-1, 1, W), np.linspace(-1, 1, H))
    r2 = (u * u + v * v) / 2  # 1 in the corners
    return (1 - camera.vignetting * (0.5 * r2 + 0.5 * r2 * r2))[..., None].astype(np.float32)


def _metering_weights(H: int, W: int) -> np.ndarray:
    """Centre-weighted integer metering weights (H, W), the lower half heavier (cameras meter the scene, not the
    sky)."""
    u, v = np.meshgrid(np.linspace(-1, 1, W), np.linspace(-1, 1, H))
    w = (1.5 - 0.5 * (u * u + v * v)) * (1 + 0.5 * (v > 0))
    return np.round(w * 256).astype(np.int64)


def _metered(light: np.ndarray, weights: np.ndarray) -> float:
    """The weighted mean luminance of `light` (H, W, 3), summed as integers so that no summation order shows."""
    lum = light[..., 0] * 0.2126 + light[..., 1] * 0.7152 + light[..., 2] * 0.0722
    fixed = np.round(np.minimum(lum, 64) * 65536).astype(np.int64)
    return max(int((fixed * weights).sum()) / int(weights.sum()) / 65536, 1e-3)


def _spread(excess: np.ndarray) -> np.ndarray:
    """A wide blur (H, W, 3) of the light above saturation: three passes of a 5-tap binomial, rows then columns."""
    out = excess
    for _ in range(3):
        for axis in (0, 1):
            out = _binomial(out, axis)
    return out


def _binomial(image: np.ndarray, axis: int) -> np.ndarray:
    """(1 4 6 4 1) / 16 along `axis`, edges repeated; fixed order of additions."""
    n = image.shape[axis]
    padded = np.concatenate([np.take(image, [0, 0], axis), image, np.take(image, [n - 1, n - 1], axis)], axis)
    part = [np.take(padded, np.arange(k, k + n), axis) for k in range(5)]
    total = part[0] + part[4] + np.float32(4) * (part[1] + part[3]) + np.float32(6) * part[2]
    return total * np.float32(1 / 16)


def _gaussian(rng: np.random.Generator, shape) -> np.ndarray:
    """Unit-variance noise: the sum of four uniforms, centred and scaled (Irwin-Hall; exact arithmetic)."""
    u = rng.random((4, *shape), dtype=np.float32)
    return (u[0] + u[1] + u[2] + u[3] - np.float32(2)) * np.float32(1.7320508075688772)


def _read_out(camera: Camera, signal: np.ndarray) -> np.ndarray:
    """The read-out curve: linear and clipped at 1, or with a highlight shoulder (1 + tone) x / (1 + tone x)."""
    if camera.tone == 0:
        return np.minimum(signal, 1)
    t = np.float32(camera.tone)
    return np.minimum((1 + t) * signal / (1 + t * signal), 1)


def _bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """image (H, W, C) sampled at float pixel coordinates x, y (H, W), edges repeated."""
    H, W, C = image.shape
    x = np.minimum(np.maximum(x, 0), W - 1)
    y = np.minimum(np.maximum(y, 0), H - 1)
    x0 = np.minimum(x.astype(np.int64), W - 2)  # floor: the coordinates are >= 0
    y0 = np.minimum(y.astype(np.int64), H - 2)
    ax = (x - x0).astype(np.float32).reshape(-1, 1)
    ay = (y - y0).astype(np.float32).reshape(-1, 1)
    flat = image.reshape(-1, C)
    i = (y0 * W + x0).reshape(-1)
    top = flat[i] * (1 - ax) + flat[i + 1] * ax
    bottom = flat[i + W] * (1 - ax) + flat[i + W + 1] * ax
    return (top * (1 - ay) + bottom * ay).reshape(H, W, C)
