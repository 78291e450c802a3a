"""Stage eval_<exp>: evaluate the supervised baseline, the bootstrapped model and (optionally) the
self-supervised-only model of one experiment on its test data (paper §IV, Tables I-IV).

  python -m stages.evaluate --exp cs2k --data data/prepared/k --sup models/supervise_cs \
      --boot models/bootstrap_cs2k [--self models/selfsup_k] --metrics reports/metrics/cs2k.json \
      --out reports/eval/cs2k --figures reports/figures/cs2k [--params params.yaml]

Writes the flat metrics JSON (for `dvc metrics diff`), <out>/info.json (data, widths, protocols, skipped
classes, figures), <out>/confusion_{sup,boot}.csv, and <figures>/{qualitative,depth}.png (a labelled test split),
<figures>/{heldout,trajectory}.png (a held-out split); what is evaluated on which split: bss.evaluate.experiment.
Params read: device, evaluate.{figure_samples,ate_snippet}, evaluate.outdoor_depth.{min,max} (test data of the k or
cs family) or evaluate.indoor_depth.{min,max} (sn, sun), experiments.<exp>.{supervised,test}.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bss import not_run
from bss.config import load_params
from bss.evaluate.experiment import evaluate_experiment
from bss.io import write_json
from bss.train.loop import resolve_device


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--exp", required=True, help="experiment name (params experiments.<exp>)")
    p.add_argument("--data", required=True, help="prepared test dataset folder (data/prepared/<ds>)")
    p.add_argument("--sup", required=True, help="supervised checkpoints folder (depth.pt, seg.pt)")
    p.add_argument("--boot", required=True, help="bootstrapped checkpoints folder (depth.pt, seg.pt, pose.pt)")
    p.add_argument("--self", dest="selfsup", default=None, help="self-supervised-only folder (depth.pt, pose.pt)")
    p.add_argument("--metrics", required=True, help="metrics JSON to write")
    p.add_argument("--out", required=True, help="folder for info.json and confusion matrices")
    p.add_argument("--figures", required=True, help="folder for the PNG figures")
    p.add_argument("--params", default="params.yaml")
    args = p.parse_args(argv)
    params = load_params(args.params)
    reason = not_run.reason(args.data, args.sup, args.boot, args.selfsup)
    if reason is not None:
        not_run.write_placeholders(reason, folders=[args.out, args.figures],
                                   files=[args.metrics, Path(args.out) / "info.json"])
        print(f"eval_{args.exp}: not run ({reason})")
        return {not_run.KEY: reason}
    not_run.clear(args.out, args.figures)
    exp = params.experiment(args.exp)
    metrics, info = evaluate_experiment(
        args.exp, args.data, {"sup": args.sup, "boot": args.boot, "self": args.selfsup}, supervised=exp.supervised,
        test=exp.test, cfg=params.evaluate, device=resolve_device(params.device), out_dir=args.out,
        fig_dir=args.figures)
    write_json(Path(args.out) / "info.json", info)
    write_json(args.metrics, metrics)
    return metrics


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
