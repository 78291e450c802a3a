"""Full-size datasets in their published layouts, for `make paper-dryrun` and the reduced paper-resolution test.

The same layouts and formats as fixtures_real.py (whose writers this module uses), at the sizes the real
datasets have, with few frames: KITTI raw drives at 1242x375 with both cameras, Velodyne scans and
calibration; KITTI odometry 09 and 10 at 1241x376 (their first poses, the project's copies); KITTI
semantics; Cityscapes at 2048x1024 with whole 30-frame clips, gtFine, disparity and camera files; ScanNet's
25k frames (640x480 colour, depth and labels, intrinsics of the 1296x968 colour camera) and SensReader
exports at 1296x968; SUN RGB-D's toolbox layout at the Kinect v1 / v2 / RealSense sizes.

Images are smooth random texture plus sensor noise, not flat grey, so that PNG, JPEG and the prepared
HDF5 shards compress about as photographs do and the bytes measured per frame mean something. Calibration
values are those of the real datasets (KITTI 2011_09_26, a Cityscapes camera file, a ScanNet scene).

    python tests/fixtures_paper.py OUT_DIR     # writes OUT_DIR/{kitti_raw,kitti_odometry,...}
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from fixtures_real import (DATE, SN_TRAIN, SN_VAL, calib_row, write_jpg, write_matrix, write_png, write_sun_toolbox,
                           write_text)

ROOT = Path(__file__).resolve().parents[1]
KITTI_RAW_SIZE, KITTI_ODOM_SIZE = (375, 1242), (376, 1241)  # (H, W)
KITTI_TRAIN_DRIVE = "2011_09_26_drive_0001_sync"  # no test scene, no static frame
KITTI_TEST_DRIVE, KITTI_TEST_FRAMES = "2011_09_26_drive_0002_sync", (42, 54, 69)  # Eigen test frames
# 2011_09_26's rectified cameras (calib_cam_to_cam.txt) and Velodyne-to-camera calibration
KITTI_P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791], [0.0, 0.0, 1.0, 0.002745884]])
KITTI_P3 = np.array([[721.5377, 0.0, 609.5593, -339.5242], [0.0, 721.5377, 172.854, 2.199936], [0.0, 0.0, 1.0, 0.002729905]])
KITTI_R_RECT = np.array([[0.9999239, 0.00983776, -0.007445048], [-0.009869795, 0.9999421, -0.004278459],
                         [0.007402527, 0.004351614, 0.9999631]])
VELO_R = np.array([[7.533745e-03, -9.999714e-01, -6.166020e-04], [1.480249e-02, 7.280733e-04, -9.998902e-01],
                   [9.998621e-01, 7.523790e-03, 1.480755e-02]])
VELO_T = np.array([-4.069766e-03, -7.631618e-02, -2.717806e-01])
CS_SIZE = (1024, 2048)
CS_CAMERA = {"extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "x": 1.7, "y": 0.1, "yaw": -0.0195,
                           "z": 1.22},
             "intrinsic": {"fx": 2262.52, "fy": 2265.3017905988554, "u0": 1096.98, "v0": 513.137}}
CS_TRAIN = (("aachen", "aachen_000000_000019"), ("bochum", "bochum_000000_000313"))
CS_VAL = (("frankfurt", "frankfurt_000000_000294"),)
SN_25K_SIZE, SN_COLOR_SIZE = (480, 640), (968, 1296)  # (H, W): the 25k jpgs, the colour camera (SensReader)
SN_K = np.array([[1169.62, 0.0, 646.295, 0.0], [0.0, 1167.11, 489.927, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])
SN_FRAMES = (0, 100, 200)
SN_SEQUENCE_FRAMES = (0, 10, 20, 100, 110, 120)  # two snippets at the paper's spacing: every 100, 10 apart
SUN_FRAMES = [  # (frame folder under root, split, (H, W)): the sensors' image sizes
    ("SUNRGBD/kv1/NYUdata/NYU0001", "train", (427, 561)),
    ("SUNRGBD/kv2/kinect2data/000002_2014-05-26_14-23-37_260595134347_rgbf000103-resize", "train", (530, 730)),
    ("SUNRGBD/realsense/lg/2014_10_24-15_40_45-1311000073", "test", (531, 681)),
    ("SUNRGBD/xtion/xtion_align_data/2014_10_24-15_40_45-1311000074", "test", (441, 591)),
]


def texture(shape: tuple[int, int], seed: int, channels: int = 3) -> np.ndarray:
    """(H, W, channels) uint8: smooth random colour fields (~1/32 of the size) plus sensor noise (sd 2 levels)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    coarse = rng.uniform(30, 225, (max(2, h // 32), max(2, w // 32), channels)).astype(np.float32)
    smooth = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC).reshape(h, w, channels)
    noisy = smooth + rng.normal(0, 2, (h, w, channels))
    return np.clip(noisy, 0, 255).astype(np.uint8)


def label_map(shape: tuple[int, int], ids: tuple[int, ...], seed: int) -> np.ndarray:
    """(H, W) uint8 blocky segments of the given class ids (~1/16 of the size each)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    coarse = rng.choice(np.array(ids, np.uint8), (max(2, h // 16), max(2, w // 16)))
    return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_NEAREST)


def smooth_depth(shape: tuple[int, int], near: float, far: float, seed: int) -> np.ndarray:
    """(H, W) float32 metres in [near, far], smooth."""
    return near + (far - near) * texture(shape, seed, channels=1)[..., 0].astype(np.float32) / 255.0


# ------------------------------------------------------------------------------------------------- KITTI
def write_kitti_raw(root: Path, train_frames: int) -> Path:
    """`<root>/2011_09_26/`: calibration, a training drive (`train_frames` frames, both cameras) and the Eigen test
    drive 0002 with its three Eigen frames and their Velodyne scans."""
    date = root / DATE
    h, w = KITTI_RAW_SIZE
    write_text(date / "calib_cam_to_cam.txt", "\n".join([
        "calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02", f"S_rect_02: {w:.6e} {h:.6e}",
        f"R_rect_00: {calib_row(KITTI_R_RECT)}", f"P_rect_02: {calib_row(KITTI_P2)}", f"P_rect_03: {calib_row(KITTI_P3)}",
    ]) + "\n")
    write_text(date / "calib_velo_to_cam.txt", f"calib_time: 15-Mar-2012 11:37:16\nR: {calib_row(VELO_R)}\n"
               f"T: {calib_row(VELO_T)}\ndelta_f: 0.000000e+00 0.000000e+00\ndelta_c: 0.000000e+00 0.000000e+00\n")
    for d, (drive, frames) in enumerate(((KITTI_TRAIN_DRIVE, range(train_frames)), (KITTI_TEST_DRIVE, KITTI_TEST_FRAMES))):
        for c, cam in enumerate(("02", "03")):
            for frame in frames:
                write_png(date / drive / f"image_{cam}" / "data" / f"{frame:010d}.png",
                          texture(KITTI_RAW_SIZE, 1000 * d + 100 * c + frame))
    for frame in KITTI_TEST_FRAMES:
        velo = date / KITTI_TEST_DRIVE / "velodyne_points" / "data" / f"{frame:010d}.bin"
        velo.parent.mkdir(parents=True, exist_ok=True)
        velodyne_scan(frame).tofile(velo)
    return root


def write_eigen_subset(path: Path) -> Path:
    """The shipped Eigen test list's lines for the frames written here (the test_depth split of the fixtures)."""
    wanted = {f"{DATE}/{KITTI_TEST_DRIVE} {frame:010d}" for frame in KITTI_TEST_FRAMES}
    lines = (ROOT / "splits" / "kitti" / "eigen_test_files.txt").read_text().splitlines()
    return write_text(path, "".join(line + "\n" for line in lines if line.rsplit(" ", 1)[0] in wanted))


def velodyne_scan(seed: int, points: int = 120_000) -> np.ndarray:
    """(N, 4) float32 x forward, y left, z up, reflectance: a real scan's count of points, all around the car."""
    rng = np.random.default_rng(seed)
    azimuth = rng.uniform(-np.pi, np.pi, points)
    elevation = rng.uniform(np.radians(-24.8), np.radians(2.0), points)  # an HDL-64E's vertical field of view
    distance = np.minimum(1.73 / np.maximum(np.sin(-elevation), 0.02), rng.uniform(5, 80, points))
    xyz = distance[:, None] * np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                        np.sin(elevation)], axis=1)
    return np.concatenate([xyz, rng.uniform(0, 1, (points, 1))], axis=1).astype(np.float32)


def write_kitti_odometry(root: Path, frames: int) -> Path:
    """`<root>/sequences/{09,10}/{image_2,calib.txt,times.txt}` and `poses/{09,10}.txt`: the real first poses."""
    for s, seq in enumerate(("09", "10")):
        folder = root / "sequences" / seq
        write_text(folder / "calib.txt", "".join(f"P{i}: {calib_row(KITTI_P2)}\n" for i in range(4))
                   + f"Tr: {calib_row(np.eye(4)[:3])}\n")
        write_text(folder / "times.txt", "".join(f"{0.1036 * i:.6e}\n" for i in range(frames)))
        for i in range(frames):
            write_png(folder / "image_2" / f"{i:06d}.png", texture(KITTI_ODOM_SIZE, 5000 + 1000 * s + i))
        poses = (ROOT / "splits" / "kitti" / "odometry_poses" / f"{seq}.txt").read_text().splitlines()[:frames]
        write_text(root / "poses" / f"{seq}.txt", "\n".join(poses) + "\n")
    return root


def write_kitti_semantics(root: Path, count: int) -> Path:
    """`<root>/training/image_2/00000N_10.png` and `training/semantic/00000N_10.png` (Cityscapes label ids)."""
    for i in range(count):
        write_png(root / "training" / "image_2" / f"{i:06d}_10.png", texture(KITTI_RAW_SIZE, 9000 + i))
        write_png(root / "training" / "semantic" / f"{i:06d}_10.png",
                  label_map(KITTI_RAW_SIZE, (7, 8, 11, 17, 21, 23, 24, 26), i))
    return root


# --------------------------------------------------------------------------------------------- Cityscapes
def write_cityscapes(root: Path, clip_frames: int) -> Path:
    """leftImg8bit, gtFine, camera and disparity of two train frames and one val frame, and of each `clip_frames`
    frames of its 30-frame clip around it (30: the whole clip, 19 frames before it and 10 after)."""
    before = min(19, max(clip_frames - 11, clip_frames // 2))
    after = min(10, clip_frames - 1 - before)
    for n, (split, frames) in enumerate((("train", CS_TRAIN), ("val", CS_VAL))):
        for m, (city, stem) in enumerate(frames):
            seed, number, prefix = 100 * n + 10 * m, int(stem[-6:]), stem.rsplit("_", 1)[0]
            write_png(root / "leftImg8bit" / split / city / f"{stem}_leftImg8bit.png", texture(CS_SIZE, seed))
            write_png(root / "gtFine" / split / city / f"{stem}_gtFine_labelIds.png",
                      label_map(CS_SIZE, (1, 7, 8, 11, 17, 21, 23, 24, 26), seed))
            write_text(root / "camera" / split / city / f"{stem}_camera.json", json.dumps(CS_CAMERA, indent=2))
            disparity = smooth_depth(CS_SIZE, 2.0, 120.0, seed)  # pixels
            write_png(root / "disparity" / split / city / f"{stem}_disparity.png",
                      (disparity * 256 + 1).astype(np.uint16))
            for frame in range(number - before, number + after + 1):
                write_png(root / "leftImg8bit_sequence" / split / city / f"{prefix}_{frame:06d}_leftImg8bit.png",
                          texture(CS_SIZE, seed + 1000 + frame))
    return root


# ------------------------------------------------------------------------------------------------ ScanNet
def write_scannet(root: Path) -> Path:
    """`<root>/scannet_frames_25k/<scene>/...` for a train and a val scene and `<root>/scans/<train scene>/`,
    a SensReader export with two snippets' frames."""
    for s, scene in enumerate((SN_TRAIN, SN_VAL)):
        folder = root / "scannet_frames_25k" / scene
        write_matrix(folder / "intrinsics_color.txt", SN_K)
        write_matrix(folder / "intrinsics_depth.txt", SN_K)
        for index in SN_FRAMES:
            name, seed = f"{index:06d}", 100 * s + index
            write_jpg(folder / "color" / f"{name}.jpg", texture(SN_25K_SIZE, seed))
            write_png(folder / "depth" / f"{name}.png", (smooth_depth(SN_25K_SIZE, 0.5, 6.0, seed) * 1000).astype(np.uint16))
            write_png(folder / "label" / f"{name}.png", label_map(SN_25K_SIZE, tuple(range(0, 41)), seed))
            write_matrix(folder / "pose" / f"{name}.txt", _room_pose(index))
    scan = root / "scans" / SN_TRAIN
    write_matrix(scan / "intrinsic" / "intrinsic_color.txt", SN_K)
    write_matrix(scan / "intrinsic" / "intrinsic_depth.txt", SN_K)
    for i in SN_SEQUENCE_FRAMES:
        write_jpg(scan / "color" / f"{i}.jpg", texture(SN_COLOR_SIZE, 7000 + i))
        write_matrix(scan / "pose" / f"{i}.txt", _room_pose(i))
    return root


def _room_pose(index: int) -> np.ndarray:
    """A hand-held camera's camera-to-world: 1 cm and 0.2 degrees of yaw a frame."""
    a = np.radians(0.2 * index)
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]]
    pose[:3, 3] = [0.01 * index, 0.0, 1.5]
    return pose


# ---------------------------------------------------------------------------------------------- SUN RGB-D
def write_sunrgbd(root: Path) -> Path:
    """SUNRGBD/<frame>/{image,depth,intrinsics.txt} at each sensor's size and the SUNRGBDtoolbox/ files."""
    labels = []
    for i, (folder, _, shape) in enumerate(SUN_FRAMES):
        name = Path(folder).name
        write_jpg(root / folder / "image" / f"{name}.jpg", texture(shape, 300 + i))
        mm = (smooth_depth(shape, 0.5, 8.0, 300 + i) * 1000).astype(np.uint16)
        write_png(root / folder / "depth" / f"{name}.png", (mm << 3) | (mm >> 13))  # the toolbox's bit rotation
        K = np.array([[0.9 * shape[1], 0.0, shape[1] / 2], [0.0, 0.9 * shape[1], shape[0] / 2], [0.0, 0.0, 1.0]])
        write_text(root / folder / "intrinsics.txt", "\n".join(" ".join(f"{v:g}" for v in r) for r in K) + "\n")
        labels.append(label_map(shape, tuple(range(0, 38)), 300 + i))
    return write_sun_toolbox(root, SUN_FRAMES, labels)


# ------------------------------------------------------------------------------------------------- all
# The public AdapNet++ releases (DeepSceneSeg/AdapNet-pp's README): zip name per dataset, and the checkpoint inside.
ADAPNET_RELEASES = {"cs": "adapnet++_cityscapes_rgb", "sn": "adapnet++_scannetv2_rgb", "sun": "adapnet++_sun_rgb"}
ADAPNET_PREFIX = "model.ckpt-150000"
# The public code's variable scope since 2019-03-04, under which its evaluate.py restores the releases; before,
# resnet_v1_50 (bss.nets.adapnet_public_variables.TF_SCOPES). Fixtures of either: `in_scope`.
ADAPNET_SCOPE = "resnet_v2_50"


def in_scope(tensors: dict[str, np.ndarray], scope: str) -> dict[str, np.ndarray]:
    """`tensors` with every name under one of the public scopes moved under `scope` (optimizer slots included;
    unscoped names, e.g. Global_Step, as they are)."""
    from bss.nets.adapnet_public_variables import TF_SCOPES

    def renamed(name: str) -> str:
        first, _, rest = name.partition("/")
        return f"{scope}/{rest}" if first in TF_SCOPES and rest else name

    return {renamed(name): value for name, value in tensors.items()}


def fake_public_variables(shapes: dict[str, tuple[int, ...]], seed: int = 0) -> dict[str, np.ndarray]:
    """Values of the right scale for a finite forward pass: kernels at std 1 / sqrt(fan-in), statistics near the
    identity, the input BatchNorm's near the 0-255 pixels'. `shapes`: TF names (all under one scope) -> shapes."""
    scope = next(iter(shapes)).split("/", 1)[0]
    rng = np.random.default_rng(seed)
    tensors = {}
    for name, shape in shapes.items():
        last = name.rsplit("/", 1)[-1]
        if last == "weights":
            value = rng.standard_normal(shape, np.float32) / np.float32(np.sqrt(np.prod(shape[:3])))
        elif last in ("gamma", "moving_variance"):
            value = rng.uniform(0.5, 1.5, shape).astype(np.float32)
        else:
            value = rng.normal(0.0, 0.1, shape).astype(np.float32)
        tensors[name] = value
    tensors[f"{scope}/conv0/BatchNorm/moving_mean"] += np.float32(128.0)
    tensors[f"{scope}/conv0/BatchNorm/moving_variance"] *= np.float32(64.0 ** 2)
    return tensors


def write_adapnet_release(root: Path, dataset: str, tensors: dict[str, np.ndarray] | None = None,
                          extra: dict[str, np.ndarray] | None = None, scope: str = ADAPNET_SCOPE) -> Path:
    """A public AdapNet++ release zip for `dataset` under `root`, named as the README links them: a folder with
    TF's `checkpoint` file (a path on the machine that trained), the V2 bundle (.index + .data) and the graph's
    .meta. `tensors`: the variables (default: fake_public_variables of the public variant's names and shapes), plus
    `extra` (optimizer slots, counters), written under `scope` (`in_scope`). Returns the zip's path; the folder
    stays beside it."""
    import zipfile

    from bss.data.classes import CLASSES
    from bss.nets import build_model
    from bss.nets.adapnet_public_variables import public_variable_shapes
    from bss.nets.tf_checkpoint import write_checkpoint

    if tensors is None:
        net = build_model("adapnet", variant="public", num_classes=len(CLASSES[dataset]))
        tensors = fake_public_variables(public_variable_shapes(net))
    release = ADAPNET_RELEASES[dataset]
    folder = root / release
    write_checkpoint(folder / ADAPNET_PREFIX, in_scope({**tensors, **(extra or {})}, scope))
    (folder / "checkpoint").write_text(f'model_checkpoint_path: "/home/trainer/checkpoints/{ADAPNET_PREFIX}"\n'
                                       f'all_model_checkpoint_paths: "/home/trainer/checkpoints/{ADAPNET_PREFIX}"\n')
    (folder / f"{ADAPNET_PREFIX}.meta").write_bytes(b"graph")
    zip_path = root / f"{release}.zip"
    with zipfile.ZipFile(zip_path, "w", zipfile.ZIP_STORED) as archive:
        archive.write(folder, f"{release}/")
        for path in sorted(folder.iterdir()):
            archive.write(path, f"{release}/{path.name}")
    return zip_path


def write_all(out: Path, kitti_train_frames: int = 8, odometry_frames: int = 11, semantics: int = 2,
              cityscapes_clip: int = 30, indoor: bool = True) -> dict[str, Path]:
    """Every dataset under `out` (without ScanNet and SUN RGB-D unless `indoor`); returns the roots as
    profiles/paper.yaml names them (datasets.<ds>.root and the path options), and the Eigen test list of the
    frames written."""
    roots = {"kitti_raw": write_kitti_raw(out / "kitti_raw", kitti_train_frames),
             "eigen_test_files": write_eigen_subset(out / "eigen_test_files.txt"),
             "kitti_odometry": write_kitti_odometry(out / "kitti_odometry", odometry_frames),
             "kitti_semantics": write_kitti_semantics(out / "kitti_semantics", semantics),
             "cityscapes": write_cityscapes(out / "cityscapes", cityscapes_clip)}
    if indoor:
        roots.update(scannet=write_scannet(out / "scannet"), sunrgbd=write_sunrgbd(out / "sunrgbd"))
    return roots


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__.splitlines()[-1].strip())
    for name, path in write_all(Path(sys.argv[1])).items():
        print(f"{name}: {path}")
