"""Stage freeze_<ds>: the supervised checkpoint becomes the frozen teacher of the bootstrapped stage.

  python -m stages.freeze --dataset cs --checkpoint models/supervise_cs --out models/freeze_cs [--params ...]

Writes <out>/teacher_depth.pt, <out>/teacher_seg.pt (weights only) and <out>/teacher.json (sha256 of each
source checkpoint; eval mode, dropout off, predictions computed on the fly: see bss.train.bootstrap).
Params read: none (the architecture comes from the checkpoint; --params is accepted like every stage's).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bss import not_run
from bss.train.bootstrap import freeze_checkpoint


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="dataset the checkpoint was trained on (cs, sn, sun)")
    parser.add_argument("--checkpoint", required=True, type=Path, help="supervise stage output folder")
    parser.add_argument("--out", required=True, type=Path, help="output folder for the teacher")
    parser.add_argument("--params", default="params.yaml", type=Path, help="unused (uniform stage interface)")
    args = parser.parse_args(argv)
    reason = not_run.reason(args.checkpoint)
    if reason is not None:
        not_run.write_placeholders(reason, folders=[args.out])
        print(f"freeze_{args.dataset}: not run ({reason})")
        return
    not_run.clear(args.out)
    freeze_checkpoint(args.checkpoint, args.out, args.dataset)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
