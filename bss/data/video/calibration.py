"""A video's camera: its intrinsics (options or a calibration file), and the geometry that turns a source frame
into a prepared one (undistort, crop, resize) with the intrinsics of the result.

Pixel convention (as the rest of bss): integer coordinates are pixel centres, so a centred principal point of
a W-wide image is cx = (W - 1) / 2; OpenCV's calibration and undistortion use the same one.

Calibration files (`options.calibration`), told apart by their content:
- OpenCV's FileStorage YAML or XML (`%YAML:1.0` or `<?xml`; also a ROS camera_info YAML with `data:` lists):
  `camera_matrix` or `K`, and optionally `distortion_coefficients` or `D`;
- KITTI's calib_cam_to_cam.txt (lines `key: numbers`): P_rect_<camera> (the rectified images of the raw
  data's `_sync` folders, no distortion) or else K_<camera> with D_<camera> (the unrectified `_extract` ones);
- otherwise a whitespace text matrix (numpy.loadtxt): 3x3, or 3x4 whose left 3x3 is used.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bss.data.realio import DatasetError, existing_file, read_key_values, resize_nearest, scale_intrinsics

DISTORTION_SIZES = (4, 5, 8, 12, 14)  # k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]], OpenCV's order
_MATRIX_KEYS = ("camera_matrix", "K")
_DISTORTION_KEYS = ("distortion_coefficients", "D")


def _opencv_node(fs: cv2.FileStorage, keys: tuple[str, ...]) -> np.ndarray | None:
    """The numbers of the first of `keys` in a FileStorage: an opencv-matrix, a sequence, or a ROS `data:` map."""
    for key in keys:
        node = fs.getNode(key)
        if node.empty() or node.isNone():
            continue
        if node.isMap() and not node.getNode("data").empty():  # ROS camera_info: {rows, cols, data: [...]}
            node = node.getNode("data")
        if node.isSeq():
            return np.array([node.at(i).real() for i in range(node.size())], np.float64)
        return np.asarray(node.mat(), np.float64).ravel()
    return None


def _read_opencv(path: Path) -> tuple[np.ndarray, tuple[float, ...]]:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        matrix, dist = _opencv_node(fs, _MATRIX_KEYS), _opencv_node(fs, _DISTORTION_KEYS)
    except (cv2.error, SystemError) as error:  # a parse error reaches Python as SystemError from cv2.error
        cause = error.__cause__ or error
        raise DatasetError(f"{path}: not an OpenCV calibration file that parses "
                           f"({getattr(cause, 'err', str(cause)).strip()})") from None
    if matrix is None or matrix.size != 9:
        raise DatasetError(f"{path}: expected a 3x3 `camera_matrix` or `K` in this OpenCV file, got "
                           f"{'none' if matrix is None else f'{matrix.size} numbers'}")
    return matrix.reshape(3, 3), () if dist is None else tuple(float(v) for v in dist)


def _read_kitti(path: Path, camera: str) -> tuple[np.ndarray, tuple[float, ...]]:
    values = read_key_values(path, skip=("calib_time",))
    for key, size, dist in ((f"P_rect_{camera}", 12, None), (f"K_{camera}", 9, f"D_{camera}")):
        if key in values:
            if values[key].size != size:
                raise DatasetError(f"{path}: calibration key {key!r} has {values[key].size} values, expected {size}")
            matrix = values[key].reshape(3, -1)[:, :3]
            return matrix, tuple(float(v) for v in values.get(dist, ())) if dist else ()
    raise DatasetError(f"{path}: no P_rect_{camera} or K_{camera} for camera {camera!r} (have {sorted(values)}; "
                       "set options.camera to one of its cameras)")


def _read_text_matrix(path: Path) -> np.ndarray:
    try:
        matrix = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as error:
        raise DatasetError(f"{path}: expected a 3x3 matrix of numbers ({error})") from None
    if matrix.shape not in ((3, 3), (3, 4)):
        raise DatasetError(f"{path}: expected a 3x3 matrix of numbers (or a 3x4 projection), got shape {matrix.shape}")
    return matrix[:, :3]


def read_calibration(path: str | Path, camera: str = "02") -> tuple[np.ndarray, tuple[float, ...]]:
    """A calibration file -> ((3, 3) float64 intrinsics, distortion coefficients, () when it has none)."""
    path = existing_file(path, "a calibration file: 3x3 text matrix, OpenCV YAML/XML or KITTI calib_cam_to_cam.txt")
    head = path.read_bytes()[:256].lstrip()
    if head.startswith((b"%YAML", b"<?xml")) or path.suffix.lower() in (".yaml", ".yml", ".xml"):
        K, dist = _read_opencv(path)
    elif any(":" in line for line in path.read_text(errors="replace").splitlines() if line.strip()):
        K, dist = _read_kitti(path, camera)
    else:
        K, dist = _read_text_matrix(path), ()
    if dist and len(dist) not in DISTORTION_SIZES:
        raise DatasetError(f"{path}: {len(dist)} distortion coefficients; OpenCV takes {DISTORTION_SIZES}")
    if not np.allclose(K[2], (0, 0, 1)) or K[1, 0] != 0 or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DatasetError(f"{path}: not a camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0: "
                           f"{K.tolist()}")
    return K, dist


@functools.lru_cache(maxsize=4)
def _undistort_maps(geometry: "Geometry") -> tuple[np.ndarray, np.ndarray]:
    h, w = geometry.source_size
    K, D = np.array(geometry.K, np.float64).reshape(3, 3), np.array(geometry.distortion, np.float64)
    return cv2.initUndistortRectifyMap(K, D, None, geometry.undistorted_K(), (w, h), cv2.CV_32FC1)


@dataclass(frozen=True)
class Geometry:
    """Source frame (source_size) -> prepared frame (size): undistort (when `distortion` is set), crop, resize.

    K: the source intrinsics, row-major 9 floats; distortion: OpenCV's coefficients, () for none; crop: (top,
    bottom, left, right) pixels removed after undistortion; size: the prepared (height, width). Hashable and with
    a stable repr (it is part of the prepared shards' keys).
    """

    source_size: tuple[int, int]
    K: tuple[float, ...]
    distortion: tuple[float, ...]
    crop: tuple[int, int, int, int]
    size: tuple[int, int]

    def undistorted_K(self) -> np.ndarray:
        """(3, 3) intrinsics after undistortion: OpenCV's optimal new camera matrix at alpha 0, which keeps only
        pixels seen by the camera (no black corners for the photometric loss to match)."""
        K = np.array(self.K, np.float64).reshape(3, 3)
        if not any(self.distortion):
            return K
        h, w = self.source_size
        new, _ = cv2.getOptimalNewCameraMatrix(K, np.array(self.distortion, np.float64), (w, h), 0.0, (w, h))
        return new

    def cropped_size(self) -> tuple[int, int]:
        top, bottom, left, right = self.crop
        return self.source_size[0] - top - bottom, self.source_size[1] - left - right

    def intrinsics(self) -> np.ndarray:
        """(3, 3) float32 intrinsics of the prepared frames: a crop shifts the principal point by the pixels
        removed above and left of it; the resize scales about pixel centres (realio.scale_intrinsics)."""
        K = self.undistorted_K().copy()
        K[0, 2] -= self.crop[2]
        K[1, 2] -= self.crop[0]
        (h, w), (H, W) = self.cropped_size(), self.size
        return scale_intrinsics(K, W / w, H / h).astype(np.float32)

    def _warp(self, array: np.ndarray, interpolation: int, border: float) -> np.ndarray:
        if any(self.distortion):
            mx, my = _undistort_maps(self)
            array = cv2.remap(array, mx, my, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=border)
        top, bottom, left, right = self.crop
        h, w = array.shape[:2]
        return array[top:h - bottom, left:w - right]

    def image(self, rgb: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 source frame -> (H, W, 3) uint8 prepared frame (area resize, as the other adapters)."""
        H, W = self.size
        return cv2.resize(self._warp(rgb, cv2.INTER_LINEAR, 0), (W, H), interpolation=cv2.INTER_AREA)

    def nearest(self, array: np.ndarray, border: float) -> np.ndarray:
        """Labels or depth (h, w) -> (H, W) by nearest neighbour, never blending classes or depths."""
        H, W = self.size
        return resize_nearest(np.ascontiguousarray(self._warp(array, cv2.INTER_NEAREST, border)), H, W)
