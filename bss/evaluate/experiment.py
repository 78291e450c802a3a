"""One experiment's evaluation (paper §IV, Tables I-IV): the supervised baseline, the bootstrapped model and
(optionally) the self-supervised-only model on the test dataset's prepared splits, whatever the datasets' names:
the test classes are its manifest's, its conventions (depth protocol) its paper dataset's (bss.data.classes.family),
the models' classes their checkpoints'.

Segmentation on split "test" when labelled (sup vs boot); depth on "test_depth" when present, else "test", when it
has depth (sup, self, boot); ATE on "odom_09" / "odom_10" when present (boot and self pose nets); the
semantic-consistency diagnostic on "probe" when present (the sup teacher, bss.evaluate.consistency), and there too
the relative pose errors of the boot and self pose nets (bss.evaluate.odometry); what can be measured without
labels on "heldout" when present (bss.evaluate.unlabelled). Trivial baselines
(bss.evaluate.baselines) go through the same code beside them, so that every learned number has a floor next
to it: constant depth ("const"), zero motion ("zero") and constant velocity ("cv"). Each evaluator is one
function that loads its checkpoints, scores them and draws its figure, returning a Section; evaluate_experiment
checks the data and assembles the sections into the flat metrics (for `dvc metrics diff`) and info.json.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
import torch
from torch import nn

from bss.config import EvalConfig
from bss.data.classes import CLASSES, family
from bss.data.snippets import PreparedSplit, read_manifest, snippet_frame_batches
from bss.evaluate import class_slug
from bss.evaluate import consistency
from bss.evaluate import depth as depth_eval
from bss.evaluate import odometry, unlabelled
from bss.evaluate.baselines import ConstantDepth, ConstantVelocity, ZeroMotion
from bss.evaluate.segmentation import SegmentationMeter, eval_spec, write_confusion
from bss.geometry import pose_vec2mat
from bss.io import read_json
from bss.nets import load_model, reestimate_batchnorm, to_device
from bss.report import figures

# Inference batch; results do not depend on it (eval mode: BatchNorm uses its running statistics).
BATCH = 8
ODOMETRY_SPLITS = {"09": "odom_09", "10": "odom_10"}
PROBE_SPLIT = "probe"  # labelled snippets of the consistency diagnostic (bss.data.sources)
CLEAN_PROBE_SPLIT = "probe_clean"  # the same snippets through a perfect camera (worlds with a camera)
MODEL_NAMES = {"sup": "supervised", "boot": "bootstrapped", "self": "self-supervised only"}
# The segmentation baseline beside an adapted student: the supervised net, its BatchNorm statistics re-estimated on
# the video's frames (AdaBN; metric adabn_miou; bss.nets.reestimate_batchnorm).
VIDEO_STATISTICS = "adabn"
# Baselines need no checkpoint, so they are scored on every split the networks are; info.json says what each is.
DEPTH_BASELINES = {"const": "constant depth: the same depth at every pixel, which the per-image median scaling "
                            "turns into every pixel at that image's median ground-truth depth"}
POSE_BASELINES = {"zero": ("zero motion: the camera never moves (identity poses); the ATE is the "
                           "ground-truth path's own size, sqrt(sum |gt|^2) / N"),
                  "cv": "constant velocity: one equal step straight ahead (+z, the optical axis) per frame, "
                        "no rotation; the ATE's least-squares scale fits the step length"}


@dataclass(frozen=True)
class Setting:
    """What every evaluator needs: the experiment, its data and where its files go."""

    exp: str
    data_dir: Path
    sizes: dict[str, int]  # split name -> item count (prepared manifest)
    fields: dict[str, dict]  # split name -> its fields (manifest: poses, depth, labels)
    supervised: str  # dataset the models were trained on
    test: str  # dataset evaluated
    family: str  # the paper dataset whose conventions the test data follows (bss.data.classes.family)
    test_classes: tuple[str, ...]  # the test data's classes (its manifest's; none for a video without labels)
    cfg: EvalConfig
    device: torch.device
    out_dir: Path  # confusion matrices
    fig_dir: Path

    @classmethod
    def of(cls, exp: str, data_dir, supervised: str, test: str, cfg: EvalConfig, device: torch.device, out_dir,
           fig_dir) -> "Setting":
        """The setting of the prepared folder `data_dir`, its splits, family and classes read from its manifest."""
        manifest = read_manifest(data_dir)
        splits = manifest["splits"]
        return cls(exp, Path(data_dir), {name: int(split["count"]) for name, split in splits.items()},
                   {name: split["fields"] for name, split in splits.items()}, supervised, test, family(manifest),
                   tuple(manifest.get("classes") or ()), cfg, device, Path(out_dir), Path(fig_dir))


@dataclass
class Section:
    """One evaluator's share of the report: metrics, its info.json entry, figures, checkpoints and widths."""

    info: dict
    metrics: dict[str, float] = field(default_factory=dict)
    figures: list[dict] = field(default_factory=list)  # {"path", "caption"}
    checkpoints: dict[str, str] = field(default_factory=dict)
    widths: dict[str, float] = field(default_factory=dict)

    def load(self, folders: Mapping[str, Path | None], filename: str, arch: str, device) -> tuple[dict, dict]:
        """({name: eval-mode model}, {name: checkpoint meta}) of <folder>/<filename> for each given folder."""
        models, metas = {}, {}
        for name, folder in folders.items():
            if folder is None:
                continue
            path = Path(folder) / filename
            model, metas[name] = load_model(path, arch=arch, map_location="cpu")
            models[name] = to_device(model, device).eval()
            self.checkpoints[f"{name}_{path.stem}"] = str(path)
            self.widths[arch] = metas[name]["cfg"]["width"]
        return models, metas


def evaluate_experiment(exp: str, data_dir, folders: Mapping[str, Path | None], supervised: str, test: str,
                        cfg: EvalConfig, device: torch.device, out_dir, fig_dir) -> tuple[dict, dict]:
    """(flat metrics, info) of one experiment; writes <out_dir>/confusion_{sup,boot}.csv and the figures.

    folders: {"sup": ..., "boot": ..., "self": ... or None} checkpoint folders (depth.pt, seg.pt, pose.pt).
    """
    data_dir = Path(data_dir)
    manifest = read_manifest(data_dir)
    if manifest["dataset"] != test:
        raise ValueError(f"{data_dir}: holds dataset {manifest['dataset']!r}, but experiment {exp} "
                         f"tests on {test!r} (params experiments.{exp}.test)")
    setting = Setting.of(exp, data_dir, supervised, test, cfg, device, out_dir, fig_dir)
    known = CLASSES.get(setting.family)
    if manifest["source"] != "video" and known is not None and setting.test_classes != known:
        raise ValueError(f"{data_dir}: manifest classes {manifest['classes']} are not {setting.family}'s "
                         f"{list(known)} (bss.data.classes)")
    sizes = setting.sizes
    if "test" not in sizes and unlabelled.HELDOUT not in sizes:
        raise ValueError(f"{data_dir}: no 'test' split and no {unlabelled.HELDOUT!r} split (found {sorted(sizes)})")
    height, width = manifest["resolution"]
    tested = {"n_test": sizes["test"]} if "test" in sizes else {}
    metrics: dict[str, float] = dict(tested)
    info = {"exp": exp, "supervised": supervised, "test": test,
            "data": {"dataset": test, "source": manifest["source"], "camera": manifest.get("camera"),
                     "height": height, "width": width, **tested, "splits": sizes, "path": str(data_dir)},
            "device": str(device), "checkpoints": {}, "widths": {}, "figures": []}
    sections = [("segmentation", evaluate_segmentation), ("depth", evaluate_depth), ("odometry", evaluate_odometry),
                ("snippet_motion", evaluate_snippet_motion), ("consistency", evaluate_consistency)]
    if unlabelled.HELDOUT in sizes:
        sections.append(("unlabelled", evaluate_heldout))
    with torch.inference_mode():
        for key, evaluate in sections:
            section = evaluate(setting, folders)
            metrics.update(section.metrics)
            info[key] = section.info
            info["figures"] += section.figures
            info["checkpoints"].update(section.checkpoints)
            info["widths"].update(section.widths)
    info["training"] = {name: training_record(Path(folder)) for name, folder in folders.items()
                        if folder is not None and (Path(folder) / "config.json").is_file()}
    return metrics, info


def training_record(folder: Path) -> dict:
    """What info.json keeps of a training stage's config.json: its stage, data folder, schedule, (stage 2)
    BatchNorm mode and the camera of its data (synthetic worlds)."""
    config = read_json(folder / "config.json", "training config")
    return {key: config[key] for key in ("stage", "data", "schedule", "batchnorm", "camera") if key in config}


def model_classes(s: Setting, section: Section, metas: Mapping[str, dict]) -> tuple[str, ...]:
    """The classes the segmentation nets predict: those the supervised checkpoint records (stage 1 writes them),
    else the paper dataset's of that name; every net in `metas` must predict that many."""
    recorded = metas["sup"]["extra"].get("classes")
    classes = tuple(recorded) if recorded else CLASSES.get(s.supervised)
    if classes is None:
        raise ValueError(f"{section.checkpoints['sup_seg']}: records no classes, and {s.supervised!r} is no paper "
                         f"dataset (params experiments.{s.exp}.supervised); rerun supervise_{s.supervised}")
    for name, meta in metas.items():
        if meta["cfg"]["num_classes"] != len(classes):
            raise ValueError(f"{section.checkpoints[f'{name}_seg']}: predicts {meta['cfg']['num_classes']} classes, "
                             f"expected {len(classes)} ({s.supervised}, params experiments.{s.exp}.supervised)")
    return classes


def evaluate_segmentation(s: Setting, folders: Mapping[str, Path | None]) -> Section:
    """Tables I, II: class IoU of sup and boot on split "test"; confusion matrices; the qualitative grid; nothing
    when the test data has no labelled test split."""
    section = Section(info={})
    if not s.fields.get("test", {}).get("labels"):
        return section
    models, metas = section.load({"sup": folders["sup"], "boot": folders["boot"]}, "seg.pt", "adapnet", s.device)
    if "snippets" in s.sizes:  # the trivial baseline of an adapted student: the teacher with the video's statistics
        models[VIDEO_STATISTICS] = _with_video_statistics(s, Path(folders["sup"]) / "seg.pt")
    spec = eval_spec(s.supervised, s.test, model_classes(s, section, metas), s.test_classes)
    section.info = {"split": "test", "protocol": (
        "one confusion matrix over the test set; void ignored; IoU = TP/(TP+FP+FN) in %; mean over "
        "evaluated classes, skipping those absent from both ground truth and prediction"),
        "mapping": spec.note, "evaluated_classes": [spec.class_names[c] for c in spec.evaluated],
        "skipped_classes": {}}
    meters, rows = _predict_segmentation(s, models, spec, _figure_indices(s.sizes["test"], s.cfg.figure_samples))
    for name, meter in meters.items():
        result = meter.result()
        if not np.isnan(result.miou):
            section.metrics[f"{name}_miou"] = result.miou
        if name == VIDEO_STATISTICS:  # a baseline: its mean IoU only
            continue
        section.metrics.update({f"{name}_iou_{class_slug(c)}": v for c, v in result.per_class().items()})
        section.info["skipped_classes"][name] = result.skipped
        write_confusion(s.out_dir / f"confusion_{name}.csv", meter)
    path = s.fig_dir / "qualitative.png"
    figures.qualitative_grid(rows["images"], rows["gt"], rows["sup"], rows["boot"], spec.class_names,
                             figures.palette_of(spec.class_names), path,
                             f"{s.exp}: segmentation on {s.test} test (evenly spaced images)")
    section.figures.append({"path": str(path), "caption": (
        "input | ground truth | supervised | bootstrapped | pixels the bootstrap fixed (green) and broke (red)")})
    return section


def evaluate_depth(s: Setting, folders: Mapping[str, Path | None]) -> Section:
    """Table III: Eigen depth metrics of sup, self, boot and constant depth (median-scaled); the depth grid; nothing
    when the test data has no test split with depth."""
    section = Section(info={})
    split = "test_depth" if "test_depth" in s.sizes else "test"
    if not s.fields.get(split, {}).get("depth"):
        return section
    # The order sets the depth figure's columns.
    models, _ = section.load({"sup": folders["sup"], "self": folders.get("self"), "boot": folders["boot"]},
                             "depth.pt", "dispnet", s.device)
    protocol = depth_eval.protocol_for(s.family, s.cfg.outdoor_depth, s.cfg.indoor_depth)
    section.info = {"split": split, "protocol": protocol.describe(),
                    "prediction": "depth = 1/disp (DispNet scale 0), resized bilinearly to the ground truth size",
                    "scale": "mean of the per-image median-scaling factors", "baselines": DEPTH_BASELINES}
    # The baseline is scored but not drawn: its panel would be one flat colour.
    scored = {**models, "const": ConstantDepth()}
    meters, rows = _predict_depth(s, split, scored, list(models), protocol,
                                  _figure_indices(s.sizes[split], s.cfg.figure_samples))
    first = next(iter(meters.values()))
    section.metrics["n_test_depth"] = first.count
    section.info["n_without_valid_gt"] = first.skipped
    for name, meter in meters.items():
        section.metrics.update({f"{name}_{k}": v for k, v in meter.result().items()})
    path = s.fig_dir / "depth.png"
    figures.depth_grid(rows["images"], rows["gt"], {MODEL_NAMES[n]: rows[n] for n in models}, path,
                       f"{s.exp}: depth on {s.test} {split} (evenly spaced images)")
    section.figures.append({"path": str(path), "caption": (
        "input | ground-truth inverse depth | " + " | ".join(MODEL_NAMES[n] for n in models)
        + " (inverse depth, each panel from its minimum to its 95th percentile)")})
    return section


def evaluate_odometry(s: Setting, folders: Mapping[str, Path | None]) -> Section:
    """Table IV: ATE mean and std over the snippets of each odometry sequence, for boot, self, zero and cv."""
    snippet = s.cfg.ate_snippet
    section = Section(info={"snippet": snippet, "protocol": (
        "SfMLearner ATE: first-frame alignment, one least-squares scale, sqrt(sum sq err)/N per snippet, "
        "mean and std over snippets"), "chaining": (
        f"our PoseNet sees 3 frames; {snippet}-frame trajectories chain windows (0,1,2), (2,3,4), ..."),
        "sequences": {}, "baselines": POSE_BASELINES})
    models, _ = section.load({"boot": folders["boot"], "self": folders.get("self")}, "pose.pt", "posenet", s.device)
    models.update(zero=ZeroMotion(), cv=ConstantVelocity())
    for seq, split in ODOMETRY_SPLITS.items():
        if split not in s.sizes:
            continue
        for name, err in _predict_ate(s, split, models).items():
            stats = odometry.summarize(err)
            section.metrics[f"{name}_ate{seq}_mean"] = stats["mean"]
            section.metrics[f"{name}_ate{seq}_std"] = stats["std"]
            section.metrics[f"n_ate{seq}"] = stats["n"]
        section.info["sequences"][seq] = {"split": split, "frames": s.sizes[split]}
    return section


def evaluate_snippet_motion(s: Setting, folders: Mapping[str, Path | None]) -> Section:
    """Does each pose net read its snippet's own motion? Mean rotation and translation-direction errors (degrees)
    of T_{c->c-1}, T_{c->c+1} on the "probe" snippets' true poses, for boot, self, zero and cv; nothing when
    the test data has no probe split with poses."""
    section = Section(info={})
    if PROBE_SPLIT not in s.sizes:
        return section
    split = PreparedSplit(s.data_dir, PROBE_SPLIT)
    if not split.fields["poses"]:
        raise ValueError(f"{s.data_dir}: split {PROBE_SPLIT!r} needs poses for the relative pose errors; "
                         f"it has {split.fields}")
    models, _ = section.load({"boot": folders["boot"], "self": folders.get("self")}, "pose.pt", "posenet", s.device)
    models.update(zero=ZeroMotion(), cv=ConstantVelocity())
    true = _true_snippet_motion(split)
    predictions = _predict_snippet_motion(s, split, models, true)
    for name, (rotation, direction, rotations) in predictions.items():
        section.metrics[f"{name}_rpe_rot_deg"] = float(rotation.mean())
        if not direction.isnan().all():
            section.metrics[f"{name}_rpe_dir_deg"] = float(direction.nanmean())
        section.metrics[f"{name}_rpe_rot_spread_deg"] = odometry.rotation_spread_deg(rotations)
    section.metrics["true_rpe_rot_spread_deg"] = odometry.rotation_spread_deg(true[:, :, :3, :3])
    section.metrics["n_rpe"] = 2 * len(split)
    section.info = {"split": PROBE_SPLIT, "pairs": 2 * len(split), "baselines": POSE_BASELINES, "metrics": {
        "<model>_rpe_rot_deg": "mean angle of R_pred^T R_true over the pairs T_{c->c-1}, T_{c->c+1}, degrees; "
                               "zero motion's is the true rotation's own size",
        "<model>_rpe_rot_spread_deg": "RMS angle between each snippet's predicted rotation and their mean, per "
                                      "pair, degrees: 0 for a net that outputs the same motion for every snippet "
                                      "(true_rpe_rot_spread_deg: the true motion's)",
        "<model>_rpe_dir_deg": "mean angle between predicted and true translation, degrees (scale-free; none "
                               "for zero motion)"}}
    return section


def evaluate_consistency(s: Setting, folders: Mapping[str, Path | None]) -> Section:
    """Can L_sc (eq. 4) teach? The supervised (teacher) net's labels across the frames of the "probe" snippets,
    warped with the true depth and poses (bss.evaluate.consistency); nothing when the test data has no probe."""
    section = Section(info={})
    if PROBE_SPLIT not in s.sizes:
        return section
    models, metas = section.load({"sup": folders["sup"]}, "seg.pt", "adapnet", s.device)
    spec = eval_spec(s.supervised, s.test, model_classes(s, section, metas), s.test_classes)
    result, vote_miou, n_probe = consistency.probe_consistency(s.data_dir, PROBE_SPLIT, models["sup"], spec, s.device)
    names = {"disagree": "consistency_disagree", "target_right": "consistency_target_right",
             "neighbour_right": "consistency_neighbour_right", "gain": "consistency_gain",
             "warp_error": "consistency_warp_error", "outvoted": "consistency_outvoted",
             "vote_target_right": "consistency_vote_target_right",
             "vote_neighbours_right": "consistency_vote_neighbours_right", "vote_gain": "consistency_vote_gain",
             "motion_px_median": "probe_motion_px_median", "motion_px_p90": "probe_motion_px_p90"}
    section.metrics = {metric: result[key] for key, metric in names.items() if not np.isnan(result[key])}
    if not np.isnan(vote_miou["teacher"]):  # NaN: no evaluated pixel in the middle frames
        section.metrics.update({"consistency_vote_miou_teacher": vote_miou["teacher"],
                                "consistency_vote_miou_voted": vote_miou["voted"],
                                "consistency_vote_miou_gain": vote_miou["voted"] - vote_miou["teacher"]})
    section.metrics["n_probe"] = n_probe
    if CLEAN_PROBE_SPLIT in s.sizes:  # the same snippets through a perfect camera: what the camera does to L_sc
        clean, clean_miou, _ = consistency.probe_consistency(s.data_dir, CLEAN_PROBE_SPLIT, models["sup"], spec,
                                                              s.device)
        if not np.isnan(clean_miou["teacher"]):
            section.metrics.update({"consistency_clean_outvoted": clean["outvoted"],
                                    "consistency_clean_vote_miou_teacher": clean_miou["teacher"],
                                    "consistency_clean_vote_miou_gain": clean_miou["voted"] - clean_miou["teacher"]})
    sky_at_infinity = read_manifest(s.data_dir)["source"] == "synthetic"
    section.info = {"split": PROBE_SPLIT, "snippets": n_probe, "pixels": int(result["pixels"]),
                    "model": "sup (the frozen teacher of stage 2)", "mapping": spec.note,
                    "sky": "depth 0 warped as at infinity (rotation only)" if sky_at_infinity else
                    "depth 0 = no measurement, not counted",
                    "pairs": "t1<-t2, t2<-t1, t2<-t3, t3<-t2: the neighbour's teacher labels warped into the "
                             "target with the true depth and poses (nearest neighbour), no outlier mask",
                    "metrics": {
                        "consistency_disagree": "% of valid, ground-truth-labelled target pixels where the "
                                                "target's and the warped neighbour's teacher labels differ",
                        "consistency_target_right": "% of those disagreeing pixels where the target's label is right",
                        "consistency_neighbour_right": "% of them where the warped neighbour's label is right",
                        "consistency_gain": "neighbour_right - target_right, percent points; <= 0 up to noise: "
                                            "true correspondences count in both directions alike, and the "
                                            "warp's errors (occlusion, movers) count for the target",
                        "consistency_warp_error": "% of labelled pixels where the warped neighbour's ground "
                                                  "truth differs from the target's (occlusion, movers, sampling)",
                        "consistency_outvoted": "% of middle-frame labelled pixels valid in both warps where "
                                                "both neighbours agree with each other, not with the target",
                        "consistency_vote_target_right": "% of outvoted pixels where the target's label is right",
                        "consistency_vote_neighbours_right": "% of outvoted pixels where the neighbours' label "
                                                             "is right",
                        "consistency_vote_gain": "vote_neighbours_right - vote_target_right, percent points: "
                                                 "> 0 when L_sc's pull on a middle frame is towards the truth",
                        "consistency_vote_miou_teacher": "mean IoU of the teacher's labels of the middle "
                                                         "frames (all their evaluated pixels), %",
                        "consistency_vote_miou_voted": "the same with every outvoted pixel relabelled to its "
                                                       "neighbours' label: what the votes could give at most",
                        "consistency_vote_miou_gain": "vote_miou_voted - vote_miou_teacher, percent points: "
                                                      "L_sc's room to raise mean IoU on these snippets",
                        **{f"consistency_clean_{key}": f"{key} of the same snippets through a perfect camera "
                                                        "(split probe_clean, prepared for worlds with a camera)"
                           for key in ("outvoted", "vote_miou_teacher", "vote_miou_gain")},
                        "probe_motion_px_median": "median image motion |p' - p| of the labelled valid pixels, px",
                        "probe_motion_px_p90": "its 90th percentile, px"}}
    return section


def evaluate_heldout(s: Setting, folders: Mapping[str, Path | None]) -> Section:
    """Without labels: reprojection errors, the pixels stage 2 relabelled, the pose net's path and the qualitative
    grid on the "heldout" snippets (bss.evaluate.unlabelled)."""
    section = Section(info={})
    depth, depth_metas = section.load({"sup": folders["sup"], "boot": folders["boot"], "self": folders.get("self")},
                                      "depth.pt", "dispnet", s.device)
    pose, _ = section.load({"boot": folders["boot"], "self": folders.get("self")}, "pose.pt", "posenet", s.device)
    seg, seg_metas = section.load({"sup": folders["sup"], "boot": folders["boot"]}, "seg.pt", "adapnet", s.device)
    section.metrics, section.info, section.figures = unlabelled.evaluate_heldout(
        s.data_dir, depth, depth_metas, pose, seg, model_classes(s, section, seg_metas), s.device,
        _figure_indices(s.sizes[unlabelled.HELDOUT], s.cfg.figure_samples), s.fig_dir, s.exp)
    return section


def _batches(split: PreparedSplit):
    """(indices, samples, images (B, 3, H, W) float [0, 1]) over the whole split in order."""
    for start in range(0, len(split), BATCH):
        chunk = list(range(start, min(start + BATCH, len(split))))
        samples = [split[i] for i in chunk]
        images = torch.from_numpy(np.stack([s.images[0] for s in samples])).permute(0, 3, 1, 2).float() / 255.0
        yield chunk, samples, images


def _figure_indices(n: int, k: int) -> set[int]:
    """k evenly spaced test indices: the figures show typical images, not ones picked for improvement."""
    return set(np.linspace(0, n - 1, min(k, n)).round().astype(int).tolist()) if n else set()


def _with_video_statistics(s: Setting, path: Path) -> nn.Module:
    """The supervised AdapNet++ at `path` with its BatchNorm statistics re-estimated on the frames of the test
    dataset's snippets (the experiments' video), as `bootstrap.batchnorm: reestimate` starts its student."""
    with torch.inference_mode(False):  # running statistics made here are updated in place
        model = to_device(load_model(path, arch="adapnet", map_location="cpu")[0], s.device).eval()
        reestimate_batchnorm(model, snippet_frame_batches(s.data_dir), s.device)
    return model


def _predict_segmentation(s: Setting, models: dict[str, nn.Module], spec, fig_indices: set[int]):
    """(meters, figure rows) of each model over the labelled split "test"."""
    split = PreparedSplit(s.data_dir, "test")
    meters = {name: SegmentationMeter(spec, s.device) for name in models}
    rows = {"images": [], "gt": [], **{name: [] for name in models}}
    for chunk, samples, images in _batches(split):
        gt = torch.from_numpy(np.stack([x.labels[0] for x in samples])).long().to(s.device)
        preds = {}
        for name, model in models.items():
            preds[name] = model(images.to(s.device))[0].argmax(dim=1)  # main (full-resolution) output
            meters[name].update(preds[name], gt)
        for j, i in enumerate(chunk):
            if i in fig_indices:
                rows["images"].append(samples[j].images[0])
                rows["gt"].append(meters["sup"].map_gt(gt[j]).cpu().numpy())
                for name, pred in preds.items():
                    rows[name].append(meters[name].map_pred(pred[j]).cpu().numpy())
    return meters, rows


def _predict_depth(s: Setting, split_name: str, models: dict[str, nn.Module], drawn: list[str], protocol,
                   fig_indices: set[int]):
    """(meters of each model, figure rows of the ``drawn`` ones) over one split with depth."""
    split = PreparedSplit(s.data_dir, split_name)
    meters = {name: depth_eval.DepthMeter(protocol) for name in models}
    rows = {"images": [], "gt": [], **{name: [] for name in drawn}}
    for chunk, samples, images in _batches(split):
        disps = {name: model(images.to(s.device)).disps[0] for name, model in models.items()}  # (B,1,H,W)
        for j, i in enumerate(chunk):
            gt = samples[j].depth[0]  # (Hd, Wd): its own size, e.g. KITTI's 375x1242
            for name, disp in disps.items():
                meters[name].update(gt, depth_eval.disp_to_depth(disp[j:j + 1], gt.shape)[0])
            if i in fig_indices:
                rows["images"].append(samples[j].images[0])
                rows["gt"].append(gt)
                for name in drawn:
                    rows[name].append(depth_eval.disp_to_depth(disps[name][j:j + 1], disps[name].shape[-2:])[0])
    return meters, rows


def _true_snippet_motion(split: PreparedSplit) -> torch.Tensor:
    """(N, 2, 4, 4) float64: each snippet's true T_{c->c-1}, T_{c->c+1} from its camera-to-world poses."""
    c2w = torch.stack([torch.from_numpy(split[i].poses).double() for i in range(len(split))])  # (N, 3, 4, 4)
    return torch.stack([torch.linalg.inv(c2w[:, j]) @ c2w[:, 1] for j in (0, 2)], dim=1)


def _predict_snippet_motion(s: Setting, split: PreparedSplit, models: Mapping[str, nn.Module], true: torch.Tensor
                            ) -> dict[str, tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """{name: (rotation error, direction error, predicted rotations)} of each pose net over a snippet split:
    errors in degrees, (2N,) each, over the pairs T_{c->c-1}, T_{c->c+1} of every snippet in order, against
    `true` (_true_snippet_motion of the split); the predicted rotation matrices (N, 2, 3, 3)."""
    preds: dict[str, list[torch.Tensor]] = {name: [] for name in models}
    for i in range(len(split)):
        frames = torch.from_numpy(split[i].images).permute(0, 3, 1, 2).float().div(255.0).unsqueeze(0).to(s.device)
        for name, net in models.items():
            preds[name].append(pose_vec2mat(net(frames).reshape(-1, 6)).cpu().double())  # (2, 4, 4)
    out = {}
    for name, mats in preds.items():
        pred = torch.stack(mats)  # (N, 2, 4, 4)
        rotation, direction = odometry.relative_pose_errors(pred.flatten(0, 1), true.flatten(0, 1))
        out[name] = (rotation, direction, pred[:, :, :3, :3])
    return out


def _predict_ate(s: Setting, split_name: str, models: dict[str, nn.Module]) -> dict[str, np.ndarray]:
    """ATE per snippet of one odometry sequence for each pose net."""
    split = PreparedSplit(s.data_dir, split_name)
    poses = [None] * len(split)

    def load_frame(i):
        sample = split[i]
        if sample.poses is None:
            raise ValueError(f"{s.data_dir}: split {split_name} item {i} has no ground-truth pose")
        poses[i] = sample.poses[0]
        return sample.images[0]

    windows = odometry.predict_windows(models, load_frame, len(split), s.device, BATCH)
    gt = np.stack(poses)
    return {name: odometry.sequence_ate(w, gt, s.cfg.ate_snippet) for name, w in windows.items()}
