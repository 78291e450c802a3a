"""Stage eval_<exp>: evaluate the supervised baseline, the bootstrapped model and (optionally) the
self-supervised-only model of one experiment on its test data (paper §IV, Tables I-IV).

  python -m stages.evaluate --exp cs2k --data data/prepared/k --sup models/supervise_cs \
      --boot models/bootstrap_cs2k [--self models/selfsup_k] --metrics reports/metrics/cs2k.json \
      --out reports/eval/cs2k --figures reports/figures/cs2k [--params params.yaml]

Writes the flat metrics JSON (for `dvc metrics diff`), <out>/info.json (data, widths, protocols, skipped
classes, figures), <out>/confusion_{sup,boot}.csv, and <figures>/{qualitative,depth}.png.
Segmentation on split "test" (sup vs boot); depth on "test_depth" when present, else "test" (sup, boot,
self); ATE on "odom_09" / "odom_10" when present (boot and self pose nets).
Params read: device, evaluate.{figure_samples,ate_snippet}, evaluate.outdoor_depth.{min,max} (tests on k, cs)
or evaluate.indoor_depth.{min,max} (sn, sun), experiments.<exp>.{supervised,test}.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import torch

from bss.config import load_params
from bss.data.classes import CLASSES
from bss.data.snippets import PreparedSplit, read_manifest
from bss.evaluate import depth as depth_eval
from bss.evaluate import odometry
from bss.evaluate import class_slug
from bss.evaluate.segmentation import SegmentationMeter, eval_spec
from bss.nets import load_model, to_device
from bss.report import figures

# Inference batch; results do not depend on it (eval mode: BatchNorm uses its running statistics).
BATCH = 8
ODOMETRY_SPLITS = {"09": "odom_09", "10": "odom_10"}
MODEL_NAMES = {"sup": "supervised", "boot": "bootstrapped", "self": "self-supervised only"}


def parse_args(argv):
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
    return p.parse_args(argv)


def _device(name: str) -> torch.device:
    """params `device`: auto -> CUDA when present, else CPU. Kept here so that eval depends on no training code."""
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("params device: 'cuda' requested but CUDA is not available (use 'auto' or 'cpu')")
    return torch.device("cuda" if name in ("auto", "cuda") and torch.cuda.is_available() else "cpu")


def _load(folder, name, arch, device):
    model, meta = load_model(Path(folder) / name, arch=arch, map_location="cpu")
    return to_device(model, device).eval(), meta


def _split_sizes(data_dir, manifest) -> dict[str, int]:
    """split name -> item count, from the prepared manifest."""
    return {name: int(split["count"]) for name, split in manifest["splits"].items()}


def _batches(split: PreparedSplit, indices):
    """(indices, samples, images (B, 3, H, W) float [0, 1]) over ``indices`` in order."""
    indices = list(indices)
    for start in range(0, len(indices), BATCH):
        chunk = indices[start:start + BATCH]
        samples = [split[i] for i in chunk]
        images = torch.from_numpy(np.stack([s.images[0] for s in samples])).permute(0, 3, 1, 2).float() / 255.0
        yield chunk, samples, images


def _figure_indices(n: int, k: int) -> list[int]:
    """k evenly spaced test indices: the figures show typical images, not ones picked for improvement."""
    return sorted(set(np.linspace(0, n - 1, min(k, n)).round().astype(int).tolist())) if n else []


def evaluate_segmentation(data_dir, seg_models, spec, device, fig_indices):
    """Confusion matrices of each model over split "test" (None when it has no labels); figure rows."""
    split = PreparedSplit(data_dir, "test")
    if not split.fields["labels"]:
        return None, None
    meters = {name: SegmentationMeter(spec, device) for name in seg_models}
    rows = {"images": [], "gt": [], **{name: [] for name in seg_models}}
    for chunk, samples, images in _batches(split, range(len(split))):
        gt = torch.from_numpy(np.stack([s.labels[0] for s in samples])).long().to(device)
        preds = {}
        for name, model in seg_models.items():
            preds[name] = model(images.to(device))[0].argmax(dim=1)  # main (full-resolution) output
            meters[name].update(preds[name], gt)
        for j, i in enumerate(chunk):
            if i in fig_indices:
                rows["images"].append(samples[j].images[0])
                rows["gt"].append(meters["sup"].map_gt(gt[j]).cpu().numpy())
                for name, pred in preds.items():
                    rows[name].append(meters[name].map_pred(pred[j]).cpu().numpy())
    return meters, rows


def evaluate_depth(data_dir, split_name, depth_models, protocol, device, fig_indices):
    """Depth metrics of each model over one split (None when it has no depth); figure rows."""
    split = PreparedSplit(data_dir, split_name)
    if not split.fields["depth"]:
        return None, None
    meters = {name: depth_eval.DepthMeter(protocol) for name in depth_models}
    rows = {"images": [], "gt": [], **{name: [] for name in depth_models}}
    for chunk, samples, images in _batches(split, range(len(split))):
        disps = {name: model(images.to(device)).disps[0] for name, model in depth_models.items()}  # (B,1,H,W)
        for j, i in enumerate(chunk):
            gt = samples[j].depth[0]  # (Hd, Wd): its own size, e.g. KITTI's 375x1242
            for name, disp in disps.items():
                meters[name].update(gt, depth_eval.disp_to_depth(disp[j:j + 1], gt.shape)[0])
            if i in fig_indices:
                rows["images"].append(samples[j].images[0])
                rows["gt"].append(gt)
                for name, disp in disps.items():
                    rows[name].append(depth_eval.disp_to_depth(disp[j:j + 1], disp.shape[-2:])[0])
    return meters, rows


def evaluate_odometry(data_dir, split_name, pose_models, device, snippet):
    """ATE per snippet of one odometry sequence for each pose net."""
    split = PreparedSplit(data_dir, split_name)
    poses = [None] * len(split)

    def load_frame(i):
        sample = split[i]
        if sample.poses is None:
            raise ValueError(f"{data_dir}: split {split_name} item {i} has no ground-truth pose")
        poses[i] = sample.poses[0]
        return sample.images[0]

    windows = odometry.predict_windows(pose_models, load_frame, len(split), device, BATCH)
    gt = np.stack(poses)
    return {name: odometry.sequence_ate(w, gt, snippet) for name, w in windows.items()}


def _write_json(path, obj):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _write_confusion(path, meter):
    names = list(meter.spec.class_names) + ["other"]
    lines = ["gt\\pred," + ",".join(names)]
    lines += [f"{meter.spec.class_names[r]}," + ",".join(str(int(v)) for v in row)
              for r, row in enumerate(meter.cm.cpu().numpy())]
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)


def main(argv=None) -> dict:
    args = parse_args(argv)
    params = load_params(args.params)
    exp = params.experiment(args.exp)
    sup_ds, test_ds = exp.supervised, exp.test
    device = _device(params.device)
    cfg = params.evaluate
    data_dir = Path(args.data)
    manifest = read_manifest(data_dir)
    if manifest["dataset"] != test_ds:
        raise ValueError(f"{data_dir}: holds dataset {manifest['dataset']!r}, but experiment {args.exp} "
                         f"tests on {test_ds!r} (params experiments.{args.exp}.test)")
    if tuple(manifest["classes"]) != CLASSES[test_ds]:
        raise ValueError(f"{data_dir}: manifest classes {manifest['classes']} are not {test_ds}'s "
                         f"{list(CLASSES[test_ds])} (bss.data.classes)")
    sizes = _split_sizes(data_dir, manifest)
    height, width = manifest["resolution"]
    if "test" not in sizes:
        raise ValueError(f"{data_dir}: no 'test' split (found {sorted(sizes)})")

    metrics: dict[str, float] = {"n_test": sizes["test"]}
    info = {"exp": args.exp, "supervised": sup_ds, "test": test_ds,
            "data": {"dataset": test_ds, "source": manifest["source"], "height": height, "width": width,
                     "n_test": sizes["test"], "splits": sizes, "path": str(data_dir)},
            "device": str(device), "checkpoints": {}, "widths": {}, "figures": []}
    fig_dir = Path(args.figures)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)

    with torch.inference_mode():
        # --- segmentation (Tables I, II)
        seg_models = {}
        for name, folder in (("sup", args.sup), ("boot", args.boot)):
            seg_models[name], meta = _load(folder, "seg.pt", "adapnet", device)
            info["checkpoints"][f"{name}_seg"] = str(Path(folder) / "seg.pt")
            expected = len(CLASSES[sup_ds])
            if meta["cfg"]["num_classes"] != expected:
                raise ValueError(f"{Path(folder) / 'seg.pt'}: predicts {meta['cfg']['num_classes']} classes, "
                                 f"expected {expected} ({sup_ds}, params experiments.{args.exp}.supervised)")
            info["widths"]["adapnet"] = meta["cfg"]["width"]
        spec = eval_spec(sup_ds, test_ds)
        seg_figs = set(_figure_indices(sizes["test"], cfg.figure_samples))
        meters, seg_rows = evaluate_segmentation(data_dir, seg_models, spec, device, seg_figs)
        seg_info = {"split": "test", "protocol": (
            "one confusion matrix over the test set; void ignored; IoU = TP/(TP+FP+FN) in %; mean over "
            "evaluated classes, skipping those absent from both ground truth and prediction"),
            "mapping": spec.note, "evaluated_classes": [spec.class_names[c] for c in spec.evaluated],
            "skipped_classes": {}}
        if meters is not None:
            for name, meter in meters.items():
                result = meter.result()
                if not np.isnan(result.miou):
                    metrics[f"{name}_miou"] = result.miou
                metrics.update({f"{name}_iou_{class_slug(c)}": v for c, v in result.per_class().items()})
                seg_info["skipped_classes"][name] = result.skipped
                _write_confusion(out_dir / f"confusion_{name}.csv", meter)
            path = fig_dir / "qualitative.png"
            figures.qualitative_grid(seg_rows["images"], seg_rows["gt"], seg_rows["sup"], seg_rows["boot"],
                                     spec.class_names, figures.palette(test_ds), path,
                                     f"{args.exp}: segmentation on {test_ds} test (evenly spaced images)")
            info["figures"].append({"path": str(path), "caption": (
                "input | ground truth | supervised | bootstrapped | pixels the bootstrap fixed (green) and "
                "broke (red)")})
        info["segmentation"] = seg_info

        # --- depth (Table III)
        depth_models = {}
        for name, folder in (("sup", args.sup), ("self", args.selfsup), ("boot", args.boot)):
            if folder is None:
                continue
            depth_models[name], meta = _load(folder, "depth.pt", "dispnet", device)
            info["checkpoints"][f"{name}_depth"] = str(Path(folder) / "depth.pt")
            info["widths"]["dispnet"] = meta["cfg"]["width"]
        depth_split = "test_depth" if "test_depth" in sizes else "test"
        protocol = depth_eval.protocol_for(test_ds, cfg.outdoor_depth, cfg.indoor_depth)
        depth_figs = set(_figure_indices(sizes[depth_split], cfg.figure_samples))
        depth_meters, depth_rows = evaluate_depth(data_dir, depth_split, depth_models, protocol, device, depth_figs)
        depth_info = {"split": depth_split, "protocol": protocol.describe(),
                      "prediction": "depth = 1/disp (DispNet scale 0), resized bilinearly to the ground truth size",
                      "scale": "mean of the per-image median-scaling factors"}
        if depth_meters is not None:
            first = next(iter(depth_meters.values()))
            metrics["n_test_depth"] = first.count
            depth_info["n_without_valid_gt"] = first.skipped
            for name, meter in depth_meters.items():
                metrics.update({f"{name}_{k}": v for k, v in meter.result().items()})
            path = fig_dir / "depth.png"
            figures.depth_grid(depth_rows["images"], depth_rows["gt"],
                               {MODEL_NAMES[n]: depth_rows[n] for n in depth_models}, path,
                               f"{args.exp}: depth on {test_ds} {depth_split} (evenly spaced images)")
            info["figures"].append({"path": str(path), "caption": (
                "input | ground-truth inverse depth | " + " | ".join(MODEL_NAMES[n] for n in depth_models)
                + " (inverse depth, each panel from its minimum to its 95th percentile)")})
        info["depth"] = depth_info

        # --- ego-motion (Table IV)
        pose_models = {}
        for name, folder in (("boot", args.boot), ("self", args.selfsup)):
            if folder is not None:
                pose_models[name], meta = _load(folder, "pose.pt", "posenet", device)
                info["checkpoints"][f"{name}_pose"] = str(Path(folder) / "pose.pt")
                info["widths"]["posenet"] = meta["cfg"]["width"]
        odo_info = {"snippet": cfg.ate_snippet, "protocol": (
            "SfMLearner ATE: first-frame alignment, one least-squares scale, sqrt(sum sq err)/N per snippet, "
            "mean and std over snippets"), "chaining": (
            f"our PoseNet sees 3 frames; {cfg.ate_snippet}-frame trajectories chain windows (0,1,2), (2,3,4), ..."),
            "sequences": {}}
        for seq, split_name in ODOMETRY_SPLITS.items():
            if split_name not in sizes:
                continue
            errors = evaluate_odometry(data_dir, split_name, pose_models, device, cfg.ate_snippet)
            for name, err in errors.items():
                stats = odometry.summarize(err)
                metrics[f"{name}_ate{seq}_mean"] = stats["mean"]
                metrics[f"{name}_ate{seq}_std"] = stats["std"]
                metrics[f"n_ate{seq}"] = stats["n"]
            odo_info["sequences"][seq] = {"split": split_name, "frames": sizes[split_name]}
        info["odometry"] = odo_info

    _write_json(out_dir / "info.json", info)
    _write_json(args.metrics, metrics)
    return metrics


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
