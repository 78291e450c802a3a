"""`datasets.<ds>` of source `video`: its roots and options, checked before any frame is read, and the
geometry once the first frame's size is known (each error names the key and what was expected)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bss.config import ConfigError
from bss.data import classes as class_lists
from bss.data.realio import check_options
from bss.data.video.calibration import DISTORTION_SIZES, Geometry, read_calibration
from bss.data.video.decode import Recording, recording
from bss.data.video.motion import STATIC_THRESHOLD

DEFAULTS = {
    "fx": None, "fy": None, "cx": None, "cy": None,  # intrinsics in the source's pixels, or:
    "calibration": None,  # a calibration file (bss.data.video.calibration)
    "camera": "02",  # the camera of a KITTI calib_cam_to_cam.txt
    "distortion": None,  # k1 k2 p1 p2 [k3 [k4 k5 k6]]; overrides a calibration file's
    "crop": [0, 0, 0, 0],  # top, bottom, left, right: source pixels removed (after undistortion)
    "frame_step": 1,  # video frames between snippet frames
    "start": 0, "end": None,  # frame indices of each recording, end exclusive (None: its last frame)
    "heldout": 0.1,  # share of the snippets held out for evaluation (with a heldout split)
    "chunk": 100,  # snippets per contiguous chunk of the time split
    "static_threshold": STATIC_THRESHOLD,  # px at the prepared size: slower snippets are dropped
    "labels": None, "classes": None, "depth": None,  # the test split's files and its class list
    # the paper dataset whose conventions it follows: depth protocol, the paper's resolution (bss.data.classes.family)
    "like": class_lists.VIDEO_FAMILY_DEFAULT,
}
_INTRINSICS = ("fx", "fy", "cx", "cy")
# class lists options.classes may name: bss.data.classes' tuples, and the datasets' names (cs, k, sn, sun)
NAMED_CLASSES = {**{name: value for name, value in vars(class_lists).items()
                    if name.isupper() and isinstance(value, tuple) and all(isinstance(v, str) for v in value)},
                 **class_lists.CLASSES}


@dataclass(frozen=True)
class VideoOptions:
    K: tuple[float, ...] | None  # from fx..cy; None: from the calibration file
    calibration: str | None
    camera: str
    distortion: tuple[float, ...] | None
    crop: tuple[int, int, int, int]
    frame_step: int
    start: int
    end: int | None
    heldout: float
    chunk: int
    static_threshold: float
    labels: str | None
    classes: tuple[str, ...] | None
    depth: str | None


def _number(key: str, value: Any, minimum: float | None = None, integer: bool = False) -> Any:
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value) or \
            (minimum is not None and value < minimum):
        what = "an integer" if integer else "a number"
        raise ConfigError(f"{key}: expected {what}{'' if minimum is None else f' >= {minimum}'}, got {value!r}")
    return value


def _classes(key: str, value: Any) -> tuple[str, ...] | None:
    if value is None:
        return None
    if isinstance(value, str):
        if value not in NAMED_CLASSES:
            raise ConfigError(f"{key}: unknown class list {value!r}; expected one of {sorted(NAMED_CLASSES)} "
                              "(bss.data.classes) or a list of class names")
        return tuple(NAMED_CLASSES[value])
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value) or len(value) > 255:
        raise ConfigError(f"{key}: expected a class list's name or a list of 1..255 class names, got {value!r}")
    return tuple(value)


def _roots(ds: str, root: Any) -> list[Recording]:
    key = f"datasets.{ds}.root"
    roots = root if isinstance(root, list) else [root]
    if not roots or not all(isinstance(r, str) and r for r in roots):
        raise ConfigError(f"{key}: expected a video file, a folder of frames, or a list of them, got {root!r}")
    return [recording(Path(r), key) for r in roots]


def check(ds: str, cfg) -> tuple[VideoOptions, list[Recording]]:
    """The checked options and the recordings of `datasets.<ds>` (no frame decoded yet)."""
    key = f"datasets.{ds}.options"
    raw = dict(cfg.options or {})
    o = check_options(ds, "video", raw, DEFAULTS)
    given = [name for name in _INTRINSICS if o[name] is not None]
    if given and o["calibration"] is not None:
        raise ConfigError(f"{key}: both {given} and calibration set; give the intrinsics one way")
    if o["calibration"] is None and len(given) < 4:
        missing = [name for name in _INTRINSICS if o[name] is None]
        raise ConfigError(f"{key}: intrinsics missing: set {missing} (pixels of the source frames) or calibration "
                          "(a 3x3 text matrix, OpenCV YAML or KITTI calib_cam_to_cam.txt)")
    K = None
    if o["calibration"] is None:
        fx, fy, cx, cy = (_number(f"{key}.{name}", o[name]) for name in _INTRINSICS)
        K = (float(fx), 0.0, float(cx), 0.0, float(fy), float(cy), 0.0, 0.0, 1.0)
    elif not isinstance(o["calibration"], str):
        raise ConfigError(f"{key}.calibration: expected a file path, got {o['calibration']!r}")
    if o["like"] not in class_lists.CLASSES:
        raise ConfigError(f"{key}.like: expected one of {sorted(class_lists.CLASSES)} (the paper dataset whose depth "
                          f"protocol and resolution the video follows), got {o['like']!r}")
    if not isinstance(o["camera"], str):
        raise ConfigError(f"{key}.camera: expected a KITTI camera name such as '02' (quoted), got {o['camera']!r}")
    distortion = o["distortion"]
    if distortion is not None:
        if not isinstance(distortion, list) or len(distortion) not in DISTORTION_SIZES:
            raise ConfigError(f"{key}.distortion: expected {', '.join(map(str, DISTORTION_SIZES))} numbers (k1 k2 "
                              f"p1 p2 [k3 ...], OpenCV's order), got {distortion!r}")
        distortion = tuple(float(_number(f"{key}.distortion", v)) for v in distortion)
    crop = o["crop"]
    if not isinstance(crop, list) or len(crop) != 4:
        raise ConfigError(f"{key}.crop: expected [top, bottom, left, right] pixels, got {crop!r}")
    crop = tuple(_number(f"{key}.crop", v, 0, integer=True) for v in crop)
    step = _number(f"{key}.frame_step", o["frame_step"], 1, integer=True)
    start = _number(f"{key}.start", o["start"], 0, integer=True)
    end = None if o["end"] is None else _number(f"{key}.end", o["end"], start + 1, integer=True)
    heldout = _number(f"{key}.heldout", o["heldout"], 0)
    if heldout >= 1:
        raise ConfigError(f"{key}.heldout: expected a share in [0, 1), got {heldout!r}")
    if "heldout" in raw and "heldout" not in cfg.splits:
        raise ConfigError(f"{key}.heldout: set, but datasets.{ds}.splits has no heldout; add heldout: <count>")
    if heldout == 0 and "heldout" in cfg.splits:
        raise ConfigError(f"{key}.heldout: 0 holds no snippet out, but datasets.{ds}.splits has heldout")
    for name in ("labels", "depth"):
        if o[name] is not None and not isinstance(o[name], str):
            raise ConfigError(f"{key}.{name}: expected a folder path, got {o[name]!r}")
    classes = _classes(f"{key}.classes", o["classes"])
    if o["labels"] is not None and classes is None:
        raise ConfigError(f"{key}.classes: labels need their class list (a name in bss.data.classes, e.g. "
                          "CITYSCAPES_11, or a list of names)")
    opts = VideoOptions(K=K, calibration=o["calibration"], camera=o["camera"], distortion=distortion, crop=crop,
                        frame_step=step, start=start, end=end, heldout=float(heldout),
                        chunk=_number(f"{key}.chunk", o["chunk"], 1, integer=True),
                        static_threshold=float(_number(f"{key}.static_threshold", o["static_threshold"], 0)),
                        labels=o["labels"], classes=classes, depth=o["depth"])
    return opts, _roots(ds, cfg.root)


def geometry(ds: str, opts: VideoOptions, source_size: tuple[int, int], size: tuple[int, int], first: str) -> Geometry:
    """The Geometry of frames of `source_size` (h, w), checked: the principal point inside the frame, a crop
    that leaves pixels. `first` names the frame the size was read from."""
    key = f"datasets.{ds}.options"
    h, w = source_size
    if opts.K is None:
        K, distortion = read_calibration(opts.calibration, opts.camera)
        K, origin = tuple(float(v) for v in K.ravel()), f"{key}.calibration ({opts.calibration})"
    else:
        K, distortion, origin = opts.K, (), f"{key}.fx/fy/cx/cy"
    cx, cy = K[2], K[5]
    if not (0 <= cx < w and 0 <= cy < h):
        raise ConfigError(f"{origin}: principal point (cx, cy) = ({cx:g}, {cy:g}) lies outside the {w}x{h} frames "
                          f"of {first} (expected 0 <= cx < {w}, 0 <= cy < {h}: intrinsics in the source frames' "
                          "pixels; scale a calibration made at another size)")
    if K[0] <= 0 or K[4] <= 0:
        raise ConfigError(f"{origin}: focal lengths fx, fy must be positive, got {K[0]:g}, {K[4]:g}")
    top, bottom, left, right = opts.crop
    if top + bottom >= h or left + right >= w:
        raise ConfigError(f"{key}.crop: [{top}, {bottom}, {left}, {right}] leaves nothing of the {w}x{h} frames of "
                          f"{first} (top + bottom < {h} and left + right < {w} needed)")
    dist = opts.distortion if opts.distortion is not None else distortion
    return Geometry(source_size=(h, w), K=K, distortion=tuple(dist) if any(dist) else (), crop=opts.crop,
                    size=tuple(size))
