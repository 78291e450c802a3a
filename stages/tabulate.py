"""Stage tabulate: the paper's Tables I-IV (CSV + Markdown), experiments.{csv,md} (every other experiment; none
when there are only the paper's) and reports/README.md from the metrics files alone.

  python -m stages.tabulate --metrics reports/metrics --info reports/eval --out reports/tables \
      --readme reports/README.md [--params params.yaml]

Reads only <metrics>/*.json and <info>/<exp>/info.json (no params, no models, no data). The README links the
figures each info.json lists and the training curves found in <readme dir>/figures/training/*.png.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bss.io import write_text_atomic
from bss.report import experiments, tables

TRAINING_FIGURES = Path("figures") / "training"  # relative to the README; written by the training stages


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--metrics", required=True, help="folder of <exp>.json metrics files")
    p.add_argument("--info", required=True, help="folder of <exp>/info.json files")
    p.add_argument("--out", required=True, help="folder for table1..4.{csv,md} and experiments.{csv,md}")
    p.add_argument("--readme", required=True, help="Markdown page with all tables and figures")
    p.add_argument("--params", default="params.yaml", help="accepted for uniformity; tabulate reads no params")
    return p.parse_args(argv)


def main(argv=None) -> list[Path]:
    args = parse_args(argv)
    if not Path(args.metrics).is_dir():
        raise ValueError(f"--metrics {args.metrics}: no such folder (expected reports/metrics/<exp>.json files)")
    reports = tables.load_reports(args.metrics, args.info)
    built = tables.build_tables(reports)
    others = experiments.experiments_table(reports)
    if others is None:
        experiments.remove_stale(args.out)
    else:
        built.append(others)
    written = tables.write_tables(built, args.out)
    readme = Path(args.readme)
    links = tables.figure_links(reports, readme, readme.parent / TRAINING_FIGURES)
    write_text_atomic(readme, tables.readme(built, links))
    return written + [readme]


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
