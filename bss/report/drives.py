"""reports/drives.md: the stand-in road world against KITTI's real test drives, as Markdown."""
from __future__ import annotations

from bss.evaluate.drives import CHECK_FRAMES, TEST_DRIVES
from bss.report.markdown import page, table

PREDICTORS = (("zero", "zero motion"), ("cv", "straight ahead (constant velocity)"))


def _motion(d: str, m: dict) -> list[str]:
    return [d, f"{m['frames']}", f"{m['metres_mean']:.2f} ({m['metres_p05']:.2f}-{m['metres_p95']:.2f})",
            f"{m['turn_deg_mean']:.2f} / {m['turn_deg_p95']:.2f} / {m['turn_deg_max']:.2f}"]


def _ate(d: str, label: str, real: dict, ours: dict) -> list[str]:
    return [d, label, f"{real['mean']:.4f} ± {real['std']:.4f}", f"{ours['mean']:.4f} ± {ours['std']:.4f}"]


def _warp(d: str, kind: str, w: dict) -> list[str]:
    c = w["camera"]
    return [d, kind, f"{w['turn_deg']:.2f}", f"{w['warped']:.2f}", f"{w['unwarped']:.2f}",
            f"{w['warped'] / w['unwarped']:.2f}", f"{w['ssim_warped']:.3f}", f"{c['warped']:.2f}",
            f"{c['unwarped']:.2f}", f"{c['ssim_warped']:.3f}"]


def markdown(r: dict) -> str:
    """reports/drives.md from bss.evaluate.drives.stand_in_report's report."""
    if not r["stand_in"]:
        return (f"# No stand-in road world to check\n\n`datasets.{r['dataset']}` reads real data (source "
                f"`{r['source']}`), so the comparison of a stand-in world with KITTI's real drives (bss/evaluate/drives.py) "
                "does not apply.\n")
    lines = [f"# The stand-in road world `{r['dataset']}` on KITTI's real test drives", "",
             "Written by `dvc repro drives` (bss/evaluate/drives.py, bss/report/drives.py). The road world follows the",
             "real drive (bss/data/trajectories.py): planar position and heading exact, the pitch against the",
             "road under the car (the camera's pitch plus the road's slope: the flat ground has no hills), the roll",
             "as the body's fast motion (minus its 1-s trend), a fixed camera height.", "",
             "## Motion per frame (10 Hz)", ""]
    lines += table(("drive", "frames", "metres: mean (5th-95th pct)", "heading change, deg: mean / 95th pct / max"),
                   (_motion(d, r[d]["motion"]) for d in TEST_DRIVES))
    lines += ["", f"## Table IV's trivial rows: real poses against the stand-in's cameras ({r['ate_snippet']}-frame "
              "snippets, ATE mean ± std)", ""]
    lines += table(("drive", "predictor", "real poses (6-DoF)", "stand-in cameras"),
                   (_ate(d, label, r[d]["ate_real"][name], r[d]["ate_stand_in"][name])
                    for d in TEST_DRIVES for name, label in PREDICTORS))
    lines += ["", "They differ only by what the flat world leaves out of the real pose: the height and the hills' slope,",
              "and the slow part of the roll.", "",
              f"## Geometry check at {r['height']}x{r['width']}: the next frame warped with the true depth and pose",
              "", f"Over the pixels both views see, {CHECK_FRAMES} frames each (moving at >= 1 m/s): the mean absolute "
              "error in grey levels (eq. 2's term) and 1 - SSIM (eq. 3's), through a perfect camera and through "
              "the world's camera (bss.data.synthetic.camera; every world: `cameras.md`).", ""]
    lines += table(("drive", "stretch", "heading change, deg / frame", "true warp", "no warp", "ratio",
                    "1 - SSIM, true warp", "with the camera: true warp", "no warp", "1 - SSIM, true warp"),
                   (_warp(d, kind, w) for d in TEST_DRIVES for kind, w in r[d]["warp"].items()))
    return page(lines, "Frames (through the camera) at the sharpest turn and the slowest stretch of each drive",
                "drives.png")
