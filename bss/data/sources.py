"""Registry of data sources: `SOURCES[name](ds_name, DatasetConfig) -> (classes, {split: SplitSource})`.

`synthetic` renders the stand-in world of the same name (bss.data.synthetic); the real adapters register
themselves here under the names params.yaml uses (kitti_raw, cityscapes, scannet, sunrgbd).
"""
from __future__ import annotations

import functools

from bss.config import ConfigError
from bss.data import cityscapes, kitti, scannet, sunrgbd, synthetic
from bss.data.classes import CLASSES
from bss.data.snippets import SplitSource

# split name -> kind; odometry sequences exist only for the outdoor worlds (KITTI's 09 and 10)
SPLIT_KINDS = {"train": "frames", "snippets": "snippets", "test": "frames", "odom_09": "sequence",
               "odom_10": "sequence"}
_SYNTHETIC_OPTIONS = {"world", "frame_skip"}


def synthetic_source(ds: str, cfg) -> tuple[tuple[str, ...], dict[str, SplitSource]]:
    """The rendered world `options.world` (default: the dataset's own name) with the splits params ask for."""
    key = f"datasets.{ds}"
    options = dict(cfg.options or {})
    unknown = set(options) - _SYNTHETIC_OPTIONS
    if unknown:
        raise ConfigError(f"{key}.options: unknown keys {sorted(unknown)}; "
                          f"synthetic takes {sorted(_SYNTHETIC_OPTIONS)}")
    world = options.get("world", ds)
    if world not in synthetic.WORLDS:
        raise ConfigError(f"{key}: unknown synthetic world {world!r}; expected one of {list(synthetic.WORLDS)} "
                          f"(set {key}.options.world)")
    for name in ("height", "width"):
        value = getattr(cfg, name)
        if not isinstance(value, int) or value < 16:
            raise ConfigError(f"{key}.{name}: expected an integer >= 16, got {value!r}")
    frame_skip = options.get("frame_skip", 10)
    if not isinstance(frame_skip, int) or frame_skip < 1:
        raise ConfigError(f"{key}.options.frame_skip: expected a positive integer, got {frame_skip!r}")
    allowed = [s for s in SPLIT_KINDS if world in synthetic.OUTDOOR or SPLIT_KINDS[s] != "sequence"]
    if not cfg.splits:
        raise ConfigError(f"{key}.splits: no splits; expected some of {allowed}")
    splits = {}
    spec = synthetic.WorldSpec(world, int(cfg.seed), cfg.height, cfg.width, frame_skip)
    load = functools.partial(synthetic.render_item, spec)
    for split, count in cfg.splits.items():
        if split not in allowed:
            raise ConfigError(f"{key}.splits: unknown split {split!r} for world {world!r}; expected some of {allowed}")
        if not isinstance(count, int) or isinstance(count, bool) or count <= 0:
            raise ConfigError(f"{key}.splits.{split}: expected a positive number of items, got {count!r}")
        kind = SPLIT_KINDS[split]
        splits[split] = SplitSource(kind, [(split, kind, i) for i in range(count)], load)
    return CLASSES[world], splits


SOURCES = {"synthetic": synthetic_source, "kitti_raw": kitti.kitti_splits, "cityscapes": cityscapes.cityscapes_splits,
           "scannet": scannet.scannet_splits, "sunrgbd": sunrgbd.sunrgbd_splits}
