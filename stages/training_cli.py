"""The run skeleton shared by the training stages (supervise, bootstrap, selfsup): parse the stage's own
arguments and the common ones, load params, train, plot the training curves; or, when an input folder is a
"not run" placeholder (bss.not_run), write the stage's outputs as placeholders instead."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable, Sequence

from bss import not_run
from bss.config import Params, load_params
from bss.cpu_pins import warn_if_unpinned
from bss.report.figures import plot_training_curves
from bss.train.loop import is_main_process

# (flag, type, help) of one required stage argument, e.g. ("--data", Path, "prepared data folder").
StageArg = tuple[str, type, str]


def run_training_stage(doc: str, stage_args: Sequence[StageArg],
                       train: Callable[[argparse.Namespace, Params], None], argv: list[str] | None = None) -> None:
    """Parse `stage_args` then --out, --live, --curves, --params; train(args, params); plot the dvclive curves
    of --live to --curves, if asked, on the main process only (under torchrun every rank runs this)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    for flag, kind, help_text in stage_args:
        parser.add_argument(flag, required=True, type=kind, help=help_text)
    parser.add_argument("--out", required=True, type=Path, help="output folder for the checkpoints")
    parser.add_argument("--live", required=True, type=Path, help="dvclive folder for the training curves")
    parser.add_argument("--curves", type=Path, help="PNG of the training curves to write at the end")
    parser.add_argument("--params", default="params.yaml", type=Path)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    inputs = [getattr(args, flag.lstrip("-").replace("-", "_")) for flag, kind, _ in stage_args if kind is Path]
    reason = not_run.reason(*inputs)
    placeholders = [args.out, args.live, args.live / "plots" / "metrics"]
    if reason is not None:
        if is_main_process():
            not_run.write_placeholders(reason, folders=placeholders, files=[args.live / "metrics.json"],
                                       figures=[args.curves])
            print(f"{Path(args.out).name}: not run ({reason}); placeholders in {args.out} and {args.live}")
        return
    if is_main_process():
        not_run.clear(*placeholders)
    warn_if_unpinned(params.reproducible)
    train(args, params)
    if args.curves and is_main_process():
        plot_training_curves(args.live, args.curves)
