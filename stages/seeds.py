"""`make seeds`: rerun the pipeline for other seeds as DVC experiments, then tabulate the spread over seeds.

  python -m stages.seeds --seeds 1 2 [--csv reports/seeds.csv] [--md reports/seeds.md]

Seed 0 (params.yaml's `seed`) is the committed run at HEAD. Each other seed N becomes the DVC experiment
`seedN`, `dvc exp run --temp -n seedN -S seed=N`, one at a time (they share the cores). Only the global `seed`
changes, so the prepare stages (their worlds keep `datasets.<ds>.seed`) do not rerun, and a training stage
reruns unless DVC's run cache holds a run of it with the same command, deps and params (that seed's run of an
earlier commit the change left alone). A seed that already has a run of HEAD's code and params is kept
(bss.seeds says which runs count: experiments of the last `--commits` commits, HEAD included), so an
interrupted call resumes, `--seeds 1 2 3` after `--seeds 1 2` runs seed 3 alone, and committing the tables
loses no seed; `dvc exp remove seedN` reruns one. `--seeds` with no numbers only rewrites the tables.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bss import seeds
from bss.io import write_text_atomic


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", nargs="*", type=int, default=[], help="seeds to run besides params.yaml's")
    p.add_argument("--csv", default="reports/seeds.csv", help="one row per experiment and seed")
    p.add_argument("--md", default="reports/seeds.md", help="mean ± sd per number, a verdict per claimed gain")
    p.add_argument("--commits", type=int, default=200,
                   help="look for seed experiments in HEAD and the commits before it, this many in all")
    return p.parse_args(argv)


def main(argv=None) -> list[Path]:
    args = parse_args(argv)
    if len(set(args.seeds)) != len(args.seeds):
        raise ValueError(f"--seeds {' '.join(map(str, args.seeds))}: each seed once")
    records = seeds.run_seeds(args.seeds, commits=args.commits, outputs=[args.csv, args.md])
    written = [write_text_atomic(args.csv, seeds.seeds_csv(records)),
               write_text_atomic(args.md, seeds.seeds_markdown(records))]
    print(f"seeds: {', '.join(map(str, sorted({r['seed'] for r in records})))} -> {args.csv}, {args.md}")
    return written


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
