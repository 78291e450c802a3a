"""The paper's published numbers (Zhang & Leonard, IROS 2021, §IV), transcribed from its Tables I-IV.

These are printed beside ours in every table, always labeled "paper". Class IoU in %, baseline rows
absolute, bootstrapped rows as the signed change over the baseline; None where the paper has "n/a".
Class keys are the names in bss.data.classes (the paper's "Rider" column, which includes bicycles and
motorcycles, is our "cyclist"; "Pedestrians" is "pedestrian"; "Traffic Sign" is "sign").
"""
from __future__ import annotations

from bss.data.classes import CITYSCAPES_11, SCANNET_20


def _row(names, values):
    if len(names) != len(values):
        raise AssertionError(f"{len(values)} values for {len(names)} classes")
    return dict(zip(names, values))


_SN = ("mean",) + SCANNET_20
_CS = ("mean",) + CITYSCAPES_11

# Table I: ScanNet 20-class IoU; test on ScanNet. Keys: experiment -> {"baseline": ..., "delta": ...}.
TABLE1 = {
    "sn2sn": {
        "baseline": _row(_SN, (53.0, 71.2, 80.6, 46.7, 61.0, 59.0, 55.2, 58.6, 54.9, 37.5, 52.4, 26.7, 33.1,
                               40.0, 37.6, 54.6, 54.9, 81.7, 55.1, 68.7, 31.6)),
        "delta": _row(_SN, (2.7, 2.4, 0.7, 6.4, 3.2, 3.2, 4.3, 1.1, 2.3, 4.1, 3.6, -0.9, 2.5,
                            8.4, 2.3, 3.5, -5.4, 3.4, -0.2, 5.9, 3.0)),
    },
    "sun2sn": {
        "baseline": _row(_SN, (39.6, 67.3, 74.3, 28.8, 44.3, 52.2, 45.5, 45.5, 38.9, 30.1, 16.6, 28.5, 23.6,
                               21.3, 30.9, 44.0, 1.9, 66.8, 43.6, 49.0, None)),
        "delta": _row(_SN, (2.4, 1.1, 2.6, 5.3, 3.0, 2.1, -0.4, 4.8, 4.0, 2.0, 13.1, 6.9, -5.4,
                            9.7, 2.8, -7.4, -1.9, 7.0, 3.7, -8.5, None)),
    },
}

# Table II: the 11 AdapNet++ Cityscapes classes; cs2cs tests on Cityscapes, cs2k on KITTI semantics.
TABLE2 = {
    "cs2cs": {
        "baseline": _row(_CS, (80.2, 94.0, 91.5, 96.6, 83.6, 54.9, 92.1, 56.7, 93.5, 72.8, 74.7, 72.4)),
        "delta": _row(_CS, (0.3, -0.1, 0.1, 0.0, 0.1, 1.6, 0.0, 0.6, 0.1, 0.7, 0.1, 0.1)),
    },
    "cs2k": {
        "baseline": _row(_CS, (53.5, 92.3, 77.8, 86.9, 40.0, 28.9, 87.5, 42.0, 73.7, 39.9, 12.2, 6.9)),
        "delta": _row(_CS, (4.2, 0.7, 3.1, 1.7, 2.7, 4.1, 2.4, 4.7, 5.9, 8.5, 10.0, 2.9)),
    },
}

DEPTH_COLUMNS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "scale")

# Table III: depth on KITTI's Eigen split (416x128) and ScanNet (768x384).
# Keys: experiment -> model ("sup", "self", "boot") -> metrics; scale None where the paper has "n/a".
TABLE3 = {
    "cs2k": {
        "sup": _row(DEPTH_COLUMNS, (0.200, 2.138, 7.085, 0.267, 0.734, 0.909, 0.962, 1.02)),
        "self": _row(DEPTH_COLUMNS, (0.181, 1.760, 6.373, 0.260, 0.751, 0.911, 0.962, 1.09)),
        "boot": _row(DEPTH_COLUMNS, (0.173, 1.751, 6.204, 0.254, 0.769, 0.922, 0.966, 0.98)),
    },
    "sn2sn": {
        "sup": _row(DEPTH_COLUMNS, (0.159, 0.108, 0.366, 0.219, 0.810, 0.943, 0.978, 0.97)),
        "self": _row(DEPTH_COLUMNS, (0.626, 3.610, 1.655, 0.498, 0.538, 0.771, 0.865, 6.83)),
        "boot": _row(DEPTH_COLUMNS, (0.156, 0.105, 0.359, 0.215, 0.820, 0.947, 0.980, 0.97)),
    },
}
TABLE3_RESOLUTION = {"cs2k": "416x128", "sn2sn": "768x384"}

# Prior methods in Table III (KITTI Eigen split), for context only.
TABLE3_OTHERS = (
    ("Eigen et al.", "k", "", _row(DEPTH_COLUMNS, (0.203, 1.548, 6.307, 0.282, 0.702, 0.890, 0.958, None))),
    ("Liu et al.", "k", "", _row(DEPTH_COLUMNS, (0.202, 1.614, 6.523, 0.275, 0.678, 0.895, 0.965, None))),
    ("Zhou et al.", "", "cs+k", _row(DEPTH_COLUMNS, (0.198, 1.836, 6.565, 0.275, 0.718, 0.901, 0.960, None))),
)

# Table IV: ATE (mean, std) on KITTI odometry 09 and 10, 5-frame snippets.
TABLE4 = {
    "Zhou et al.": {"09": (0.021, 0.017), "10": (0.020, 0.015)},
    "Ours (416x128)": {"09": (0.014, 0.012), "10": (0.011, 0.013)},
}

# What the paper's numbers were made from, for the "made from" lines.
PAPER_DATA = {
    "table1": "real ScanNet v2 25k val frames, 768x384, public AdapNet++ checkpoints (full width)",
    "table2": "real Cityscapes val (hood cropped) and KITTI semantics 200 training images, 768x384, full width",
    "table3": "real KITTI Eigen test split (416x128) and ScanNet v2 25k val (768x384), full width",
    "table4": "real KITTI odometry sequences 09 and 10, 416x128, full width",
}
