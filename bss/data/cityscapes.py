"""Cityscapes adapter (source `cityscapes`): gtFine labeled frames and 3-frame sequence snippets.

Splits (REFERENCE.md §5):
- train: gtFine/train frames, label ids -> the 11 classes; depth from disparity/ when that folder exists.
- test: the same for gtFine/val (the paper tests on the validation set).
- snippets, from leftImg8bit_sequence/train, with `snippet_targets`:
  - `labeled` (the default): one per gtFine/train frame (the 20th, index 19, of its 30-frame clip), with the
    frames `snippet_skip` before and after it: 2,975 snippets;
  - `every_frame` (vid2depth, which the paper follows): every clip frame t whose frames t - skip and t + skip
    are in the folder is a target, about 26 per clip at skip 2 (vid2depth's, Cityscapes' 17 Hz to KITTI's
    10 Hz): ~77k snippets. Each uses the camera file of its clip's labeled frame.
Every image keeps its top `keep_top` share of rows (the car hood fills the bottom; vid2depth keeps 75%),
then is resized to (height, width). Cropping rows from the top edge leaves fx, fy, cx, cy unchanged, so the
intrinsics are scaled once, by the resize (vid2depth also scales fy by the crop, which is wrong).
"""
from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from bss.data.classes import CITYSCAPES_11, CITYSCAPES_ID_TO_11, lut
from bss.config import ConfigError
from bss.data.realio import (DatasetError, check_options, check_splits, existing_dir, existing_file, int_option, limit,
                             nonempty, read_png, read_rgb, resize_frame, resize_nearest)
from bss.data.snippets import Sample, SplitSource

SOURCE = "cityscapes"
SPLITS = ("train", "snippets", "test")
DEFAULTS = {
    "keep_top": 0.75,  # share of image rows kept from the top (the rest shows the car hood)
    "snippet_skip": 1,  # frames between successive snippet frames
    "snippet_targets": "labeled",  # labeled: the gtFine frames only; every_frame: every clip frame (vid2depth)
}
SNIPPET_TARGETS = ("labeled", "every_frame")
_GT_SPLIT = {"train": "train", "test": "val", "snippets": "train"}
_LABELS = lut(CITYSCAPES_ID_TO_11)


def read_camera(path: str | Path) -> tuple[np.ndarray, float]:
    """camera/*.json -> ((3, 3) intrinsics at the full 2048x1024 image, stereo baseline in metres)."""
    path = existing_file(path, "a Cityscapes camera json")
    try:
        camera = json.loads(path.read_text())
        intrinsic, baseline = camera["intrinsic"], float(camera["extrinsic"]["baseline"])
        K = np.array([[intrinsic["fx"], 0.0, intrinsic["u0"]], [0.0, intrinsic["fy"], intrinsic["v0"]],
                      [0.0, 0.0, 1.0]], dtype=np.float64)
    except (ValueError, KeyError, TypeError) as error:
        raise DatasetError(f"{path}: expected JSON with intrinsic.fx/fy/u0/v0 and extrinsic.baseline "
                           f"({type(error).__name__}: {error})") from None
    return K, baseline


def disparity_to_depth(raw: np.ndarray, baseline: float, fx: float) -> np.ndarray:
    """Depth (H, W) float32 metres from a Cityscapes disparity PNG: d = (p - 1) / 256, p = 0 invalid;
    depth = baseline * fx / d, 0 where there is no (positive) disparity."""
    disparity = (raw.astype(np.float64) - 1.0) / 256.0
    depth = np.zeros(raw.shape, dtype=np.float64)
    valid = (raw > 0) & (disparity > 0)
    depth[valid] = baseline * fx / disparity[valid]
    return depth.astype(np.float32)


def _crop_rows(height: int, keep_top: float) -> int:
    return int(round(height * keep_top))


def camera_file(root: Path, split: str, city: str, stem: str) -> Path:
    return root / "camera" / split / city / f"{stem}_camera.json"


def _centred(size: tuple[int, int], K: np.ndarray) -> bool:
    """Whether K's principal point lies in the middle third of an (H, W) image, as a camera file's does in the
    image it describes: Cityscapes' (~1100, ~513) in 2048x1024, but outside the middle third of an image of half
    (or 0.8 or 2 times) that size."""
    h, w = size
    return w / 3 <= K[0, 2] <= 2 * w / 3 and h / 3 <= K[1, 2] <= 2 * h / 3


@functools.lru_cache(maxsize=None)
def reference_size(root: str) -> tuple[Path, tuple[int, int]]:
    """(a leftImg8bit image its camera file describes, its (H, W)): the size every image of the dataset must have.

    The camera files hold intrinsics for the released size (2048x1024), so an image at another size (a
    downsampled copy, of one image or a whole split) would be given intrinsics off by its scale. The camera
    files are the truth: the size is that of the first labeled image of train, else of val, whose camera file
    puts the principal point in its middle (_centred); where neither does, the tree is refused, naming both.
    Cached per process: each prepare worker reads the one image once.
    """
    refused, unreadable = [], None
    for split in ("train", "val"):
        image = next(iter(sorted((Path(root) / "leftImg8bit" / split).glob("*/*_leftImg8bit.png"))), None)
        if image is None:
            continue
        camera = camera_file(Path(root), split, image.parent.name, image.name[: -len("_leftImg8bit.png")])
        try:
            K, _ = read_camera(camera)
        except DatasetError as error:  # raised again where its own item is read; the other split may tell the size
            unreadable = unreadable or error
            continue
        size = read_rgb(image).shape[:2]
        if _centred(size, K):
            return image, size
        refused.append(f"{image} is {size[1]}x{size[0]}, but its camera file {camera} puts the principal point at "
                       f"({K[0, 2]:g}, {K[1, 2]:g}), outside the middle of that image")
    if not refused:
        raise unreadable or DatasetError(f"{Path(root) / 'leftImg8bit'}: no train/<city>/*_leftImg8bit.png or "
                                         "val/... images")
    raise DatasetError("; ".join(refused) + ": the images are not the size their camera files describe (the "
                       "released 2048x1024); use the released images, or resize every image and scale the camera "
                       "files")


def _frame(path: Path, K: np.ndarray, camera: Path, keep_top: float, height: int, width: int
           ) -> tuple[np.ndarray, np.ndarray]:
    """The image at `path`, whose camera file `camera` gave K, cropped and resized, with its resized K."""
    image = read_rgb(path)
    reference, size = reference_size(str(path.parents[3]))  # <root>/leftImg8bit[_sequence]/<split>/<city>/<file>
    if image.shape[:2] != size:
        raise DatasetError(f"{path}: image is {image.shape[1]}x{image.shape[0]}, but its camera file {camera} is for "
                           f"{size[1]}x{size[0]} images (the size of {reference}, whose camera file puts the "
                           "principal point in its middle); use the released images, or resize every image and "
                           "scale the camera files")
    return resize_frame(image[: _crop_rows(image.shape[0], keep_top)], K, height, width)


def load_labeled(ref: tuple, *, root: str, keep_top: float, with_depth: bool, height: int, width: int) -> Sample:
    """(split, city, stem) -> one cropped, resized frame with labels and, with_depth, depth from disparity."""
    split, city, stem = ref
    base = Path(root)
    camera = camera_file(base, split, city, stem)
    K, baseline = read_camera(camera)
    image, K_out = _frame(base / "leftImg8bit" / split / city / f"{stem}_leftImg8bit.png", K, camera, keep_top, height,
                          width)
    label_path = base / "gtFine" / split / city / f"{stem}_gtFine_labelIds.png"
    ids = read_png(label_path, np.uint8)
    labels = resize_nearest(_LABELS[ids[: _crop_rows(ids.shape[0], keep_top)]], height, width)
    depth = None
    if with_depth:
        raw = read_png(base / "disparity" / split / city / f"{stem}_disparity.png", np.uint16)
        metres = disparity_to_depth(raw[: _crop_rows(raw.shape[0], keep_top)], baseline, K[0, 0])
        depth = resize_nearest(metres, height, width)[None]
    return Sample(images=image[None], intrinsics=K_out, poses=None, depth=depth, labels=labels[None])


def load_snippet(ref: tuple, *, root: str, keep_top: float, height: int, width: int) -> Sample:
    """(split, city, stem of the labeled frame, frame numbers) -> cropped, resized frames of its clip."""
    split, city, stem, frames = ref
    base = Path(root)
    camera = camera_file(base, split, city, stem)
    K, _ = read_camera(camera)
    prefix = stem.rsplit("_", 1)[0]
    folder = base / "leftImg8bit_sequence" / split / city
    images = [_frame(folder / f"{prefix}_{f:06d}_leftImg8bit.png", K, camera, keep_top, height, width)
              for f in frames]
    return Sample(images=np.stack([im for im, _ in images]), intrinsics=images[0][1], poses=None, depth=None,
                  labels=None)


def list_labeled(root: Path, split: str) -> list[tuple[str, str, str]]:
    """(split, city, stem) of every gtFine/<split>/<city>/<stem>_gtFine_labelIds.png."""
    folder = existing_dir(root / "gtFine" / split, f"Cityscapes gtFine/{split}/<city>/*_gtFine_labelIds.png")
    suffix = "_gtFine_labelIds.png"
    refs = [(split, p.parent.name, p.name[: -len(suffix)]) for p in sorted(folder.glob(f"*/*{suffix}"))]
    return nonempty(refs, f"{folder}: no <city>/*{suffix} files")


def every_frame_snippets(root: Path, split: str, refs: list[tuple[str, str, str]], skip: int) -> list[tuple]:
    """vid2depth's snippets: (split, city, labeled stem, (t - skip, t, t + skip)) for every frame t of
    leftImg8bit_sequence/<split> with both neighbours present in its city_sequence, in sorted order.

    The labeled stem names the camera file: that of the nearest labeled frame of the same city_sequence (the
    sequence's own clip; Cityscapes ships camera files for labeled frames only). Frames of a sequence with no
    labeled frame have no camera file and are skipped.
    """
    labeled: dict[str, list[tuple[int, str]]] = {}
    for _, _, stem in refs:
        labeled.setdefault(stem.rsplit("_", 1)[0], []).append((int(stem[-6:]), stem))
    folder = root / "leftImg8bit_sequence" / split
    suffix = "_leftImg8bit.png"
    present: dict[tuple[str, str], set[int]] = {}
    for path in folder.glob(f"*/*{suffix}"):
        prefix, number = path.name[: -len(suffix)].rsplit("_", 1)
        present.setdefault((path.parent.name, prefix), set()).add(int(number))
    items = []
    for (city, prefix), numbers in sorted(present.items()):
        if prefix not in labeled:
            continue
        for t in sorted(numbers):
            if t - skip in numbers and t + skip in numbers:
                stem = min(labeled[prefix], key=lambda fs: (abs(fs[0] - t), fs[0]))[1]
                items.append((split, city, stem, (t - skip, t, t + skip)))
    return nonempty(items, f"{folder}: no frame with both neighbours {skip} frames away")


def cityscapes_splits(ds: str, cfg) -> tuple[tuple[str, ...], dict[str, SplitSource]]:
    """SOURCES entry: (the 11 classes, {split: SplitSource}) for the splits named in `cfg.splits`."""
    opts = check_options(ds, SOURCE, cfg.options, DEFAULTS)
    check_splits(ds, SOURCE, cfg.splits, SPLITS)
    keep_top, skip = opts["keep_top"], int_option(ds, opts, "snippet_skip", 1)
    if opts["snippet_targets"] not in SNIPPET_TARGETS:
        raise ConfigError(f"datasets.{ds}.options.snippet_targets: expected one of {list(SNIPPET_TARGETS)}, "
                          f"got {opts['snippet_targets']!r}")
    if isinstance(keep_top, bool) or not isinstance(keep_top, (int, float)) or not 0.0 < keep_top <= 1.0:
        raise ConfigError(f"datasets.{ds}.options.keep_top: expected a share in (0, 1], got {keep_top!r}")
    root = existing_dir(cfg.root, "Cityscapes with gtFine/, leftImg8bit/, camera/ ...")
    splits = {}
    for name in cfg.splits:
        split = _GT_SPLIT[name]
        refs = list_labeled(root, split)
        if name == "snippets":
            existing_dir(root / "leftImg8bit_sequence" / split, "Cityscapes leftImg8bit_sequence/ (the 30-frame clips)")
            if opts["snippet_targets"] == "every_frame":
                items = every_frame_snippets(root, split, refs, skip)
            else:
                items = [(s, city, stem, (int(stem[-6:]) - skip, int(stem[-6:]), int(stem[-6:]) + skip))
                         for s, city, stem in refs]
            load = functools.partial(load_snippet, root=str(root), keep_top=keep_top, height=cfg.height,
                                     width=cfg.width)
            splits[name] = SplitSource(kind="snippets", items=limit(items, cfg.splits[name], "snippets"), load=load)
        else:
            for folder in ("leftImg8bit", "camera"):
                existing_dir(root / folder / split, f"Cityscapes {folder}/{split}/<city>/ beside gtFine/{split}")
            load = functools.partial(load_labeled, root=str(root), keep_top=keep_top,
                                     with_depth=(root / "disparity" / split).is_dir(), height=cfg.height,
                                     width=cfg.width)
            splits[name] = SplitSource(kind="frames", items=limit(refs, cfg.splits[name], "frames"), load=load)
    return CITYSCAPES_11, splits
