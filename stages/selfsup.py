"""Stage selfsup_<ds>: the Table III ablation, depth and ego-motion trained from scratch on unlabeled
3-frame snippets with L_pho, L_SSIM, L_sm and L_om only.

  python -m stages.selfsup --exp cs2k --data data/prepared/k --out models/selfsup_k --live reports/live/selfsup_k

The experiment named by --exp supplies the weights of the bootstrapped run this ablation is compared with;
`selfsup` is its schedule (both networks start from scratch, so it has its own learning rates). Writes <out>/depth.pt, <out>/pose.pt, <out>/config.json, the resume state
<out>.state/ (until the run completes) and <live>/plots/metrics/{loss,photometric,ssim,smoothness,outlier}.tsv.
Params read: seed, device, precision, models.dispnet, models.posenet, selfsup, and the experiment's
photometric, ssim, smoothness and outlier weights.
"""
from __future__ import annotations

from pathlib import Path

from bss.train.bootstrap import SELFSUP_TERMS, run_selfsup
from stages.training_cli import run_training_stage

ARGS = (("--exp", str, "experiment whose weights and data the ablation mirrors"),
        ("--data", Path, "prepared data with the unlabeled snippets"))


def train(args, params) -> None:
    run_selfsup(exp=args.exp, data_dir=args.data, out_dir=args.out, live_dir=args.live,
                schedule=params.resolved_selfsup(args.exp), dispnet=params.models.dispnet, posenet=params.models.posenet,
                weights=params.resolved_weights(args.exp, only=SELFSUP_TERMS), seed=params.seed,
                device=params.device, precision=params.precision)


def main(argv: list[str] | None = None) -> None:
    run_training_stage(__doc__, ARGS, train, argv)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
