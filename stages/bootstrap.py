"""Stage bootstrap_<exp>: bootstrapped self-supervised training on unlabeled 3-frame snippets (§III-C/D).

  python -m stages.bootstrap --exp cs2k --data data/prepared/k --init models/supervise_cs \
      --teacher models/freeze_cs --out models/bootstrap_cs2k --live reports/live/bootstrap_cs2k [--params ...]

Writes <out>/depth.pt, <out>/seg.pt, <out>/pose.pt, <out>/config.json, the resume state <out>.state/ (until the run completes) and the dvclive
curves <live>/plots/metrics/{loss,photometric,ssim,semantic_consistency,smoothness,outlier,depth_prior,
semantic_prior}.tsv. Runs under `torchrun --nproc_per_node N` too.
Params read: seed, device, models, bootstrap, experiments.<exp> and the weights it inherits.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bss.config import load_params
from bss.data.classes import CLASSES
from bss.train.bootstrap import run_bootstrap
from stages.training_cli import add_training_args, write_curves


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exp", required=True, help="experiment name (sn2sn, sun2sn, cs2cs, cs2k)")
    parser.add_argument("--data", required=True, type=Path, help="prepared data with the unlabeled snippets")
    parser.add_argument("--init", required=True, type=Path, help="supervise stage output (student init)")
    parser.add_argument("--teacher", required=True, type=Path, help="freeze stage output (teacher)")
    add_training_args(parser)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    weights = params.resolved_weights(args.exp)
    # The student keeps the supervised dataset's classes (sun2sn: all 37 SUN RGB-D classes).
    num_classes = len(CLASSES[params.experiment(args.exp).supervised])
    run_bootstrap(exp=args.exp, data_dir=args.data, init_dir=args.init, teacher_dir=args.teacher,
                  out_dir=args.out, live_dir=args.live, schedule=params.bootstrap, models=params.models,
                  weights=weights, num_classes=num_classes, seed=params.seed, device=params.device)
    write_curves(args)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
