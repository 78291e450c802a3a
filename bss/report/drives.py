"""reports/drives.md: the stand-in road world against KITTI's real test drives, as Markdown."""
from __future__ import annotations

from bss.evaluate.drives import CHECK_FRAMES, TEST_DRIVES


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
             "## Motion per frame (10 Hz)", "",
             "| drive | frames | metres: mean (5th-95th pct) | heading change, deg: mean / 95th pct / max |",
             "|---|---|---|---|"]
    for d in TEST_DRIVES:
        m = r[d]["motion"]
        lines.append(f"| {d} | {m['frames']} | {m['metres_mean']:.2f} ({m['metres_p05']:.2f}-{m['metres_p95']:.2f}) "
                     f"| {m['turn_deg_mean']:.2f} / {m['turn_deg_p95']:.2f} / {m['turn_deg_max']:.2f} |")
    lines += ["", f"## Table IV's trivial rows: real poses against the stand-in's cameras ({r['ate_snippet']}-frame "
              "snippets, ATE mean ± std)", "",
              "| drive | predictor | real poses (6-DoF) | stand-in cameras |", "|---|---|---|---|"]
    for d in TEST_DRIVES:
        for name, label in (("zero", "zero motion"), ("cv", "straight ahead (constant velocity)")):
            real, ours = r[d]["ate_real"][name], r[d]["ate_stand_in"][name]
            lines.append(f"| {d} | {label} | {real['mean']:.4f} ± {real['std']:.4f} | "
                         f"{ours['mean']:.4f} ± {ours['std']:.4f} |")
    lines += ["", "They differ only by what the flat world leaves out of the real pose: the height and the hills' slope,",
              "and the slow part of the roll.", "",
              f"## Geometry check at {r['height']}x{r['width']}: the next frame warped with the true depth and pose",
              "", f"Over the pixels both views see, {CHECK_FRAMES} frames each (moving at >= 1 m/s): the mean absolute "
              "error in grey levels (eq. 2's term) and 1 - SSIM (eq. 3's), through a perfect camera and through "
              "the world's camera (bss.data.synthetic.camera; every world: `cameras.md`).", "",
              "| drive | stretch | heading change, deg / frame | true warp | no warp | ratio | 1 - SSIM, true warp "
              "| with the camera: true warp | no warp | 1 - SSIM, true warp |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for d in TEST_DRIVES:
        for kind, w in r[d]["warp"].items():
            c = w["camera"]
            lines.append(f"| {d} | {kind} | {w['turn_deg']:.2f} | {w['warped']:.2f} | {w['unwarped']:.2f} | "
                         f"{w['warped'] / w['unwarped']:.2f} | {w['ssim_warped']:.3f} | {c['warped']:.2f} | "
                         f"{c['unwarped']:.2f} | {c['ssim_warped']:.3f} |")
    lines += ["", "Frames (through the camera) at the sharpest turn and the slowest stretch of each drive: "
              "`figures/drives.png`.", ""]
    return "\n".join(lines)
