"""KITTI's real odometry trajectories (sequences 00-10) as drives on flat ground, for the stand-in road worlds.

The files (splits/kitti/odometry_poses/, splits/README.md names the source and the licence) hold one
camera-to-world pose of the left camera per frame, 10 Hz: 12 floats a line, the 3x4 matrix row by row, in
the first camera's frame (x right, y down, z forward). `ground_track` turns them into what the flat world
keeps (docs/worlds.md):
- the planar position (KITTI's x and z; our world's x and y, z up) and the heading, exactly;
- the pitch against the road under the car: the camera's pitch plus the road's slope along the drive (the
  height's change over SLOPE_METRES of distance), so the camera's mounting tilt and the body's nods stay,
  while a hill, which the flat ground does not have, does not tilt the view against the ground;
- the roll as the body's fast motion only, minus its 1-s moving trend (a road's bank cannot be told from
  the trajectory);
- not the height: the camera rides at the world's camera height above the flat ground.

All arithmetic here is IEEE (no BLAS, no libm trigonometry; bss.data.synthetic.fpmath), so the rendered
worlds stay the same bits on every x86-64 CPU.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bss.data.realio import SPLITS_DIR, DatasetError
from bss.data.synthetic import fpmath

POSES_DIR = SPLITS_DIR / "kitti" / "odometry_poses"
SEQUENCES = tuple(f"{i:02d}" for i in range(11))
KITTI_HZ = 10.0
TREND_SECONDS = 1.0  # roll keeps what changes faster than this (the body), not the bank of the road
SLOPE_METRES = 10.0  # the road's slope at a frame: its height change from 5 m behind to 5 m ahead


def read_poses(path: str | Path) -> np.ndarray:
    """A KITTI odometry pose file -> camera-to-world (N, 4, 4) float64; DatasetError names a malformed line."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise DatasetError(f"{path}: cannot read the pose file ({err.strerror}); expected KITTI's "
                           "odometry poses, 12 floats a line") from None
    poses = np.tile(np.eye(4), (len(lines), 1, 1))
    for i, line in enumerate(lines):
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            values = []
        if len(values) != 12 or not np.isfinite(values).all():
            raise DatasetError(f"{path}, line {i + 1}: expected 12 finite floats (a 3x4 camera-to-world matrix, "
                               f"row by row), got {line.strip()[:80]!r}")
        poses[i, :3] = np.reshape(values, (3, 4))
    if not len(lines):
        raise DatasetError(f"{path}: no poses; expected one line of 12 floats per frame")
    return poses


def moving_average(x: np.ndarray, half: int, passes: int = 3) -> np.ndarray:
    """`passes` box filters of 2 half + 1 samples along axis 0, the ends held (~ a Gaussian of sd
    sqrt(passes (2 half + 1)^2 - 1) / 12)); sums of shifted copies in a fixed order, so the same bits anywhere."""
    out = np.asarray(x, np.float64)
    for _ in range(passes):
        padded = np.concatenate([np.repeat(out[:1], half, 0), out, np.repeat(out[-1:], half, 0)])
        total = np.zeros_like(out)
        for k in range(2 * half + 1):
            total = total + padded[k:k + len(out)]
        out = total / (2 * half + 1)
    return out


@dataclass(frozen=True)
class GroundTrack:
    """A drive on flat ground, one row per frame at `hz`: our world's frame, x and y on the ground, z up.

    xy (N, 2) metres; heading (N,) radians from +y towards +x, unwrapped (continuous over full turns);
    pitch (N,) > 0 looks down and roll (N,), radians, as bss.data.synthetic.scene.look_pose takes them.
    """

    xy: np.ndarray
    heading: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    hz: float

    def __len__(self) -> int:
        return len(self.xy)

    def distance(self) -> np.ndarray:
        """(N,) metres driven from the first frame."""
        return path_distance(self.xy)

    def resampled(self, hz: float) -> GroundTrack:
        """The same drive at another frame rate: every quantity linearly interpolated in time."""
        duration = (len(self) - 1) / self.hz
        times = np.arange(int(np.floor(duration * hz + 1e-9)) + 1) / hz
        source = times * self.hz
        i = np.minimum(np.floor(source).astype(np.int64), len(self) - 2)
        f = source - i

        def lerp(v):
            f_ = f.reshape((-1,) + (1,) * (v.ndim - 1))
            return v[i] + (v[i + 1] - v[i]) * f_

        return GroundTrack(lerp(self.xy), lerp(self.heading), lerp(self.pitch), lerp(self.roll), float(hz))


def _angles(cam_to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heading, pitch, roll (each (N,)) of camera rotations (N, 3, 3) in our world (z up), such that
    look_pose(pos, heading, pitch, roll) has the same rotation."""
    fwd, right = cam_to_world[:, :, 2], cam_to_world[:, :, 0]
    heading = fpmath.arctan2(fwd[:, 0], fwd[:, 1])
    s, c = fpmath.sincos(heading)
    # R = R0(heading) P(pitch) Q(roll): R0's columns are (c, -s, 0), (0, 0, -1), (s, c, 0), so
    # A = R0^T R has A[1, 2] = sin pitch, A[2, 2] = cos pitch, A[0, 0] = cos roll, A[0, 1] = -sin roll.
    a12 = -fwd[:, 2]
    a22 = s * fwd[:, 0] + c * fwd[:, 1]
    a00 = c * right[:, 0] - s * right[:, 1]
    a01 = c * cam_to_world[:, 0, 1] - s * cam_to_world[:, 1, 1]
    return heading, fpmath.arctan2(a12, a22), fpmath.arctan2(-a01, a00)


def ground_track(poses: np.ndarray, hz: float = KITTI_HZ) -> GroundTrack:
    """KITTI camera-to-world poses (N, 4, 4) -> the drive on flat ground (see the module's docstring)."""
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 4)) or len(poses) < 2:
        raise ValueError(f"poses must be (N >= 2, 4, 4) camera-to-world matrices; got {poses.shape}")
    # KITTI (x right, y down, z forward) -> ours (x, y on the ground, z up): x = x, y = z, z = -y
    to_ours = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    rotation = np.stack([fpmath.matmul3(to_ours, r) for r in poses[:, :3, :3]])
    xy = np.stack([poses[:, 0, 3], poses[:, 2, 3]], 1)
    heading, pitch, roll = _angles(rotation)
    heading = np.concatenate([[heading[0]], heading[0] + np.cumsum(_wrap(np.diff(heading)))])
    pitch = pitch + road_slope(xy, -poses[:, 1, 3])
    roll = roll - moving_average(roll, int(round(TREND_SECONDS * hz / 2)))
    return GroundTrack(xy, heading, pitch, roll, float(hz))


def road_slope(xy: np.ndarray, height: np.ndarray) -> np.ndarray:
    """(N,) radians uphill of a drive's road at each frame: atan of the height's change over SLOPE_METRES of
    distance, centred on the frame (measured over distance, not time, so a standing car keeps its slope)."""
    distance = path_distance(xy)
    keep = np.concatenate([[True], np.diff(distance) > 0])
    if keep.sum() < 2:
        return np.zeros(len(xy))
    at = np.clip(distance[:, None] + np.array([-0.5, 0.5]) * SLOPE_METRES, 0.0, distance[-1])
    ends = np.stack([interp(distance[keep], height[keep], at[:, i]) for i in range(2)], 1)
    run = at[:, 1] - at[:, 0]
    return fpmath.arctan(np.where(run > 0, (ends[:, 1] - ends[:, 0]) / np.where(run > 0, run, 1.0), 0.0))


def interp(x: np.ndarray, y: np.ndarray, at: np.ndarray) -> np.ndarray:
    """y(x) linearly interpolated at `at` (x increasing), written out in IEEE arithmetic."""
    i = np.clip(np.searchsorted(x, at, side="right") - 1, 0, len(x) - 2)
    return y[i] + (y[i + 1] - y[i]) * ((at - x[i]) / (x[i + 1] - x[i]))


def path_distance(xy: np.ndarray) -> np.ndarray:
    """(N,) metres along a planar path xy (N, 2) from its first point."""
    return np.concatenate([[0.0], np.cumsum(fpmath.hypot(*np.diff(xy, axis=0).T))])


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles folded into [-pi, pi)."""
    return angle - 2 * fpmath.PI * np.floor((angle + fpmath.PI) / (2 * fpmath.PI))


@functools.lru_cache(maxsize=16)
def kitti_track(sequence: str) -> GroundTrack:
    """Sequence `sequence` ("00".."10") of the shipped KITTI odometry poses, on flat ground at 10 Hz."""
    if sequence not in SEQUENCES:
        raise ValueError(f"unknown KITTI odometry sequence {sequence!r}; the shipped poses are {list(SEQUENCES)}")
    return ground_track(read_poses(POSES_DIR / f"{sequence}.txt"))
