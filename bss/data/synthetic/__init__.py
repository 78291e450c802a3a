"""Rendered stand-in worlds for Cityscapes (`cs`), KITTI (`k`), ScanNet (`sn`) and SUN RGB-D (`sun`).

A small numpy ray caster over analytic primitives (oriented boxes, vertical cylinders, spheres, the ground
plane and room shells). Textures live in each object's own coordinates and shading is Lambertian with a
fixed light, so a static surface's radiance is the same from every view: the photometric assumption of the
paper's eq. (2) holds exactly up to sampling. Texture octaves finer than the pixel footprint are faded out (the
footprint is known analytically from depth), which keeps sampling differences between views small. The stored
frames then pass through the world's camera (`WorldSpec.camera`, bss.data.synthetic.camera: auto-exposure,
noise, motion blur, vignetting, flare), whose errors change from frame to frame as a real camera's do.
Cars, cyclists and walking pedestrians move, so the outlier mask (eq. 6) has real violations to find.

The worlds (classes of bss.data.classes; the gap between cs and k is palette, light and object mix, not
geometry style):
- cs: a four-lane city street along KITTI's urban drives (00, 05, 08 to train, 06, 07 to test; resampled to
  Cityscapes' 17 Hz) between continuous facades with window grids, tiled sidewalks, parked and moving cars,
  many pedestrians, cyclists on the sidewalk path, poles with signs, street trees, void bins; high sun, blue sky.
- k: a two-lane rural road along KITTI's drives (00-08 to train, 09 and 10 to test, 10 Hz), grass fields,
  many large trees, hedges and wooden fences, a few houses, a footpath on one side, rare pedestrians and
  cyclists, oncoming cars only; low warm sun, hazier sky. Both roads follow the real drive's turns, speed and
  stops (bss.data.synthetic.outdoor, bss.data.trajectories, docs/worlds.md).
- sn: furnished rooms (bedroom, living room, kitchen, bathroom, office) with ScanNet's 20 classes; pale
  walls, carpet or light wood; a hand-held camera (drift, 6-DoF shake) at 30 fps, ceiling is void.
- sun: the same kinds of rooms in a warmer style (tiles, dark wood), more clutter and SUN RGB-D's 37 classes
  (pillows, lamps, books, paper, mirrors, blinds, floor mats, people, ceiling ...); no otherfurniture.

Hand-written rather than a graphics library because none is installed and the worlds need exact
per-pixel depth, labels and poses; everything is vectorised per object over its screen-space bounding box.

Modules: noise (texture building blocks), scene (primitives, light, cameras), materials (albedo and
shading), raycast (the renderer), camera (each dataset's camera), outdoor (cs, k), items (furniture), indoor
(sn, sun). This module turns
a dataset item reference into rendered views (`render_item`); it lives here, not in a submodule, because
prepared shards record the loader by its module and name (bss.data.snippets), which must stay the same.
"""
from __future__ import annotations

import dataclasses
import functools
import zlib
from dataclasses import dataclass

import numpy as np

from bss.data.synthetic.indoor import IndoorRoom
from bss.data.synthetic.outdoor import OutdoorWorld, drive_track
from bss.data.synthetic import camera as cameras
from bss.data.synthetic.raycast import render, render_radiance
from bss.data.synthetic.scene import intrinsics

__all__ = ["WORLDS", "OUTDOOR", "WorldSpec", "render_item", "render", "intrinsics", "OutdoorWorld", "IndoorRoom"]

WORLDS = ("cs", "k", "sn", "sun")
OUTDOOR = ("cs", "k")
FPS_INDOOR = 30.0  # ScanNet's (outdoors, each world's style holds its rate: k 10 Hz as KITTI, cs 17 Hz as Cityscapes)
# The KITTI odometry drives (bss.data.trajectories) each outdoor split's items come from. No test place is a
# training place: k trains on 00-08 and is tested on 09 and 10 (Table IV on every frame of them, as the
# paper); cs (the urban drives) trains on 00, 05, 08 and is tested on 06 and 07.
DRIVES = {
    "k": {"snippets": ("00", "01", "02", "03", "04", "05", "06", "07", "08"), "test": ("09", "10"),
          "probe": ("09", "10"), "odom_09": ("09",), "odom_10": ("10",)},
    "cs": {"train": ("00", "05", "08"), "snippets": ("00", "05", "08"), "test": ("06", "07"),
           "probe": ("06", "07"), "odom_09": ("09",), "odom_10": ("10",)},
}
MIN_SPEED = 1.0  # m/s over a snippet: slower snippets are left out, as SfMLearner leaves out static frames
RENDER_KINDS = ("frames", "snippets", "labelled_snippets", "sequence")  # what render_item draws (its docstring)
_SNIPPETS = ("snippets", "labelled_snippets")  # 3 views
_LABELLED = ("frames", "labelled_snippets")  # with depth and labels
# WorldSpec fields its repr always names: the ones prepared shards' keys held before any later field existed
_KEYED_ALWAYS = ("world", "seed", "height", "width", "frame_skip")


@dataclass(frozen=True)
class WorldSpec:
    """Everything an item's rendering depends on besides its reference (picklable, stable repr)."""

    world: str
    seed: int
    height: int
    width: int
    frame_skip: int = 10  # indoor snippets: frames between snippet frames at 30 fps
    # outdoor snippets: video frames (k 10 Hz, cs 17 Hz) between snippet frames (kitti_raw's and cityscapes'
    # snippet_skip), so n times the metres and the seconds between them
    snippet_skip: int = 1
    # each world's camera between the radiance and the stored frames (bss.data.synthetic.camera); False: the
    # perfect camera, radiance rounded to 8 bits
    camera: bool = False

    def __repr__(self) -> str:
        # The repr is part of every prepared shard's key (bss.data.snippets.writers._describe). Fields added after
        # frame_skip appear only when set away from their default, so that folders prepared before they existed
        # keep their keys and bytes.
        fields = dataclasses.fields(self)
        first = [f for f in fields if f.name in _KEYED_ALWAYS]
        later = [f for f in fields if f.name not in _KEYED_ALWAYS and getattr(self, f.name) != f.default]
        return f"WorldSpec({', '.join(f'{f.name}={getattr(self, f.name)!r}' for f in first + later)})"



def _split_seed(seed: int, split: str) -> int:
    return (int(seed) * 1000003 + zlib.crc32(split.encode())) & 0x7FFFFFFF


@functools.lru_cache(maxsize=32)
def _outdoor(world: str, seed: int, drive: str) -> OutdoorWorld:
    return OutdoorWorld(world, seed, drive)


def sequence_world(world: str, seed: int, split: str) -> OutdoorWorld:
    """The world an odometry split (odom_09, odom_10) of world `world` with params seed `seed` renders."""
    (drive,) = DRIVES[world][split]
    return _outdoor(world, _split_seed(_split_seed(seed, split), drive), drive)


def drive_frames(world: str, split: str) -> int:
    """Frames of the drive an odometry split renders at the world's frame rate (its largest size)."""
    (drive,) = DRIVES[world][split]
    return len(drive_track(world, drive))


def _snippet_start(spec: WorldSpec, split: str, sseed: int, rng: np.random.Generator, frames: int):
    """(world, first frame) of a random `frames`-frame stretch, snippet_skip apart, of the split's drives,
    uniform over the stretches that move at MIN_SPEED or faster (any frame, for one frame)."""
    span = (frames - 1) * spec.snippet_skip
    worlds, starts = [], []
    for drive in DRIVES[spec.world][split]:
        world = _outdoor(spec.world, _split_seed(sseed, drive), drive)
        moved = world.distance[span:] - world.distance[:len(world.distance) - span]
        worlds.append(world)
        starts.append(np.nonzero(moved >= MIN_SPEED * span / world.style["fps"])[0] if span else
                      np.arange(len(world.distance)))
    pick = int(rng.integers(sum(len(s) for s in starts)))
    for world, ok in zip(worlds, starts):
        if pick < len(ok):
            return world, int(ok[pick])
        pick -= len(ok)
    raise AssertionError("unreachable: pick < the number of starts")


@functools.lru_cache(maxsize=64)
def _room(world: str, seed: int) -> IndoorRoom:
    return IndoorRoom(world, seed)


def render_item(spec: WorldSpec, ref: tuple):
    """Render item `ref` = (split, kind, index) of a world -> Sample.

    frames: one labeled view (depth, labels, pose); snippets: 3 consecutive views (poses only, like unlabeled
    video); labelled_snippets: 3 views like snippets' with depth and labels of each (the consistency diagnostic's
    probe split, bss.evaluate.consistency); sequence: frame `index` of one continuous drive (pose only).
    """
    from bss.data.snippets import Sample

    split, kind, index = ref
    if kind not in RENDER_KINDS:
        raise ValueError(f"item {ref!r}: unknown kind {kind!r}; expected one of {RENDER_KINDS}")
    sseed = _split_seed(spec.seed, split)
    rng = np.random.default_rng([sseed, int(index)])
    H, W = spec.height, spec.width
    if spec.world in OUTDOOR:
        if kind == "sequence":  # every frame of one real drive, in order
            world = sequence_world(spec.world, spec.seed, split)
            if index >= len(world.track):
                raise IndexError(f"item {ref!r}: drive {world.drive} has {len(world.track)} frames")
            frames, t0 = [int(index)], index / world.style["fps"]
        else:
            n = 3 if kind in _SNIPPETS else 1
            world, first = _snippet_start(spec, split, sseed, rng, n)
            frames, t0 = [first + k * spec.snippet_skip for k in range(n)], 0.0
        fps, between, sun = world.style["fps"], spec.snippet_skip, world.env.light.direction
        K = intrinsics(H, W, world.style["hfov"])
        along, span = world.distance[frames[0]], world.distance[frames[-1]] - world.distance[frames[0]]
        env = world.environment(along, span)
        views = []
        for f in frames:
            pose, t = world.camera(f), t0 + (f - frames[0]) / fps
            radiance, depth, labels = render_radiance(world.scene(along, t, span), env, K, pose, H, W)
            views.append((cameras.View(radiance, depth, pose, world.camera(max(f - 1, 0)), t), labels))
    else:
        per_room = 2  # views (or snippets) per furnished room
        room = _room(spec.world, _split_seed(sseed, f"room{index // per_room}"))
        fps, between, sun = FPS_INDOOR, spec.frame_skip, None
        K = intrinsics(H, W, room.style["hfov"])
        pose_at = room.trajectory(rng)
        n = 3 if kind in _SNIPPETS else 1
        views = []
        for k in range(n):
            t = k * spec.frame_skip / FPS_INDOOR
            pose = pose_at(t)
            radiance, depth, labels = render_radiance(room.prims, room.env, K, pose, H, W)
            views.append((cameras.View(radiance, depth, pose, pose_at(t - 1 / FPS_INDOOR), t), labels))
    images = _photograph(spec, [v for v, _ in views], K, fps, between, sun, sseed, ref)
    poses = np.stack([v.pose for v, _ in views]).astype(np.float32)
    if kind in _LABELLED:  # snippets are unlabelled video: the training snippets never carry depth or labels
        return Sample(images, K.astype(np.float32), poses, np.stack([v.depth for v, _ in views]),
                      np.stack([labels for _, labels in views]))
    return Sample(images, K.astype(np.float32), poses)


def _photograph(spec: WorldSpec, views: list, K, fps: float, between: int, sun, sseed: int, ref: tuple) -> np.ndarray:
    """The stored frames (n, H, W, 3) uint8 of an item's views: through the world's camera, or rounded radiance.
    An odometry drive's auto-exposure error is one slow function of the drive's time, the same in all its items."""
    if not spec.camera:
        return np.stack([cameras.quantise(v.radiance) for v in views])
    split, kind, index = ref
    camera = cameras.CAMERAS[spec.world]
    rng = cameras.camera_rng(sseed, index)
    hunt = cameras.hunting(camera, cameras.camera_rng(sseed)) if kind == "sequence" else None
    return cameras.expose(camera, views, K, fps, between, rng, hunt=hunt, sun=sun)
