"""Class lists of the four datasets and the label mappings into them (REFERENCE.md §5).

Class indices are positions in these tuples; 255 (``VOID``) marks pixels that are ignored by every loss and
metric.
"""
from __future__ import annotations

import numpy as np

VOID = 255

CITYSCAPES_11 = (
    "sky", "building", "road", "sidewalk", "fence", "vegetation", "pole", "car", "sign", "pedestrian",
    "cyclist",
)

# The ScanNet v2 benchmark's 20 classes, with their NYU40 ids.
_SCANNET_NYU40 = (
    (1, "wall"), (2, "floor"), (3, "cabinet"), (4, "bed"), (5, "chair"), (6, "sofa"), (7, "table"),
    (8, "door"), (9, "window"), (10, "bookshelf"), (11, "picture"), (12, "counter"), (14, "desk"),
    (16, "curtain"), (24, "refrigerator"), (28, "shower curtain"), (33, "toilet"), (34, "sink"),
    (36, "bathtub"), (39, "otherfurniture"),
)
SCANNET_20 = tuple(name for _, name in _SCANNET_NYU40)

# SUN RGB-D's 37 classes are NYU40 ids 1..37 in this order.
SUNRGBD_37 = (
    "wall", "floor", "cabinet", "bed", "chair", "sofa", "table", "door", "window", "bookshelf", "picture",
    "counter", "blinds", "desk", "shelves", "curtain", "dresser", "pillow", "mirror", "floor mat", "clothes",
    "ceiling", "books", "refrigerator", "television", "paper", "towel", "shower curtain", "box", "whiteboard",
    "person", "night stand", "toilet", "sink", "lamp", "bathtub", "bag",
)

CLASSES = {"cs": CITYSCAPES_11, "k": CITYSCAPES_11, "sn": SCANNET_20, "sun": SUNRGBD_37}

# The paper's dataset each real adapter reads; a synthetic world is its own (options.world, default its name).
SOURCE_FAMILY = {"cityscapes": "cs", "kitti_raw": "k", "scannet": "sn", "sunrgbd": "sun"}
VIDEO_FAMILY_DEFAULT = "k"  # a user's video follows KITTI's conventions unless its options.like says otherwise


def family(manifest: dict) -> str:
    """The paper dataset (cs, k, sn, sun) whose conventions a prepared dataset follows, from its manifest: its class
    list, depth protocol (bss.evaluate.depth.protocol_for), paper resolution (bss.train.bootstrap) and palette.
    A dataset of any name has one: `prepare_cs416` of Cityscapes follows cs, a `source: video` its `options.like`."""
    source, options = manifest.get("source"), manifest.get("options") or {}
    if source in SOURCE_FAMILY:
        return SOURCE_FAMILY[source]
    if source == "video":
        return options.get("like", VIDEO_FAMILY_DEFAULT)
    return options.get("world", manifest["dataset"])

# Cityscapes label ids -> the 11 AdapNet++ classes; no public table exists, this is the project's mapping.
CITYSCAPES_ID_TO_11 = {
    23: 0,  # sky
    11: 1,  # building
    7: 2,  # road
    8: 3,  # sidewalk
    13: 4,  # fence
    21: 5,  # vegetation
    17: 6,  # pole
    26: 7, 27: 7, 28: 7,  # car, truck, bus
    20: 8,  # traffic sign
    24: 9,  # person
    25: 10, 32: 10, 33: 10,  # rider, motorcycle, bicycle
}

NYU40_TO_SCANNET20 = {nyu: index for index, (nyu, _) in enumerate(_SCANNET_NYU40)}
NYU40_TO_SUNRGBD37 = {nyu: nyu - 1 for nyu in range(1, 38)}

# The 19 classes SUN RGB-D shares with ScanNet (all but otherfurniture): SUN index -> ScanNet index.
SUN_TO_SCANNET = {
    SUNRGBD_37.index(name): SCANNET_20.index(name) for name in SCANNET_20 if name in SUNRGBD_37
}
assert len(SUN_TO_SCANNET) == 19, "SUN RGB-D must share exactly 19 classes with ScanNet"


def lut(mapping: dict[int, int], size: int = 256) -> np.ndarray:
    """Lookup table (size,) uint8 that applies ``mapping``; ids it does not name become VOID."""
    table = np.full(size, VOID, dtype=np.uint8)
    for source, target in mapping.items():
        table[source] = target
    return table
