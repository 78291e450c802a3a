"""Stage cameras: each synthetic world through a perfect camera and through its own (bss.evaluate.cameras) ->
reports/cameras.md, reports/cameras.json and reports/figures/cameras.png.

    python -m stages.cameras --md reports/cameras.md --metrics reports/cameras.json --figure reports/figures/cameras.png
"""
from __future__ import annotations

from bss.evaluate.cameras import camera_report
from bss.report.cameras import markdown
from stages.report_cli import run_report_stage


def build(params, args):
    return (*camera_report(params), "perfect camera | the world's camera (middle frames of probe snippets)")


def main(argv=None) -> int:
    return run_report_stage("cameras", __doc__, build, markdown, argv=argv)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
