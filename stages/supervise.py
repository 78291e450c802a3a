"""Stage supervise_<ds>: supervised training of the depth and segmentation networks (paper §III-B).

  python -m stages.supervise --dataset cs --data data/prepared/cs --imported models/imported/cs \
      --out models/supervise_cs --live reports/live/supervise_cs \
      [--curves reports/figures/training/supervise_cs.png] [--params params.yaml]

Writes <out>/depth.pt, <out>/seg.pt, <out>/config.json, the resume state <out>.state/ (until the run
completes) and the dvclive curves <live>/plots/metrics/{loss,depth,segmentation}.tsv. Runs under
`torchrun --nproc_per_node N` too. With `supervise.segmentation.<ds>` a checkpoint (inside --imported, the
folder dvc.yaml tracks, so that a new checkpoint reruns the stage), it trains depth alone and writes that
AdapNet++ as seg.pt.
Params read: seed, device, precision, models.dispnet, models.adapnet, supervise.
"""
from __future__ import annotations

from pathlib import Path

from bss.config import TRAIN_SEGMENTATION, ConfigError
from bss.data.classes import family
from bss.data.snippets import read_manifest
from bss.train import supervised
from stages.training_cli import run_training_stage

ARGS = (("--dataset", str, "dataset name (a datasets.<name> of the params: cs, sn, sun, ...)"),
        ("--data", Path, "prepared data folder of that dataset"),
        ("--imported", Path, "folder of a given segmentation checkpoint (dvc.yaml tracks it; may hold none)"))


def given_checkpoint(value: str, dataset: str, folder: Path, origin: str, classes: str) -> str:
    """`train`, or the checkpoint `value` after checking it lies inside `folder` (ConfigError otherwise); `classes`:
    the paper dataset whose classes the data has (the import command's --dataset)."""
    if value == TRAIN_SEGMENTATION:
        return value
    key = f"{origin}: supervise.segmentation.{dataset}"
    if not Path(value).resolve().is_relative_to(folder.resolve()):
        raise ConfigError(f"{key}: {value} lies outside {folder}/, the folder dvc.yaml tracks for this stage; "
                          f"import the checkpoint there (python -m bss.nets.import_adapnet <release zip> --dataset "
                          f"{classes} --out {folder}) and set {folder}/seg.pt")
    if not Path(value).is_file():
        raise ConfigError(f"{key}: {value}: no such checkpoint file (expected train or a file inside {folder}/)")
    return value


def train(args, params) -> None:
    segmentation = given_checkpoint(params.supervise.segmentation_of(args.dataset), args.dataset, args.imported,
                                    params.path, family(read_manifest(args.data)))
    supervised.run(dataset=args.dataset, data_dir=args.data, out_dir=args.out, live_dir=args.live,
                   schedule=params.supervise, dispnet=params.models.dispnet, adapnet=params.models.adapnet,
                   seed=params.seed, device=params.device, precision=params.precision, segmentation=segmentation)


def main(argv: list[str] | None = None) -> None:
    run_training_stage(__doc__, ARGS, train, argv)


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
