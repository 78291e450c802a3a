"""The measurement behind `source: video`'s motion defaults (bss.data.video.motion): the motion between snippet
frames of the rendered outdoor worlds at their params.yaml sizes, and of a still camera.

    .venv/bin/python -m bench.video_motion     (about a minute; not part of make bench)
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np

from bss.data import synthetic
from bss.data.synthetic import camera as cameras
from bss.data.synthetic.raycast import render_radiance
from bss.data.video.motion import gray, pair_motion

# (world, height, width, snippet_skip): params.yaml's cs and k
WORLDS = (("k", 64, 192, 1), ("cs", 64, 128, 2))


def snippet_motions(world: str, height: int, width: int, skip: int, count: int) -> np.ndarray:
    """(count,) motion (px) of rendered training snippets: the smaller of their two pairs, as prepare measures."""
    spec = synthetic.WorldSpec(world, 12, height, width, snippet_skip=skip, camera=True)
    out = []
    for i in range(count):
        frames = [gray(f) for f in synthetic.render_item(spec, ("snippets", "snippets", i)).images]
        out.append(min(pair_motion(frames[0], frames[1]), pair_motion(frames[1], frames[2])))
    return np.array(out)


def still_motions(world: str, height: int, width: int, count: int) -> np.ndarray:
    """(count,) motion (px) of a camera standing at frames of drive 09: one view three times through the camera."""
    drive = synthetic.sequence_world(world, 12, "odom_09")
    K = synthetic.intrinsics(height, width, drive.style["hfov"])
    out = []
    for i in range(count):
        f = 37 * i
        pose, along = drive.camera(f), drive.distance[f]
        radiance, depth, _ = render_radiance(drive.scene(along, 0.0), drive.environment(along), K, pose, height, width)
        view = cameras.View(radiance, depth, pose, pose, 0.0)
        views = [dataclasses.replace(view, time_s=k / drive.style["fps"]) for k in range(3)]
        images = cameras.expose(cameras.CAMERAS[world], views, K, drive.style["fps"], 1, cameras.camera_rng(12, i),
                                sun=drive.env.light.direction)
        frames = [gray(x) for x in images]
        out.append(min(pair_motion(frames[0], frames[1]), pair_motion(frames[1], frames[2])))
    return np.array(out)


def run(count: int = 48) -> dict:
    out = {}
    for world, height, width, skip in WORLDS:
        moving = snippet_motions(world, height, width, skip, count)
        still = still_motions(world, height, width, count // 4)
        out[world] = {"size": [height, width], "snippet_skip": skip, "median_px": float(np.nanmedian(moving)),
                      "median_share_of_width": float(np.nanmedian(moving) / width),
                      "p01_px": float(np.nanpercentile(moving, 1)), "min_px": float(np.nanmin(moving)),
                      "untracked": int(np.isnan(moving).sum()), "still_max_px": float(np.nanmax(still)),
                      "still_median_px": float(np.nanmedian(still))}
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
