"""The run skeleton shared by the stages that check the synthetic worlds (cameras, drives): parse the stage's own
arguments and --params, --md, --metrics, --figure; build the report from params; write its figure, its JSON and
its Markdown page."""
from __future__ import annotations

import argparse
from typing import Callable, Sequence

from bss.config import Params, load_params
from bss.io import write_json, write_text_atomic
from bss.report.figures import image_rows

# build(params, args) -> (report, figure rows, figure title): the report is the JSON, the rows bss.report.figures'.
Build = Callable[[Params, argparse.Namespace], tuple[dict, list, str]]


def run_report_stage(name: str, doc: str, build: Build, markdown: Callable[[dict], str],
                     stage_args: Sequence[tuple[str, dict]] = (), argv: list[str] | None = None) -> int:
    """Parse `stage_args` ((flag, argparse keywords) each) and the common arguments, build, write; returns 0."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    for flag, options in stage_args:
        parser.add_argument(flag, **options)
    parser.add_argument("--params", default="params.yaml")
    for flag in ("--md", "--metrics", "--figure"):
        parser.add_argument(flag, required=True)
    args = parser.parse_args(argv)
    report, rows, title = build(load_params(args.params), args)
    image_rows(rows, args.figure, title)
    write_json(args.metrics, report)
    write_text_atomic(args.md, markdown(report))
    print(f"{name}: {args.md}, {args.metrics}, {args.figure}")
    return 0
