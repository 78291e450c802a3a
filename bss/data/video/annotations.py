"""Labels and depth of some frames of a video dataset (its `test` split): files named after the frames.

A frame's name is its file stem (a folder of frames) or its index in the video (`000123`, any zero padding).
With one recording the files lie in the `labels` (`depth`) folder itself; with several, in its subfolders
named after the recordings (the video's stem, the frames folder's name). Files are at the source frames' size:
labels single-channel 8-bit PNGs of class indices (255 void), depth 16-bit PNGs in millimetres (0 none) or
.npy float arrays in metres (0, negative or non-finite: none).
"""
from __future__ import annotations


import numpy as np

from bss.data.classes import VOID
from bss.data.realio import DatasetError, existing_dir, read_png
from bss.data.video.decode import Recording

LABEL_SUFFIXES = (".png",)
DEPTH_SUFFIXES = (".png", ".npy")


def annotation_files(folder: str, recordings: list[Recording], scanned: list[set[int]], key: str,
                     suffixes: tuple[str, ...]) -> dict[tuple[int, int], str]:
    """(recording number, frame index) -> file, for every file of `folder` (see the module docstring);
    DatasetError for a file that names no scanned frame."""
    root = existing_dir(folder, f"a folder of files named after frames ({key})")
    if len(recordings) == 1:
        places = [(0, root)]
    else:
        names = [r.name for r in recordings]
        if len(set(names)) < len(names):
            raise DatasetError(f"{key}: recordings {names} share names, so their subfolders of {root} cannot tell "
                               "them apart; rename them")
        stray = sorted(p.name for p in root.iterdir() if p.name not in names)
        if stray:
            raise DatasetError(f"{root / stray[0]}: names no recording; with several recordings {key} holds one "
                               f"subfolder per recording, named {names}")
        places = [(i, root / name) for i, name in enumerate(names) if (root / name).is_dir()]
    files = {}
    for number, place in places:
        rec = recordings[number]
        by_name = {rec.frame_name(i): i for i in scanned[number]}
        for path in sorted(place.iterdir()):
            if path.suffix.lower() not in suffixes:
                raise DatasetError(f"{path}: not a {'/'.join(suffixes)} file named after a frame ({key})")
            index = by_name.get(path.stem)
            if index is None and rec.is_video and path.stem.isdigit():
                index = int(path.stem) if int(path.stem) in scanned[number] else None
            if index is None:
                span = f"frames {min(scanned[number])}..{max(scanned[number])}" if scanned[number] else "no frames"
                raise DatasetError(f"{path}: names no frame of {rec.path} ({span} within start/end; a frame is named "
                                   f"{'by its file stem' if not rec.is_video else 'by its index, e.g. 000123'})")
            files[(number, index)] = str(path)
    return files


def read_labels(path: str, size: tuple[int, int], classes: int) -> np.ndarray:
    """(h, w) uint8 class indices of a label PNG at the source size `size`; values < classes or VOID."""
    labels = read_png(path, np.uint8)
    if labels.shape != tuple(size):
        raise DatasetError(f"{path}: label image is {labels.shape[1]}x{labels.shape[0]}, the frames are "
                           f"{size[1]}x{size[0]} (labels are at the source frames' size)")
    bad = np.unique(labels[(labels >= classes) & (labels != VOID)])
    if bad.size:
        raise DatasetError(f"{path}: label values {bad[:5].tolist()} name no class (expected 0..{classes - 1} of "
                           f"options.classes, or {VOID} for void)")
    return labels


def read_depth(path: str, size: tuple[int, int]) -> np.ndarray:
    """(h, w) float32 metres (0 = no measurement) of a depth file at the source size `size`."""
    if path.lower().endswith(".npy"):
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise DatasetError(f"{path}: not a .npy array ({error})") from None
        if depth.ndim != 2 or depth.dtype.kind not in "fiu":
            raise DatasetError(f"{path}: expected a 2-D array of depths in metres, got {depth.shape} {depth.dtype}")
        depth = depth.astype(np.float32)
        depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    else:
        depth = read_png(path, np.uint16).astype(np.float32) / 1000.0
    if depth.shape != tuple(size):
        raise DatasetError(f"{path}: depth map is {depth.shape[1]}x{depth.shape[0]}, the frames are "
                           f"{size[1]}x{size[0]} (depth is at the source frames' size)")
    return depth
