"""What `python -m bss.predict` writes: palette PNGs of the labels, colour-mapped and 16-bit PNGs (or npy) of the
depth, the side-by-side mp4 of a video; all into a staging folder beside DIR that replaces DIR's entries only
when every input is done (Staging), so that a failed run leaves DIR as it was."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
from matplotlib import colormaps
from PIL import Image

from bss.config import ConfigError

DEPTH_FORMATS = ("png", "npy")  # the depth's values: 16-bit PNG in millimetres, or float32 metres
MM_MAX = np.iinfo(np.uint16).max  # 65.535 m: farther depths are clipped to it in the 16-bit PNG
# Inverse depth drawn from its minimum to its 95th percentile, as monodepth2 and the project's figures draw it
# (bss.report.figures): scale-free, so a self-supervised depth of arbitrary scale looks the same.
VMAX_PERCENTILE = 95
MAGMA = (colormaps["magma"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).round().astype(np.uint8)  # (256, 3)
FOURCC = "mp4v"


class Staging:
    """A temporary folder beside `out` (`.<name>.partial-*`) to write into; commit() moves each entry into `out`,
    replacing one of the same name; leaving the `with` block by an error removes it, and `out` is untouched."""

    def __init__(self, out: Path):
        if out.exists() and not out.is_dir():
            raise ConfigError(f"--out {out}: is a file, expected a folder")
        self.out = out
        out.parent.mkdir(parents=True, exist_ok=True)
        self.root = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))

    def __enter__(self) -> Staging:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if self.root.exists():
            shutil.rmtree(self.root)

    def commit(self) -> None:
        self.out.mkdir(exist_ok=True)
        for entry in sorted(self.root.iterdir()):
            target = self.out / entry.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            elif target.exists() or target.is_symlink():
                target.unlink()
            os.replace(entry, target)


def _imwrite(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"{path}: could not be written")


def colour_labels(labels: np.ndarray, palette: np.ndarray) -> np.ndarray:
    """labels (h, w) uint8 class indices -> (h, w, 3) uint8 RGB in `palette` (C, 3)."""
    return palette[labels]


def colour_depth(depth: np.ndarray) -> np.ndarray:
    """depth (h, w) metres -> (h, w, 3) uint8 RGB: magma of the inverse depth (VMAX_PERCENTILE above)."""
    inverse = 1.0 / depth.astype(np.float64)
    low = inverse.min()
    high = max(np.percentile(inverse, VMAX_PERCENTILE), low + 1e-12)
    index = np.clip((inverse - low) / (high - low), 0.0, 1.0) * 255.0
    return MAGMA[index.round().astype(np.uint8)]


def depth_mm(depth: np.ndarray) -> np.ndarray:
    """depth (h, w) metres -> (h, w) uint16 millimetres, rounded, clipped to 1..MM_MAX; 0 where not finite or
    not positive (no depth)."""
    valid = np.isfinite(depth) & (depth > 0)
    mm = np.clip(np.rint(np.where(valid, depth, 0.0) * 1000.0), 1, MM_MAX)
    return np.where(valid, mm, 0).astype(np.uint16)


def write_frame(folder: Path, stem: str, labels: np.ndarray | None, depth: np.ndarray | None,
                palette: np.ndarray | None, depth_format: str) -> list[np.ndarray]:
    """Write <stem>_seg.png (palette PNG, mode P), <stem>_depth.png (colour) and <stem>_depth16.png or
    <stem>_depth.npy for whichever of labels (h, w) uint8 and depth (h, w) metres is given; returns the colour
    panels drawn (segmentation, depth), for the side-by-side video."""
    panels = []
    if labels is not None:
        image = Image.fromarray(labels)  # mode L; putpalette makes it P
        image.putpalette(palette.reshape(-1).tolist())
        image.save(folder / f"{stem}_seg.png")
        panels.append(colour_labels(labels, palette))
    if depth is not None:
        coloured = colour_depth(depth)
        _imwrite(folder / f"{stem}_depth.png", cv2.cvtColor(coloured, cv2.COLOR_RGB2BGR))
        if depth_format == "png":
            _imwrite(folder / f"{stem}_depth16.png", depth_mm(depth))
        else:
            np.save(folder / f"{stem}_depth.npy", depth.astype(np.float32))
        panels.append(coloured)
    return panels


class SideBySide:
    """The mp4 (FOURCC) of a video input: each frame its input | segmentation | depth panels side by side, at
    the input's size and frame rate; padded with black to even sizes, which MPEG-4 needs."""

    def __init__(self, path: Path, fps: float):
        self.path, self.fps, self.writer = path, fps, None

    def add(self, panels: list[np.ndarray]) -> None:
        """panels: RGB (h, w, 3) uint8 each, of one size."""
        row = np.concatenate(panels, axis=1)
        h, w = row.shape[:2]
        row = np.pad(row, ((0, h % 2), (0, w % 2), (0, 0)))
        if self.writer is None:
            self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*FOURCC), self.fps,
                                          (row.shape[1], row.shape[0]))
            if not self.writer.isOpened():
                raise OSError(f"{self.path}: OpenCV cannot write an {FOURCC} video here")
        self.writer.write(cv2.cvtColor(row, cv2.COLOR_RGB2BGR))

    def __enter__(self) -> SideBySide:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if self.writer is not None:
            self.writer.release()
