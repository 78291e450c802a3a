"""reports/cameras.md: each synthetic world's photometric check through a perfect camera and through its own
(bss.evaluate.cameras)."""
from __future__ import annotations

from bss.report.markdown import page, table

HEADER = ("dataset", "camera", "used by the default", "perfect camera: true warp", "no warp", "1 - SSIM true warp",
          "1 - SSIM no warp", "world's camera: true warp", "no warp", "1 - SSIM true warp", "1 - SSIM no warp")


def _check(c: dict) -> list[str]:
    """One camera's four cells: the mean absolute error with and without the warp, and 1 - SSIM of each."""
    return [f"{c['warped']:.2f}", f"{c['unwarped']:.2f}", f"{c['ssim_warped']:.3f}", f"{c['ssim_unwarped']:.3f}"]


def markdown(report: dict) -> str:
    lines = ["# The stand-in cameras: brightness constancy and SSIM with and without them", "",
             f"{report['snippets']} probe-kind snippets per world, rendered twice: through a perfect camera (the "
             "radiance rounded to 8 bits) and through the world's camera (bss.data.synthetic.camera; its effects "
             "and sources: docs/worlds.md). In each snippet the first and the last frame are warped into the "
             "middle one with the true depth and poses (eq. 1) and scored on the pixels both views see: the mean "
             "absolute error in grey levels (eq. 2's term) and 1 - SSIM (eq. 3's, 3x3 windows), for the true warp "
             "and for no warp. Moving objects count against both cameras alike.", ""]
    lines += table(HEADER, ([ds, r["camera"], "yes" if r["used"] else "no", *_check(r["clean"]),
                             *_check(r["through_camera"])] for ds, r in report.items() if ds != "snippets"))
    return page(lines, "Middle frames of two snippets per world, perfect camera beside the world's", "cameras.png")
