"""SUN RGB-D adapter (source `sunrgbd`): labeled frames with the 37 classes, the toolbox's train/test split.

`root` holds `SUNRGBD/` (the frames: `<frame>/image/*.jpg`, `depth/*.png`, `intrinsics.txt`) and
`SUNRGBDtoolbox/`. The toolbox's files tie them together (REFERENCE.md §5):
- Metadata/SUNRGBDMeta.mat: frame i's `rgbpath` and `depthpath` (absolute paths on the authors' server,
  `/n/fs/sun3d/data/SUNRGBD/...`, re-rooted here at `root/SUNRGBD/...`);
- Metadata/SUNRGBD2Dseg.mat (MATLAB v7.3 = HDF5): `SUNRGBD2Dseg.seglabel`, frame i's 37-class label map
  (NYU40 ids 1..37, 0 unlabeled), stored column-major, i.e. transposed;
- traintestSUNRGBD/allsplit.mat: `alltrain` (5285) and `alltest` (5050) frame folders.
Depth PNGs store millimetres rotated by 3 bits: depth_m = ((d >> 3) | (d << 13) as uint16) / 1000
(the toolbox's read3dPoints). Labels and depth are resized by nearest neighbour, intrinsics rescaled.
"""
from __future__ import annotations

import functools
import re
from pathlib import Path

import h5py
import numpy as np
import scipy.io

from bss.data.classes import NYU40_TO_SUNRGBD37, SUNRGBD_37, lut
from bss.data.realio import (DatasetError, check_options, check_splits, existing_dir, existing_file, limit,
                             nonempty, read_matrix, read_png, read_rgb, resize_frame, resize_nearest)
from bss.data.snippets import Sample, SplitSource

SOURCE = "sunrgbd"
SPLITS = ("train", "test")
_TOOLBOX = {
    "seg_mat": "SUNRGBDtoolbox/Metadata/SUNRGBD2Dseg.mat",
    "meta_mat": "SUNRGBDtoolbox/Metadata/SUNRGBDMeta.mat",
    "split_mat": "SUNRGBDtoolbox/traintestSUNRGBD/allsplit.mat",
}
DEFAULTS = {key: None for key in _TOOLBOX}  # None: the toolbox's own file under root
_SPLIT_KEY = {"train": "alltrain", "test": "alltest"}
_LABELS = lut(NYU40_TO_SUNRGBD37)


def decode_depth(raw: np.ndarray) -> np.ndarray:
    """(H, W) uint16 SUN RGB-D depth PNG -> metres float32 (16-bit rotate right by 3, then mm -> m)."""
    if raw.dtype != np.uint16:
        raise ValueError(f"raw: expected uint16, got {raw.dtype}")
    return (((raw >> 3) | (raw << 13)).astype(np.float32) / 1000.0).astype(np.float32)


def _relative(path: str) -> str:
    """The part of a toolbox path from its `SUNRGBD/` folder on, without a trailing slash."""
    match = re.search(r"(^|/)(SUNRGBD/.*)", str(path).strip())
    return (match.group(2) if match else str(path).strip()).rstrip("/")


def read_seglabel(seg_path: str | Path, index: int) -> np.ndarray:
    """Frame `index`'s (H, W) uint8 label map (NYU40 ids 1..37, 0 unlabeled) from SUNRGBD2Dseg.mat."""
    try:
        with h5py.File(seg_path, "r") as f:
            refs = f["SUNRGBD2Dseg"]["seglabel"]
            ref = refs[(index, 0) if refs.shape[1] == 1 else (0, index)]
            labels = np.asarray(f[ref][()]).T
    except (OSError, KeyError) as error:
        raise DatasetError(f"{seg_path}: cannot read SUNRGBD2Dseg.seglabel[{index}] "
                           f"(expected the toolbox's HDF5 .mat; {error})") from None
    if labels.ndim != 2 or labels.max(initial=0) > 255 or labels.min(initial=0) < 0:
        raise DatasetError(f"{seg_path}: seglabel[{index}] is not a 2-D map of class ids 0..37")
    return labels.astype(np.uint8)


def load_frame(ref: tuple, *, root: str, seg_mat: str, height: int, width: int) -> Sample:
    """(index, rgb relpath, depth relpath) -> image, 37-class labels, depth (m), intrinsics.txt rescaled."""
    index, rgb_rel, depth_rel = ref
    base = Path(root)
    image = read_rgb(base / rgb_rel)
    frame_dir = (base / rgb_rel).parent.parent
    K = read_matrix(frame_dir / "intrinsics.txt", what="3x3 intrinsics")
    if K.size != 9:
        raise DatasetError(f"{frame_dir / 'intrinsics.txt'}: expected 9 numbers (3x3 intrinsics), got {K.size}")
    ids = read_seglabel(seg_mat, index)
    if ids.shape != image.shape[:2]:
        raise DatasetError(f"{seg_mat}: seglabel[{index}] has size {ids.shape}, its image {base / rgb_rel} "
                           f"{image.shape[:2]}")
    depth = decode_depth(read_png(base / depth_rel, np.uint16))
    resized, K_out = resize_frame(image, K.reshape(3, 3), height, width)
    return Sample(images=resized[None], intrinsics=K_out, poses=None,
                  depth=resize_nearest(depth, height, width)[None],
                  labels=resize_nearest(_LABELS[ids], height, width)[None])


def _loadmat(path: Path, key: str) -> np.ndarray:
    try:
        data = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False, variable_names=[key])
    except (ValueError, NotImplementedError, OSError) as error:
        raise DatasetError(f"{path}: cannot read as a MATLAB .mat file ({error})") from None
    if key not in data:
        raise DatasetError(f"{path}: variable {key!r} not found")
    return np.atleast_1d(data[key])


def read_meta(meta_path: Path, seg_path: Path) -> list[tuple[int, str, str]]:
    """(index, rgb relpath, depth relpath) of every frame in the toolbox's order, checked against the labels."""
    meta = _loadmat(existing_file(meta_path, "SUNRGBDMeta.mat of the SUN RGB-D toolbox"), "SUNRGBDMeta")
    existing_file(seg_path, "SUNRGBD2Dseg.mat of the SUN RGB-D toolbox")
    try:
        with h5py.File(seg_path, "r") as f:
            count = f["SUNRGBD2Dseg"]["seglabel"].size
    except (OSError, KeyError) as error:
        raise DatasetError(f"{seg_path}: cannot read SUNRGBD2Dseg.seglabel (expected an HDF5 .mat; {error})") from None
    if count != len(meta):
        raise DatasetError(f"{seg_path}: {count} label maps but {meta_path} lists {len(meta)} frames")
    try:
        return [(index, _relative(frame.rgbpath), _relative(frame.depthpath)) for index, frame in enumerate(meta)]
    except AttributeError:
        raise DatasetError(f"{meta_path}: SUNRGBDMeta entries need fields rgbpath and depthpath") from None


def split_frames(frames: list[tuple[int, str, str]], split_path: Path, split: str) -> list[tuple[int, str, str]]:
    """The frames whose folder is listed in allsplit.mat's `alltrain` (train) or `alltest` (test)."""
    key = _SPLIT_KEY[split]
    wanted = {_relative(p) for p in _loadmat(existing_file(split_path, "allsplit.mat of the toolbox"), key)}
    refs = [frame for frame in frames if str(Path(frame[1]).parent.parent) in wanted]
    return nonempty(refs, f"{split_path}: no frame folder of {key} matches a frame of SUNRGBDMeta")


def sunrgbd_splits(ds: str, cfg) -> tuple[tuple[str, ...], dict[str, SplitSource]]:
    """SOURCES entry: (the 37 classes, {split: SplitSource}) for the splits named in `cfg.splits`."""
    opts = check_options(ds, SOURCE, cfg.options, DEFAULTS)
    check_splits(ds, SOURCE, cfg.splits, SPLITS)
    root = existing_dir(cfg.root, "SUN RGB-D: SUNRGBD/ and SUNRGBDtoolbox/")
    existing_dir(root / "SUNRGBD", "the SUN RGB-D frames (SUNRGBD.zip)")
    toolbox = {key: Path(opts[key]) if opts[key] is not None else root / rel for key, rel in _TOOLBOX.items()}
    seg_path = toolbox["seg_mat"]
    frames = read_meta(toolbox["meta_mat"], seg_path)
    splits = {}
    for name in cfg.splits:
        refs = split_frames(frames, toolbox["split_mat"], name)
        load = functools.partial(load_frame, root=str(root), seg_mat=str(seg_path), height=cfg.height,
                                 width=cfg.width)
        splits[name] = SplitSource(kind="frames", items=limit(refs, cfg.splits[name], "frames"), load=load)
    return SUNRGBD_37, splits
