"""Prepare's throughput on a video of its own (`source: video`): decoded frames/s of a 1280x720 mp4 prepared at
416x128, the scan (decode, resize, motion) and the writing (decode again, resize, shards) apart.

    .venv/bin/python -m bench.video_prepare     (or all benchmarks: make bench)
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import peak_rss_mib
from bss.config import DatasetConfig
from bss.data.snippets import write_prepared
from bss.data.video import video_splits

SOURCE_SIZE, SIZE = (720, 1280), (128, 416)  # (h, w)
FPS = 30


def write_video(path: Path, frames: int) -> None:
    """A 1280x720 mp4 (mp4v) panning over a smooth random texture at 6 px a frame: every snippet moves."""
    h, w = SOURCE_SIZE
    rng = np.random.default_rng(0)
    texture = cv2.resize(rng.integers(0, 256, (h // 8, (w + 6 * frames) // 8, 3), dtype=np.uint8),
                         (w + 6 * frames, h), interpolation=cv2.INTER_CUBIC)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (w, h))
    for t in range(frames):
        writer.write(np.ascontiguousarray(texture[:, 6 * t:6 * t + w]))
    writer.release()


def run(frames: int = 60) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "pan.mp4"
        write_video(video, frames)
        h, w = SOURCE_SIZE
        cfg = DatasetConfig(source="video", root=str(video), height=SIZE[0], width=SIZE[1], seed=0,
                            splits={"snippets": frames}, options={"fx": 1000.0, "fy": 1000.0, "cx": (w - 1) / 2,
                                                                  "cy": (h - 1) / 2, "frame_step": 3})
        start = time.perf_counter()
        capture = cv2.VideoCapture(str(video))
        while capture.read()[0]:
            pass
        decode_s = time.perf_counter() - start
        start = time.perf_counter()
        classes, splits, _ = video_splits("bench", cfg)
        scan_s = time.perf_counter() - start
        start = time.perf_counter()
        write_prepared(Path(tmp) / "prepared", dataset="bench", source="video", classes=classes, height=SIZE[0],
                       width=SIZE[1], splits=splits, workers=1, progress=False)
        write_s = time.perf_counter() - start
    return {"source_size": list(SOURCE_SIZE), "size": list(SIZE), "frames": frames,
            "snippets": len(splits["snippets"].items), "decode_fps": round(frames / decode_s, 1),
            "scan_fps": round(frames / scan_s, 1), "write_fps": round(frames / write_s, 1),
            "fps": round(frames / (scan_s + write_s), 1), "peak_rss_mib": round(peak_rss_mib(), 1)}


if __name__ == "__main__":
    print(run())
