"""The frames `python -m bss.predict` reads: image files, folders of frames (in name order) and video files,
each checked when it is opened, before any network runs, then decoded one frame at a time."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from bss.data.realio import DatasetError, read_rgb
# the same files as a `source: video` dataset reads, in the same order (digits compared as numbers)
from bss.data.video.decode import FRAME_SUFFIXES as IMAGE_SUFFIXES, VIDEO_SUFFIXES, recording

DEFAULT_FPS = 30.0  # a video whose container records no frame rate is written back at this one
FRAME_DIGITS = 6  # a video's frame stems: 000000, 000001, ...


@dataclass(frozen=True)
class Source:
    """One INPUT: an image, a folder of frames or a video."""

    path: Path
    kind: str  # "image", "folder" or "video"
    images: tuple[Path, ...]  # the image files of an image or a folder, in order; () for a video
    count: int  # its frames (a video's as its container says: for the progress bar only)
    fps: float  # a video's frame rate; 0 for images

    @property
    def name(self) -> str:
        """The name of its output folder: a file's stem, a folder's name."""
        return self.path.name if self.kind == "folder" else self.path.stem


def _video(path: Path) -> Source:
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise DatasetError(f"{path}: cannot open the video (not a format OpenCV's FFmpeg decodes, or damaged)")
        if not capture.read()[0]:
            raise DatasetError(f"{path}: the video holds no frame that decodes (empty or damaged)")
        fps = capture.get(cv2.CAP_PROP_FPS)
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        capture.release()
    return Source(path, "video", (), max(count, 1), fps if fps > 0 else DEFAULT_FPS)


def open_source(path: str | Path) -> Source:
    """The Source at `path`, or DatasetError naming it: missing, a folder without images, a video that does not
    open or holds no frame, an image OpenCV has no decoder for, or a file of another kind."""
    path = Path(path)
    kinds = f"an image ({', '.join(IMAGE_SUFFIXES)}), a folder of them or a video ({', '.join(VIDEO_SUFFIXES)})"
    if path.is_dir():
        if not any(p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES for p in path.iterdir()):
            raise DatasetError(f"{path}: the folder holds no images ({', '.join(IMAGE_SUFFIXES)}); "
                               f"{sum(1 for _ in path.iterdir())} other entries")
        images = tuple(path / name for name in recording(path, "INPUT").frames)
        return Source(path, "folder", images, len(images), 0.0)
    if not path.is_file():
        raise DatasetError(f"{path}: no such file or folder (expected {kinds})")
    suffix = path.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        return _video(path)
    if suffix not in IMAGE_SUFFIXES:
        raise DatasetError(f"{path}: not {kinds}")
    if not cv2.haveImageReader(str(path)):  # the file's signature; a truncated file fails when it is decoded
        raise DatasetError(f"{path}: cannot decode image (corrupt or not an image file)")
    return Source(path, "image", (path,), 1, 0.0)


def frames(source: Source) -> Iterator[tuple[str, np.ndarray]]:
    """(frame stem, RGB (h, w, 3) uint8) of each frame of `source` in order; an image that does not decode
    raises DatasetError naming it."""
    if source.kind != "video":
        for path in source.images:
            yield path.stem, read_rgb(path)
        return
    capture = cv2.VideoCapture(str(source.path))
    try:
        index = 0
        while True:
            ok, bgr = capture.read()
            if not ok:
                return
            yield f"{index:0{FRAME_DIGITS}d}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            index += 1
    finally:
        capture.release()
