"""Each synthetic world through a perfect camera and through its own (reports/cameras.md, stage `cameras`).

The same probe-kind snippets (3 frames with depth, labels and poses) rendered both ways; in each, the first and
the last frame warped into the middle one with the true depth and poses (eq. 1): how far brightness constancy
(eq. 2) and SSIM (eq. 3) still hold, on the pixels both views see. Moving objects count against both alike.
`camera_report` gathers the numbers and the contact sheet's rows for the stage; bss.report.cameras writes them.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from bss.config import Params
from bss.data import synthetic
from bss.data.sources import synthetic_source
from bss.data.synthetic import camera as cameras
from bss.evaluate.drives import WarpError, mean_errors, true_warp_error

SNIPPETS = 8  # probe-kind snippets per world
SHEET_SNIPPETS = 2  # of them on the contact sheet (middle frames, clean beside camera)


def _snippets(params: Params, ds: str, camera: bool, count: int) -> list:
    """`count` probe-kind snippets of the synthetic dataset `ds` (its world, size and seed)."""
    cfg = params.datasets[ds]
    cfg = dataclasses.replace(cfg, splits={"probe": count}, options={**(cfg.options or {}), "camera": camera})
    _, splits = synthetic_source(ds, cfg)
    probe = splits["probe"]
    return [probe.load(item) for item in probe.items]


def snippet_errors(sample) -> list[WarpError]:
    """The first and the last frame of a 3-frame snippet warped into the middle one."""
    K = np.asarray(sample.intrinsics, np.float64)
    poses = np.asarray(sample.poses, np.float64)
    return [true_warp_error(sample.images[s], sample.depth[s], sample.images[1], sample.depth[1], K, poses[s],
                            poses[1]) for s in (0, 2)]


def camera_report(params: Params, count: int = SNIPPETS) -> tuple[dict, list]:
    """{dataset: {camera model, clean: errors, camera: errors}} for every synthetic dataset of `params`, and the
    contact sheet's rows (caption, [clean middle frame, camera middle frame, ...])."""
    report, rows = {"snippets": count}, []
    for ds, cfg in params.datasets.items():
        if cfg.source != "synthetic":
            continue
        world = (cfg.options or {}).get("world", ds)
        clean, shot = _snippets(params, ds, False, count), _snippets(params, ds, True, count)
        report[ds] = {"world": world, "camera": cameras.CAMERAS[world].model,
                      "used": bool((cfg.options or {}).get("camera", synthetic.WorldSpec.camera)),
                      "clean": mean_errors([e for s in clean for e in snippet_errors(s)]),
                      "through_camera": mean_errors([e for s in shot for e in snippet_errors(s)])}
        frames = [image for a, b in zip(clean[:SHEET_SNIPPETS], shot[:SHEET_SNIPPETS])
                  for image in (a.images[1], b.images[1])]
        rows.append((f"datasets.{ds}\nperfect | {world}'s camera", frames))
    if not rows:  # only real (or absent) datasets, as in the paper profile: no stand-in camera to check
        rows.append(("no synthetic dataset:\nno stand-in camera", [np.zeros((64, 128, 3), np.uint8)]))
    return report, rows
