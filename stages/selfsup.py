"""Stage selfsup_<ds>: the Table III ablation, depth and ego-motion trained from scratch on unlabeled
3-frame snippets with L_pho, L_SSIM, L_sm and L_om only.

  python -m stages.selfsup --exp cs2k --data data/prepared/k --out models/selfsup_k --live reports/live/selfsup_k

The experiment named by --exp supplies the weights (and `bootstrap` the schedule) of the bootstrapped run
this ablation is compared with. Writes <out>/depth.pt, <out>/pose.pt, <out>/config.json,
the resume state <out>.state/ (until the run completes) and <live>/plots/metrics/{loss,photometric,ssim,smoothness,outlier}.tsv.
Params read: seed, device, models.dispnet, models.posenet, bootstrap, and the experiment's photometric,
ssim, smoothness and outlier weights.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bss.config import load_params
from bss.train.bootstrap import SELFSUP_TERMS, run_selfsup
from stages.training_cli import add_training_args, write_curves


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exp", required=True, help="experiment whose weights and data the ablation mirrors")
    parser.add_argument("--data", required=True, type=Path, help="prepared data with the unlabeled snippets")
    add_training_args(parser)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    run_selfsup(exp=args.exp, data_dir=args.data, out_dir=args.out, live_dir=args.live,
                schedule=params.bootstrap, dispnet=params.models.dispnet, posenet=params.models.posenet,
                weights=params.resolved_weights(args.exp, only=SELFSUP_TERMS), seed=params.seed,
                device=params.device)
    write_curves(args)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
