"""Stage bootstrap_<exp>: bootstrapped self-supervised training on unlabeled 3-frame snippets (§III-C/D).

  python -m stages.bootstrap --exp cs2k --data data/prepared/k --init models/supervise_cs \
      --teacher models/freeze_cs --out models/bootstrap_cs2k --live reports/live/bootstrap_cs2k [--params ...]

Writes <out>/depth.pt, <out>/seg.pt, <out>/pose.pt, <out>/config.json, the resume state <out>.state/ (until
the run completes) and the dvclive curves <live>/plots/metrics/{loss,photometric,ssim,semantic_consistency,
smoothness,outlier,depth_prior,semantic_prior}.tsv. Runs under `torchrun --nproc_per_node N` too.
Params read: seed, device, precision, models, bootstrap, experiments.<exp> and the weights it inherits.
"""
from __future__ import annotations

from pathlib import Path

from bss.train.bootstrap import run_bootstrap
from stages.training_cli import run_training_stage

ARGS = (("--exp", str, "experiment name (params experiments.<exp>)"),
        ("--data", Path, "prepared data with the unlabeled snippets"),
        ("--init", Path, "supervise stage output (student init)"),
        ("--teacher", Path, "freeze stage output (teacher)"))


def train(args, params) -> None:
    run_bootstrap(exp=args.exp, data_dir=args.data, init_dir=args.init, teacher_dir=args.teacher,
                  out_dir=args.out, live_dir=args.live, schedule=params.resolved_bootstrap(args.exp), models=params.models,
                  weights=params.resolved_weights(args.exp), seed=params.seed,
                  device=params.device, precision=params.precision)


def main(argv: list[str] | None = None) -> None:
    run_training_stage(__doc__, ARGS, train, argv)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
