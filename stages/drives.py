"""Stage drives: the stand-in road worlds against KITTI's real test drives (bss.evaluate.drives) ->
reports/drives.md, reports/metrics/drives.json and reports/figures/drives.png.

    python -m stages.drives --dataset k --md reports/drives.md --metrics reports/metrics/drives.json \
        --figure reports/figures/drives.png
"""
from __future__ import annotations

from bss.evaluate.drives import stand_in_report
from bss.report.drives import markdown
from stages.report_cli import run_report_stage

ARGS = (("--dataset", {"default": "k", "help": "the synthetic road world's datasets.<name> (k or cs)"}),)


def build(params, args):
    return (*stand_in_report(params, args.dataset), f"datasets.{args.dataset} along KITTI's test drives")


def main(argv=None) -> int:
    return run_report_stage("drives", __doc__, build, markdown, ARGS, argv)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
