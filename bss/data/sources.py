"""Registry of data sources: `SOURCES[name](ds_name, DatasetConfig) -> (classes, {split: SplitSource})`, or with
a third element, a dict that prepare adds to the manifest (`video`: what it measured of the frames).

`synthetic` renders the stand-in world of the same name (bss.data.synthetic); the real adapters register
themselves here under the names params.yaml uses (kitti_raw, cityscapes, scannet, sunrgbd, and video for a
camera's own video: bss.data.video).
"""
from __future__ import annotations

import dataclasses
import functools

from bss.config import ConfigError
from bss.data import cityscapes, kitti, scannet, sunrgbd, synthetic, video
from bss.data.classes import CLASSES
from bss.data.snippets import SplitSource

# split name -> kind of the prepared format; odometry sequences exist only for the outdoor worlds (KITTI's 09
# and 10). probe: 3-frame snippets WITH depth and labels, for the semantic-consistency diagnostic
# (bss.evaluate.consistency); nothing trains on it.
SPLIT_KINDS = {"train": "frames", "snippets": "snippets", "test": "frames", "odom_09": "sequence",
               "odom_10": "sequence", "probe": "snippets"}
# Splits that render_item draws otherwise than their prepared kind says (the training snippets stay unlabelled).
_RENDER_KINDS = {"probe": "labelled_snippets"}
CLEAN_PROBE = "probe_clean"  # with a camera: the probe's snippets (same scenes) through a perfect camera
_SYNTHETIC_OPTIONS = {"world", "frame_skip", "snippet_skip", "camera"}
# The spacing of snippet frames, in video frames: (option, default, frame rate) by whether the world is outdoor.
_SKIPS = {False: ("frame_skip", 10, "30 fps"), True: ("snippet_skip", 1, "10 Hz (k) or 17 Hz (cs)")}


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
    outdoor = world in synthetic.OUTDOOR
    (name, default, fps), other = _SKIPS[outdoor], _SKIPS[not outdoor][0]
    if other in options:
        raise ConfigError(f"{key}.options.{other}: world {world!r} takes {name} instead ({fps} frames between "
                          "snippet frames)")
    skip = options.get(name, default)
    if not isinstance(skip, int) or isinstance(skip, bool) or skip < 1:
        raise ConfigError(f"{key}.options.{name}: expected a positive integer, got {skip!r}")
    camera = options.get("camera", synthetic.WorldSpec.camera)
    if not isinstance(camera, bool):
        raise ConfigError(f"{key}.options.camera: expected true (the world's camera, bss.data.synthetic.camera) or "
                          f"false (a perfect camera), got {camera!r}")
    allowed = [s for s in SPLIT_KINDS if world in synthetic.OUTDOOR or SPLIT_KINDS[s] != "sequence"]
    if not cfg.splits:
        raise ConfigError(f"{key}.splits: no splits; expected some of {allowed}")
    splits = {}
    spec = synthetic.WorldSpec(world, int(cfg.seed), cfg.height, cfg.width, camera=camera, **{name: skip})
    load = functools.partial(synthetic.render_item, spec)
    for split, count in cfg.splits.items():
        if split not in allowed:
            raise ConfigError(f"{key}.splits: unknown split {split!r} for world {world!r}; expected some of {allowed}")
        if not isinstance(count, int) or isinstance(count, bool) or count <= 0:
            raise ConfigError(f"{key}.splits.{split}: expected a positive number of items, got {count!r}")
        kind = SPLIT_KINDS[split]
        frames = synthetic.drive_frames(world, split) if kind == "sequence" else None
        if frames is not None and count > frames:
            raise ConfigError(f"{key}.splits.{split}: {count} frames asked for; the real drive it follows "
                              f"has {frames} (bss.data.synthetic.DRIVES)")
        rendered = _RENDER_KINDS.get(split, kind)
        splits[split] = SplitSource(kind, [(split, rendered, i) for i in range(count)], load)
    if camera and "probe" in splits:  # the probe's snippets through a perfect camera: what the camera does
        clean = functools.partial(synthetic.render_item, dataclasses.replace(spec, camera=False))
        splits[CLEAN_PROBE] = SplitSource("snippets", splits["probe"].items, clean)
    return CLASSES[world], splits


def camera_model(ds: str, cfg) -> str | None:
    """The camera a synthetic dataset's frames go through (its model, or "perfect"); None for real data."""
    if cfg.source != "synthetic":
        return None
    options = cfg.options or {}
    if not options.get("camera", synthetic.WorldSpec.camera):
        return "perfect"
    return synthetic.camera.CAMERAS[options.get("world", ds)].model


SOURCES = {"synthetic": synthetic_source, "kitti_raw": kitti.kitti_splits, "cityscapes": cityscapes.cityscapes_splits,
           "scannet": scannet.scannet_splits, "sunrgbd": sunrgbd.sunrgbd_splits, "video": video.video_splits}
