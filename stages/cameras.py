"""Stage cameras: each synthetic world through a perfect camera and through its own (bss.evaluate.cameras) ->
reports/cameras.md, reports/cameras.json and reports/figures/cameras.png.

    python -m stages.cameras --md reports/cameras.md --metrics reports/cameras.json --figure reports/figures/cameras.png
"""
from __future__ import annotations

import argparse

from bss.config import load_params
from bss.evaluate.cameras import camera_report
from bss.io import write_json, write_text_atomic
from bss.report.cameras import markdown
from bss.report.figures import image_rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--md", required=True)
    ap.add_argument("--metrics", required=True)
    ap.add_argument("--figure", required=True)
    args = ap.parse_args(argv)
    report, rows = camera_report(load_params(args.params))
    image_rows(rows, args.figure, "perfect camera | the world's camera (middle frames of probe snippets)")
    write_json(args.metrics, report)
    write_text_atomic(args.md, markdown(report))
    print(f"cameras: {args.md}, {args.metrics}, {args.figure}")
    return 0


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
