"""KITTI adapter (source `kitti_raw`): raw-data snippets, the Eigen depth test split, odometry 09/10, semantics.

Splits (REFERENCE.md §5; paper §IV uses them for cs2k):
- snippets: 3-frame snippets from `<date>/<drive>_sync/image_02/data` (and image_03 with `use_image_03`),
  excluding the Eigen test drives and the static frames, built as SfMLearner's kitti_raw_loader does:
  static frames are dropped from a drive's frame list first, and a snippet is `snippet_skip` neighbours
  either side of a centre frame in that list (so it may bridge a dropped standstill).
- test_depth: the 697 Eigen test frames with ground truth projected from the Velodyne scan (§3) at the
  original image size.
- odom_09, odom_10: odometry sequences with camera-0 poses from `poses/NN.txt`, intrinsics from calib.txt P2.
- test: KITTI semantics (training/image_2 + training/semantic, Cityscapes ids -> the 11 classes).
Images are resized to (height, width) and the intrinsics rescaled with them.
"""
from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np

from bss.config import ConfigError
from bss.data.classes import CITYSCAPES_11, CITYSCAPES_ID_TO_11, lut
from bss.data.realio import (SPLITS_DIR, DatasetError, calib_matrix, check_options, check_splits, existing_dir, existing_file,
                             int_option, limit, read_key_values, read_lines, read_matrix, read_png, read_rgb,
                             resize_frame, resize_nearest, require_option)
from bss.data.snippets import Sample, SplitSource

SOURCE = "kitti_raw"
SPLITS = ("snippets", "test_depth", "odom_09", "odom_10", "test")
DEFAULTS = {
    # the shipped copies of the published lists (splits/README.md); monodepth2's or SfMLearner's Eigen list
    "eigen_test_files": str(SPLITS_DIR / "kitti" / "eigen_test_files.txt"),
    "test_scenes": str(SPLITS_DIR / "kitti" / "test_scenes_eigen.txt"),
    "static_frames": str(SPLITS_DIR / "kitti" / "static_frames.txt"),
    "use_image_03": False,  # also take snippets from the right colour camera
    "snippet_skip": 1,  # frames between successive snippet frames
    "snippet_stride": 1,  # take every n-th valid centre frame
    "odometry_root": None,  # folder holding sequences/ and poses/ of KITTI odometry
    "semantics_root": None,  # folder holding training/image_2 and training/semantic of KITTI semantics
}
_LABELS = lut(CITYSCAPES_ID_TO_11)
# The semantics download has no calibration; its test split only feeds segmentation metrics, which never use
# intrinsics, so frames carry P_rect_02 of 2011_09_26 (the rectified cameras all have fx ~ 721 px at 1242x375).
_NOMINAL_K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
_NOMINAL_SIZE = (375, 1242)


def velodyne_depth(points: np.ndarray, velo_to_cam: np.ndarray, R_rect: np.ndarray, P_rect: np.ndarray,
                   shape: tuple[int, int]) -> np.ndarray:
    """Sparse depth (H, W) float32 from a Velodyne scan, SfMLearner/monodepth2 protocol (REFERENCE.md §3).

    points: (N, 4) x forward, y left, z up, reflectance (ignored); velo_to_cam: (4, 4); R_rect: (3, 3)
    R_rect_00; P_rect: (3, 4). Points behind the sensor (x < 0) are dropped; pixel = round(u) - 1,
    round(v) - 1 (numpy rounding, half to even, as the public eval code); the value is the Velodyne x
    (`vel_depth=True` in SfMLearner's eval); collisions keep the nearest point; 0 = no measurement.
    """
    if points.ndim != 2 or points.shape[1] != 4:
        raise ValueError(f"points: expected (N, 4), got {points.shape}")
    if velo_to_cam.shape != (4, 4) or R_rect.shape != (3, 3) or P_rect.shape != (3, 4):
        raise ValueError(f"velo_to_cam (4, 4), R_rect (3, 3), P_rect (3, 4) expected, got "
                         f"{velo_to_cam.shape}, {R_rect.shape}, {P_rect.shape}")
    height, width = shape
    rect = np.eye(4)
    rect[:3, :3] = R_rect
    projection = P_rect @ rect @ velo_to_cam
    pts = points[points[:, 0] >= 0].astype(np.float64)
    pts[:, 3] = 1.0
    uvw = pts @ projection.T
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(uvw[:, 0] / uvw[:, 2]) - 1
        v = np.round(uvw[:, 1] / uvw[:, 2]) - 1
    inside = (u >= 0) & (v >= 0) & (u < width) & (v < height)
    depth = np.full((height, width), np.inf)
    np.minimum.at(depth, (v[inside].astype(int), u[inside].astype(int)), pts[inside, 0])
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth.astype(np.float32)


@functools.lru_cache(maxsize=64)
def _cam_calib(date_dir: str) -> dict[str, np.ndarray]:
    return read_key_values(Path(date_dir) / "calib_cam_to_cam.txt", skip=("calib_time",))


def _rect_K(date_dir: str, cam: str) -> np.ndarray:
    path = Path(date_dir) / "calib_cam_to_cam.txt"
    return calib_matrix(_cam_calib(date_dir), f"P_rect_{cam}", (3, 4), path)[:, :3]


def load_snippet(ref: tuple, *, height: int, width: int) -> Sample:
    """(date_dir, drive, cam, frames) -> Sample of T = len(frames) images with P_rect_<cam> intrinsics."""
    date_dir, drive, cam, frames = ref
    folder = Path(date_dir) / drive / f"image_{cam}" / "data"
    K = _rect_K(date_dir, cam)
    images = [resize_frame(read_rgb(folder / f"{frame}.png"), K, height, width) for frame in frames]
    return Sample(images=np.stack([im for im, _ in images]), intrinsics=images[0][1], poses=None, depth=None,
                  labels=None)


def load_test_depth(ref: tuple, *, height: int, width: int) -> Sample:
    """(date_dir, drive, cam, frame) -> one resized frame and its Velodyne depth at the original size."""
    date_dir, drive, cam, frame = ref
    date = Path(date_dir)
    image = read_rgb(date / drive / f"image_{cam}" / "data" / f"{frame}.png")
    velo_path = existing_file(date / drive / "velodyne_points" / "data" / f"{frame}.bin", "a Velodyne scan")
    raw = np.fromfile(velo_path, dtype=np.float32)
    if raw.size % 4:
        raise DatasetError(f"{velo_path}: expected float32 N x 4 points, file size is not a multiple of 16 bytes")
    velo_calib_path = date / "calib_velo_to_cam.txt"
    velo_calib = read_key_values(velo_calib_path, skip=("calib_time",))
    velo_to_cam = np.eye(4)
    velo_to_cam[:3, :3] = calib_matrix(velo_calib, "R", (3, 3), velo_calib_path)
    velo_to_cam[:3, 3] = calib_matrix(velo_calib, "T", (3, 1), velo_calib_path)[:, 0]
    cam_path = date / "calib_cam_to_cam.txt"
    R_rect = calib_matrix(_cam_calib(date_dir), "R_rect_00", (3, 3), cam_path)
    P_rect = calib_matrix(_cam_calib(date_dir), f"P_rect_{cam}", (3, 4), cam_path)
    depth = velodyne_depth(raw.reshape(-1, 4), velo_to_cam, R_rect, P_rect, image.shape[:2])
    resized, K = resize_frame(image, P_rect[:, :3], height, width)
    return Sample(images=resized[None], intrinsics=K, poses=None, depth=depth[None], labels=None)


@functools.lru_cache(maxsize=4)
def _odometry_poses(path: str) -> np.ndarray:
    rows = read_matrix(path, what="12 numbers a line (row-major 3x4 camera-0-to-world)")
    if rows.shape[1] != 12:
        raise DatasetError(f"{path}: expected 12 numbers a line, got {rows.shape[1]}")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = rows.reshape(-1, 3, 4)
    return poses


def load_odometry(ref: tuple, *, odometry_root: str, height: int, width: int) -> Sample:
    """(sequence, index) -> one frame of image_2 with its ground-truth camera-0 pose and P2 intrinsics."""
    seq, index = ref
    folder = Path(odometry_root) / "sequences" / seq
    calib_path = folder / "calib.txt"
    K = calib_matrix(read_key_values(calib_path), "P2", (3, 4), calib_path)[:, :3]
    image, K = resize_frame(read_rgb(folder / "image_2" / f"{index:06d}.png"), K, height, width)
    pose = _odometry_poses(str(Path(odometry_root) / "poses" / f"{seq}.txt"))[index]
    return Sample(images=image[None], intrinsics=K, poses=pose[None].astype(np.float32), depth=None, labels=None)


def load_semantics(ref: str, *, semantics_root: str, height: int, width: int) -> Sample:
    """Frame name (e.g. 000000_10) -> image and Cityscapes-id labels mapped to the 11 classes."""
    training = Path(semantics_root) / "training"
    image = read_rgb(training / "image_2" / f"{ref}.png")
    ids = read_png(training / "semantic" / f"{ref}.png", np.uint8)
    if ids.shape != image.shape[:2]:
        raise DatasetError(f"{training / 'semantic' / (ref + '.png')}: size {ids.shape} differs from its image "
                           f"{image.shape[:2]}")
    K = _NOMINAL_K.copy()
    K[0] *= image.shape[1] / _NOMINAL_SIZE[1]
    K[1] *= image.shape[0] / _NOMINAL_SIZE[0]
    resized, K = resize_frame(image, K, height, width)
    labels = resize_nearest(_LABELS[ids], height, width)
    return Sample(images=resized[None], intrinsics=K, poses=None, depth=None, labels=labels[None])


def _drives(root: Path) -> list[tuple[Path, str]]:
    """(date folder, drive folder name) of every `<date>/<date>_drive_<dddd>_sync` under the raw root."""
    drives = []
    for date_dir in sorted(p for p in root.iterdir() if re.fullmatch(r"\d{4}_\d{2}_\d{2}", p.name) and p.is_dir()):
        drives += [(date_dir, d.name) for d in sorted(date_dir.glob(f"{date_dir.name}_drive_*_sync")) if d.is_dir()]
    if not drives:
        raise DatasetError(f"{root}: no <date>/<date>_drive_<dddd>_sync folders (expected the KITTI raw data)")
    return drives


def list_snippets(root: Path, test_scenes: set[str], static: set[tuple[str, str]], cams: list[str],
                  skip: int, stride: int) -> list[tuple]:
    """Snippet refs (date_dir, drive, cam, (f1, f2, f3)) of the training drives, SfMLearner's rule."""
    refs = []
    for date_dir, drive in _drives(root):
        if drive[: -len("_sync")] in test_scenes:
            continue
        for cam in cams:
            folder = existing_dir(date_dir / drive / f"image_{cam}" / "data", f"the image_{cam} frames of a drive")
            frames = [p.stem for p in sorted(folder.glob("*.png")) if (drive, p.stem) not in static]
            centres = range(skip, len(frames) - skip, stride)
            refs += [(str(date_dir), drive, cam, (frames[i - skip], frames[i], frames[i + skip])) for i in centres]
    return refs


def parse_eigen_files(path: Path) -> list[tuple[str, str, str, str]]:
    """(date, drive, cam, frame) of each line: monodepth2 `<date>/<drive> <frame> l|r` or SfMLearner's path
    `<date>/<drive>/image_02/data/<frame>.png`."""
    refs = []
    for number, line in enumerate(read_lines(path, "the Eigen test file list"), start=1):
        tokens = line.split()
        parts = tokens[0].split("/")
        if len(tokens) == 3 and len(parts) == 2 and tokens[1].isdigit() and tokens[2] in ("l", "r"):
            refs.append((parts[0], parts[1], "02" if tokens[2] == "l" else "03", f"{int(tokens[1]):010d}"))
        elif len(tokens) == 1 and len(parts) == 5 and parts[2] in ("image_02", "image_03"):
            refs.append((parts[0], parts[1], parts[2][-2:], Path(parts[4]).stem))
        else:
            raise DatasetError(f"{path}:{number}: malformed Eigen test line {line!r} (expected "
                               "'<date>/<drive> <frame> l' or '<date>/<drive>/image_02/data/<frame>.png')")
    return refs


def parse_static_frames(path: Path) -> set[tuple[str, str]]:
    """(drive, frame) pairs from SfMLearner's static_frames.txt lines `<date> <drive> <frame>`."""
    static = set()
    for number, line in enumerate(read_lines(path, "the static frames list"), start=1):
        tokens = line.split()
        if len(tokens) != 3:
            raise DatasetError(f"{path}:{number}: malformed line {line!r} (expected '<date> <drive> <frame>')")
        static.add((tokens[1], tokens[2]))
    return static


def _odometry_split(ds: str, opts: dict, seq: str, height: int, width: int) -> SplitSource:
    root = existing_dir(Path(require_option(ds, opts, "odometry_root", f"odom_{seq}", "KITTI odometry folder")),
                        "KITTI odometry with sequences/ and poses/")
    images = sorted(existing_dir(root / "sequences" / seq / "image_2", f"odometry sequence {seq} images").glob("*.png"))
    poses_path = existing_file(root / "poses" / f"{seq}.txt", f"ground-truth poses of sequence {seq}")
    poses = _odometry_poses(str(poses_path))
    if len(poses) != len(images):
        raise DatasetError(f"{poses_path}: {len(poses)} poses but {len(images)} images in "
                           f"{root / 'sequences' / seq / 'image_2'}")
    existing_file(root / "sequences" / seq / "calib.txt", f"calibration of sequence {seq}")
    load = functools.partial(load_odometry, odometry_root=str(root), height=height, width=width)
    return SplitSource(kind="sequence", items=[(seq, i) for i in range(len(images))], load=load)


def kitti_splits(ds: str, cfg) -> tuple[tuple[str, ...], dict[str, SplitSource]]:
    """SOURCES entry: (the 11 classes, {split: SplitSource}) for the splits named in `cfg.splits`."""
    opts = check_options(ds, SOURCE, cfg.options, DEFAULTS)
    check_splits(ds, SOURCE, cfg.splits, SPLITS)
    h, w = cfg.height, cfg.width
    root = existing_dir(cfg.root, "the KITTI raw data: <date>/<date>_drive_<dddd>_sync/...")
    splits = {}
    if "snippets" in cfg.splits:
        scenes_path = require_option(ds, opts, "test_scenes", "snippets", "path of test_scenes_eigen.txt")
        scenes = set(read_lines(scenes_path, "the Eigen test scenes list"))
        static = parse_static_frames(Path(require_option(ds, opts, "static_frames", "snippets",
                                                         "path of static_frames.txt")))
        if not isinstance(opts["use_image_03"], bool):
            raise ConfigError(f"datasets.{ds}.options.use_image_03: expected true or false, "
                              f"got {opts['use_image_03']!r}")
        cams = ["02", "03"] if opts["use_image_03"] else ["02"]
        refs = list_snippets(root, scenes, static, cams, int_option(ds, opts, "snippet_skip", 1),
                             int_option(ds, opts, "snippet_stride", 1))
        if not refs:
            raise DatasetError(f"{root}: no training snippets left after excluding test scenes and static frames")
        splits["snippets"] = SplitSource(kind="snippets", items=refs,
                                         load=functools.partial(load_snippet, height=h, width=w))
    if "test_depth" in cfg.splits:
        path = Path(require_option(ds, opts, "eigen_test_files", "test_depth", "path of the Eigen list"))
        refs = [(str(root / date), drive, cam, frame) for date, drive, cam, frame in parse_eigen_files(path)]
        for date_dir, drive, cam, frame in refs:
            existing_file(Path(date_dir) / drive / f"image_{cam}" / "data" / f"{frame}.png",
                          f"an Eigen test frame listed in {path}")
        splits["test_depth"] = SplitSource(kind="frames", items=refs,
                                           load=functools.partial(load_test_depth, height=h, width=w))
    for seq in ("09", "10"):
        if f"odom_{seq}" in cfg.splits:
            splits[f"odom_{seq}"] = _odometry_split(ds, opts, seq, h, w)
    if "test" in cfg.splits:
        sem = existing_dir(Path(require_option(ds, opts, "semantics_root", "test", "KITTI semantics folder")),
                           "KITTI semantics with training/image_2 and training/semantic")
        names = [p.stem for p in sorted(existing_dir(sem / "training" / "image_2", "KITTI semantics images")
                                        .glob("*.png"))]
        for name in names:
            existing_file(sem / "training" / "semantic" / f"{name}.png", "the label image of a semantics frame")
        splits["test"] = SplitSource(kind="frames", items=names,
                                     load=functools.partial(load_semantics, semantics_root=str(sem), height=h, width=w))
    return CITYSCAPES_11, {name: SplitSource(kind=s.kind, items=limit(list(s.items), cfg.splits[name], s.kind),
                                             load=s.load) for name, s in splits.items()}
