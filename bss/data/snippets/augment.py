"""The paper's augmentations of a prepared item: zoom-and-crop with the intrinsics it implies, and the mirror
image with the intrinsics and poses of the mirrored world."""
from __future__ import annotations

import cv2
import numpy as np

from bss.data.snippets.layout import Sample


def scale_crop(sample: Sample, scale: float, x0: int, y0: int, smooth_depth: bool = False) -> Sample:
    """Zoom by `scale` >= 1 and crop back to (H, W) at (x0, y0), updating K (the paper's augmentation).

    cv2.resize maps pixel centres as u' = (u + 0.5) * s - 0.5, so c' = (c + 0.5) * s - 0.5 - offset, f' = f * s.
    Images are resized bilinearly, labels with pixel-centre-exact nearest neighbour (no invented values), and
    depth so too unless `smooth_depth` (a network's prediction, as the teacher's maps: bilinearly, as the
    network would have predicted it on the zoomed image).
    """
    T, H, W, _ = sample.images.shape
    h2, w2 = int(round(H * scale)), int(round(W * scale))
    sx, sy = w2 / W, h2 / H
    if not (0 <= x0 <= w2 - W and 0 <= y0 <= h2 - H):
        raise ValueError(f"crop offset ({x0}, {y0}) outside the zoomed image {w2}x{h2}")

    def zoom(a, interp):
        return np.stack([cv2.resize(x, (w2, h2), interpolation=interp)[y0:y0 + H, x0:x0 + W] for x in a])

    K = np.asarray(sample.intrinsics, np.float32).copy()
    K[0, 0] *= sx
    K[1, 1] *= sy
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5 - x0
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5 - y0
    depth = sample.depth
    if depth is not None and depth.shape[1:] == (H, W):
        depth = (zoom(np.asarray(depth, np.float32), cv2.INTER_LINEAR) if smooth_depth else
                 zoom(depth, cv2.INTER_NEAREST_EXACT))
    labels = zoom(sample.labels, cv2.INTER_NEAREST_EXACT) if sample.labels is not None else None
    return Sample(zoom(sample.images, cv2.INTER_LINEAR), K, sample.poses, depth, labels)


def mirror(sample: Sample) -> Sample:
    """The snippet seen in a mirror: every frame flipped left-right, with K and the poses of that world.

    Column u goes to W - 1 - u, so cx' = W - 1 - cx. The mirror world is the true one with x negated
    (M = diag(-1, 1, 1)): a camera-to-world pose [R | t] becomes [M R M | M t], which keeps R a rotation and
    turns every left turn into a right one. Depth is unchanged, only flipped.
    """
    W = sample.images.shape[2]
    K = np.asarray(sample.intrinsics, np.float32).copy()
    K[0, 2] = W - 1 - K[0, 2]
    poses = sample.poses
    if poses is not None:
        M = np.diag(np.array([-1.0, 1.0, 1.0, 1.0], dtype=np.asarray(poses).dtype))
        poses = M @ np.asarray(poses) @ M
    flip = lambda a: None if a is None else np.ascontiguousarray(np.flip(a, axis=2))  # axis 2 is W in all three
    return Sample(flip(sample.images), K, poses, flip(sample.depth), flip(sample.labels))
