"""Stage supervise_<ds>: supervised training of the depth and segmentation networks (paper §III-B).

  python -m stages.supervise --dataset cs --data data/prepared/cs --out models/supervise_cs \
      --live reports/live/supervise_cs [--params params.yaml]

Writes <out>/depth.pt, <out>/seg.pt, <out>/config.json, the resume state <out>.state/ (until the run completes) (resume state) and the dvclive
curves <live>/plots/metrics/{loss,depth,segmentation}.tsv. Runs under `torchrun --nproc_per_node N` too.
Params read: seed, device, models.dispnet, models.adapnet, supervise.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bss.config import load_params
from bss.train import supervised
from stages.training_cli import add_training_args, write_curves


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="dataset name (cs, sn, sun)")
    parser.add_argument("--data", required=True, type=Path, help="prepared data folder of that dataset")
    add_training_args(parser)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    supervised.run(dataset=args.dataset, data_dir=args.data, out_dir=args.out, live_dir=args.live,
                   schedule=params.supervise, dispnet=params.models.dispnet, adapnet=params.models.adapnet,
                   seed=params.seed, device=params.device)
    write_curves(args)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
