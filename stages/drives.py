"""Stage drives: the stand-in road worlds against KITTI's real test drives (bss.evaluate.drives) ->
reports/drives.md, reports/metrics/drives.json and reports/figures/drives.png.

    python -m stages.drives --dataset k --md reports/drives.md --metrics reports/metrics/drives.json \
        --figure reports/figures/drives.png
"""
from __future__ import annotations

import argparse

from bss.config import load_params
from bss.evaluate.drives import stand_in_report
from bss.io import write_json, write_text_atomic
from bss.report.drives import markdown
from bss.report.figures import image_rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="k", help="the synthetic road world's datasets.<name> (k or cs)")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--md", required=True)
    ap.add_argument("--metrics", required=True)
    ap.add_argument("--figure", required=True)
    args = ap.parse_args(argv)
    report, rows = stand_in_report(load_params(args.params), args.dataset)
    image_rows(rows, args.figure, f"datasets.{args.dataset} along KITTI's test drives")
    write_json(args.metrics, report)
    write_text_atomic(args.md, markdown(report))
    print(f"drives: {args.md}, {args.metrics}, {args.figure}")
    return 0


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
