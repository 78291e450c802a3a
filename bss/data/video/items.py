"""Loading one prepared item of a video dataset (the SplitSource loaders; picklable, for prepare's workers).

A snippet item is (recording path, (ref, ref, ref), (crc, crc, crc)): the frames t - step, t, t + step in time
order, as every source's snippets (the middle frame is the target), each a frame reference of
decode.read_frame with the CRC-32 prepare's scan recorded. A test item is (recording path, ref, crc, labels
file or "", depth file or "").
"""
from __future__ import annotations

import numpy as np

from bss.data.classes import VOID
from bss.data.snippets import Sample
from bss.data.video.annotations import read_depth, read_labels
from bss.data.video.calibration import Geometry
from bss.data.video.decode import read_frame

_CACHE: dict[tuple, np.ndarray] = {}  # prepared frames of the last few items: neighbours share frames
_CACHE_FRAMES = 16


def _prepared(geometry: Geometry, path: str, ref, crc: int) -> np.ndarray:
    key = (path, ref, crc, geometry)
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_FRAMES:
            del _CACHE[next(iter(_CACHE))]
        _CACHE[key] = geometry.image(read_frame(path, ref, crc))
    return _CACHE[key]


def load_snippet(item: tuple, *, geometry: Geometry) -> Sample:
    """A snippet item -> Sample (3, H, W, 3) with the prepared intrinsics; no poses, depth or labels."""
    path, refs, crcs = item
    images = np.stack([_prepared(geometry, path, ref, crc) for ref, crc in zip(refs, crcs)])
    return Sample(images=images, intrinsics=geometry.intrinsics())


def load_test(item: tuple, *, geometry: Geometry, classes: int, labels: bool, depth: bool) -> Sample:
    """A test item -> Sample of one frame, with labels (all void where the frame has none) when `labels`, and
    depth at the prepared size (0 where it has none) when `depth`."""
    path, ref, crc, label_file, depth_file = item
    H, W = geometry.size
    image = geometry.image(read_frame(path, ref, crc))
    out_labels = out_depth = None
    if labels:
        out_labels = (geometry.nearest(read_labels(label_file, geometry.source_size, classes), VOID) if label_file
                      else np.full((H, W), VOID, np.uint8))[None]
    if depth:
        out_depth = (geometry.nearest(read_depth(depth_file, geometry.source_size), 0.0) if depth_file
                     else np.zeros((H, W), np.float32))[None]
    return Sample(images=image[None], intrinsics=geometry.intrinsics(), depth=out_depth, labels=out_labels)
