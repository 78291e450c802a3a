"""How far the image moves between two frames of a snippet, in pixels at the prepared size.

The measure is the median displacement of tracked corners (Shi-Tomasi corners, pyramidal Lucas-Kanade, kept
only where the track comes back within FB_TOLERANCE px when traced backwards): cheap (about 4 ms a pair
at 416x128), and the median ignores a car or a pedestrian crossing a still view. A pair with fewer than
MIN_TRACKS good tracks (a blank wall, a dark or blurred frame) has no motion measure (NaN): such snippets teach
the photometric losses nothing and are dropped as untrackable.

The two constants of the defaults were measured on the rendered worlds through their cameras
(`python -m bench.video_motion`, docs/video.md "Motion"):
- REFERENCE_SHARE: the k world's snippets (KITTI's drives at 10 Hz, prepared at 192x64) move by a median
  1.45 px, 0.76% of the image width, between snippet frames (3.2 px at 416 wide; the cs world at 17 Hz, every
  other frame, 0.92%). The method trains well at that motion, so prepare warns when a video's median is off it
  by more than MOTION_RANGE and suggests the frame step that brings it back.
- STATIC_THRESHOLD: a still camera (one view three times through the world's camera: noise, auto-exposure,
  white balance) measures at most 0.030 px (k) and 0.038 px (cs); the slowest of 48 moving snippets (1 m/s and
  up) 0.59 px (k), 0.67 px (cs). 0.2 px sits between them: 5x the still camera, 3x under the slowest drive.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

REFERENCE_SHARE = 0.0076  # median motion between snippet frames / image width, the k world at 10 Hz
MOTION_RANGE = 2.0  # warn when the median is more than this factor away from the reference
STATIC_THRESHOLD = 0.2  # px at the prepared size: a snippet moving less is a standing camera
MIN_TRACKS = 8
FB_TOLERANCE = 0.5  # px: forward-backward error of a good track
_CORNERS = dict(maxCorners=100, qualityLevel=0.01, blockSize=3)
_LK = dict(winSize=(11, 11), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.01))


def gray(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) uint8 grey, what the tracker reads."""
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def pair_motion(a: np.ndarray, b: np.ndarray) -> float:
    """Median displacement (px) of corners of grey frame `a` tracked into grey frame `b`, both (H, W) uint8;
    NaN when fewer than MIN_TRACKS corners track both ways."""
    h, w = a.shape
    corners = cv2.goodFeaturesToTrack(a, minDistance=max(2, w // 64), **_CORNERS)
    if corners is None or len(corners) < MIN_TRACKS:
        return math.nan
    ahead, ok, _ = cv2.calcOpticalFlowPyrLK(a, b, corners, None, **_LK)
    back, ok_back, _ = cv2.calcOpticalFlowPyrLK(b, a, ahead, None, **_LK)
    good = (ok[:, 0] == 1) & (ok_back[:, 0] == 1) & (np.linalg.norm((back - corners)[:, 0], axis=1) < FB_TOLERANCE)
    if good.sum() < MIN_TRACKS:
        return math.nan
    return float(np.median(np.linalg.norm((ahead - corners)[good, 0], axis=1)))


def snippet_motion(pairs: np.ndarray, step: int) -> np.ndarray:
    """Motion of each snippet of a recording from its pair motions.

    pairs: (n - step,) motion between frames i and i + step. The snippet centred on frame c (c in [step,
    n - step)) moves by the smaller of its two pairs, (c - step, c) and (c, c + step): both source frames must
    have moved for the snippet to teach depth. Returns (n - 2 step,) float; NaN where either pair is untracked.
    """
    return np.minimum(pairs[:-step], pairs[step:]) if len(pairs) > step else np.zeros(0)


def suggested_step(step: int, median: float, width: int) -> int | None:
    """The frame step that brings a median motion of `median` px near the reference, or None when it is
    within MOTION_RANGE of it already. Motion grows about linearly with the step."""
    reference = REFERENCE_SHARE * width
    if not math.isfinite(median) or median <= 0 or reference / MOTION_RANGE <= median <= reference * MOTION_RANGE:
        return None
    return max(1, int(round(step * reference / median)))
