"""Command-line pieces shared by the training stages (supervise, bootstrap, selfsup)."""
from __future__ import annotations

import argparse
from pathlib import Path

from bss.report.figures import plot_training_curves
from bss.train.loop import is_main_process


def add_training_args(parser: argparse.ArgumentParser) -> None:
    """Add --out, --live, --curves and --params, after the stage's own arguments."""
    parser.add_argument("--out", required=True, type=Path, help="output folder for the checkpoints")
    parser.add_argument("--live", required=True, type=Path, help="dvclive folder for the training curves")
    parser.add_argument("--curves", type=Path, help="PNG of the training curves to write at the end")
    parser.add_argument("--params", default="params.yaml", type=Path)


def write_curves(args: argparse.Namespace) -> None:
    """Plot the dvclive curves of args.live to args.curves, if asked, on the main process only (DDP)."""
    if args.curves and is_main_process():
        plot_training_curves(args.live, args.curves)
