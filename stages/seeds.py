"""`make seeds`: rerun the pipeline for other seeds as DVC experiments, then tabulate the spread over seeds.

  python -m stages.seeds --seeds 1 2 [--csv reports/seeds.csv] [--md reports/seeds.md]

Seed 0 (params.yaml's `seed`) is the committed run at HEAD. Each other seed N becomes the DVC experiment
`seedN`, `dvc exp run --temp -n seedN -S seed=N`, one at a time (they share the cores). Only the global `seed`
changes, so the prepare stages (their worlds keep `datasets.<ds>.seed`) come from the run cache and every
training stage reruns. A seed that already has a run of HEAD's code and params is kept (bss.seeds says which
runs count: experiments of the last `--commits` commits, HEAD included), so an interrupted call resumes,
`--seeds 1 2 3` after `--seeds 1 2` runs seed 3 alone, and committing the tables loses no seed;
`dvc exp remove seedN` reruns one. `--seeds` with no numbers only rewrites the tables.

Sequential `--temp` runs rather than `dvc exp run --queue` + `dvc queue start`: they stop at the first failing
seed with its log on the terminal, where the queue's background workers need polling and log fetching.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from bss import seeds
from bss.io import write_text_atomic


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", nargs="*", type=int, default=[], help="seeds to run besides params.yaml's")
    p.add_argument("--csv", default="reports/seeds.csv", help="one row per experiment and seed")
    p.add_argument("--md", default="reports/seeds.md", help="mean ± sd per number, a verdict per claimed gain")
    p.add_argument("--commits", type=int, default=10,
                   help="look for seed experiments in HEAD and the commits before it, this many in all")
    return p.parse_args(argv)


def dvc(*args: str, capture: bool = False) -> subprocess.CompletedProcess:
    """Run DVC from this interpreter's environment (the venv's DVC whatever PATH says)."""
    return subprocess.run([sys.executable, "-m", "dvc", *args], text=True,
                          stdout=subprocess.PIPE if capture else None)


def exp_show(commits: int) -> list:
    """`dvc exp show --json` of the finished experiments of HEAD and the commits before it (queued and
    failed ones left out)."""
    done = dvc("exp", "show", "--json", "-n", str(commits), "--hide-queued", "--hide-failed", "--hide-workspace",
               capture=True)
    if done.returncode != 0:
        raise ChildProcessError(f"dvc exp show --json failed (exit {done.returncode}); its message is above")
    return json.loads(done.stdout)


def check_committed(outputs: list[str]) -> None:
    """Refuse to run seeds unless HEAD holds the code, params and results of seed 0: an experiment runs the
    working tree's tracked files, so an uncommitted change would differ between seed 0 and the others."""
    git = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], text=True,
                         stdout=subprocess.PIPE)
    if git.returncode != 0:
        raise ValueError("`git status` failed (its message is above); run it in the project's checkout")
    status = git.stdout.splitlines()
    # This script's own tables may be committed and rewritten; no stage reads them.
    changed = [line[3:] for line in status if line[3:] not in outputs]
    if changed:
        raise ValueError(f"uncommitted changes to {', '.join(changed[:5])}"
                         f"{' ...' if len(changed) > 5 else ''}; the other seeds would run them while seed 0 is "
                         "HEAD's committed run: commit first")
    if dvc("status", "--quiet").returncode != 0:
        raise ValueError("`dvc status` says the pipeline is not up to date with HEAD, so HEAD's "
                         "reports/metrics are not seed 0's results of this code: run `make repro`, commit "
                         "dvc.lock and reports/, then rerun")


def main(argv=None) -> list[Path]:
    args = parse_args(argv)
    if len(set(args.seeds)) != len(args.seeds):
        raise ValueError(f"--seeds {' '.join(map(str, args.seeds))}: each seed once")
    if args.seeds:
        check_committed([args.csv, args.md])
    have = seeds.records_from_exp_show(exp_show(args.commits))
    if not have:
        raise ValueError("dvc exp show: HEAD has no reports/metrics/<exp>.json; run `make repro` and commit")
    done = {r["seed"] for r in have}
    for seed in args.seeds:
        if seed in done:
            print(f"seeds: seed {seed} has a run of this code and params already: kept")
            continue
        if dvc("exp", "run", "--temp", "-n", f"seed{seed}", "-S", f"seed={seed}").returncode != 0:
            raise ChildProcessError(f"dvc exp run for seed {seed} failed; its log is above (the seeds done "
                                    "before it are kept: rerunning the same command resumes)")
    records = seeds.records_from_exp_show(exp_show(args.commits))
    written = [write_text_atomic(args.csv, seeds.seeds_csv(records)),
               write_text_atomic(args.md, seeds.seeds_markdown(records))]
    print(f"seeds: {', '.join(map(str, sorted({r['seed'] for r in records})))} -> {args.csv}, {args.md}")
    return written


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
