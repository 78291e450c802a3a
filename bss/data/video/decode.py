"""The recordings of a video dataset and their frames: video files (what OpenCV's FFmpeg backend decodes) or
folders of PNG/JPEG frames in name order (digits compared as numbers: frame_2 before frame_10).

Frames are addressed by their index in the recording. Prepare reads every frame twice: once in order, to
check them and measure motion (`scan`), and once per prepared item (`read_frame`). The second read of a video
seeks, and a seek of some codecs lands near but not on the frame, so the scan records a CRC-32 of every
decoded frame and `read_frame` checks it: on a mismatch the reader decodes that recording from its start in
order from then on (slow, but never a wrong frame).
"""
from __future__ import annotations

import os
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from bss.data.realio import DatasetError

FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
SEEK_AHEAD = 48  # frames: a reader jumping further forward seeks instead of decoding its way there


@dataclass(frozen=True)
class Recording:
    """One video file (frames = ()) or folder of frames (frames = its file names in order)."""

    path: str
    frames: tuple[str, ...] = ()

    @property
    def is_video(self) -> bool:
        return not self.frames

    @property
    def name(self) -> str:
        """The file's stem or the folder's name: the labels folder's subfolder for it (several recordings)."""
        return Path(self.path).stem if self.is_video else Path(self.path).name

    def frame_name(self, index: int) -> str:
        """How label and depth files name frame `index`: the frame's file stem, or its index as 000123."""
        return Path(self.frames[index]).stem if self.frames else f"{index:06d}"

    def ref(self, index: int) -> str | int:
        """What an item holds to find frame `index` again (decode.read_frame): its file name, or the index."""
        return self.frames[index] if self.frames else index

    def where(self, index: int) -> str:
        return str(Path(self.path) / self.frames[index]) if self.frames else f"{self.path} frame {index}"


def _natural(name: str) -> list:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def recording(path: str | Path, key: str) -> Recording:
    """The recording at `path` (a video file or a folder of frames); DatasetError naming `key` otherwise."""
    path = Path(path).expanduser()
    if path.is_dir():
        frames = sorted((p.name for p in path.iterdir() if p.suffix.lower() in FRAME_SUFFIXES and p.is_file()),
                        key=_natural)
        if not frames:
            videos = sorted(p.name for p in path.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)
            hint = f"; it holds videos {videos[:3]}: list them in {key}" if videos else ""
            raise DatasetError(f"{key}: {path}: no {'/'.join(s[1:] for s in FRAME_SUFFIXES)} frames in this folder "
                               f"(expected a video file or a folder of frames){hint}")
        return Recording(str(path), tuple(frames))
    if not path.is_file():
        raise DatasetError(f"{key}: {path}: no such file or folder (expected a video file or a folder of frames)")
    return Recording(str(path))


def _open(rec: Recording) -> cv2.VideoCapture:
    capture = cv2.VideoCapture(rec.path)
    if not capture.isOpened():
        raise DatasetError(f"{rec.path}: cannot open as a video (unreadable, or a format OpenCV's FFmpeg cannot "
                           "decode; convert it to mp4 or to a folder of PNG frames)")
    return capture


def _read_image(path: str) -> np.ndarray:
    image = cv2.imread(path, cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f"{path}: cannot decode image (corrupt or not an image file)")
    return image


def frame_count_hint(rec: Recording) -> int | None:
    """Frames the container claims (a progress bar's total; never trusted for anything else)."""
    if rec.frames:
        return len(rec.frames)
    capture = cv2.VideoCapture(rec.path)
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if capture.isOpened() else 0
    capture.release()
    return count or None


def scan(rec: Recording, start: int, end: int | None) -> Iterator[tuple[int, np.ndarray, int]]:
    """(index, (h, w, 3) uint8 BGR frame, CRC-32 of its bytes) of frames start..end-1 in order (end None: to
    the last); raises DatasetError for a video that opens but yields no frame at all."""
    if rec.frames:
        for index in range(start, len(rec.frames) if end is None else min(end, len(rec.frames))):
            frame = _read_image(rec.where(index))
            yield index, frame, zlib.crc32(frame.data)
        return
    capture, index = _open(rec), 0
    try:
        while end is None or index < end:
            ok = capture.grab() if index < start else None
            if ok is None:
                ok, frame = capture.read()
            if not ok:
                break
            if index >= start:
                yield index, frame, zlib.crc32(frame.data)
            index += 1
    finally:
        capture.release()
    if index == 0:
        raise DatasetError(f"{rec.path}: the video opens but holds no frame that decodes (empty or damaged)")


class _VideoReader:
    """Random access to one video's frames, cheap when the indices mostly increase (items in time order)."""

    def __init__(self, path: str):
        self.path, self.capture, self.position, self.in_order = path, None, 0, False

    def _restart(self) -> None:
        if self.capture is not None:
            self.capture.release()
        self.capture, self.position = _open(Recording(self.path)), 0

    def read(self, index: int, crc: int) -> np.ndarray:
        if self.capture is None or index < self.position:
            self._restart()
        if index - self.position > SEEK_AHEAD and not self.in_order:
            self.capture.set(cv2.CAP_PROP_POS_FRAMES, index)
            self.position = index
        while self.position < index:
            if not self.capture.grab():
                break
            self.position += 1
        ok, frame = self.capture.read()
        self.position += 1
        if ok and zlib.crc32(frame.data) == crc:
            return frame
        if not self.in_order:  # the seek missed: decode in order from the start from now on
            self.in_order = True
            self.capture.release()
            self.capture = None
            return self.read(index, crc)
        raise DatasetError(f"{self.path}: frame {index} decodes differently from when prepare scanned it (the "
                           "file changed during prepare?); run prepare again")


_READERS: dict[str, _VideoReader] = {}  # open captures of this process, the most recently used last
_OPEN_READERS = 2  # items come recording by recording: more open captures would only hold memory
# Captures a forked worker inherits: never used, never released (releasing one joins FFmpeg decoding threads
# that exist only in the parent, and hangs the worker).
_INHERITED: list[_VideoReader] = []


def _after_fork() -> None:
    _INHERITED.extend(_READERS.values())
    _READERS.clear()


os.register_at_fork(after_in_child=_after_fork)


def read_frame(path: str, ref: str | int, crc: int) -> np.ndarray:
    """(h, w, 3) uint8 RGB of one frame: file `ref` of the frames folder `path`, or frame `ref` of the video
    `path`; checked against the CRC-32 the scan recorded (`Recording.ref` makes the reference)."""
    if isinstance(ref, str):
        frame = _read_image(str(Path(path) / ref))
        if zlib.crc32(frame.data) != crc:
            raise DatasetError(f"{Path(path) / ref}: changed since prepare scanned it; run prepare again")
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    reader = _READERS.pop(path, None) or _VideoReader(path)
    while len(_READERS) >= _OPEN_READERS:
        oldest = _READERS.pop(next(iter(_READERS)))
        if oldest.capture is not None:
            oldest.capture.release()
    _READERS[path] = reader
    return cv2.cvtColor(reader.read(ref, crc), cv2.COLOR_BGR2RGB)
