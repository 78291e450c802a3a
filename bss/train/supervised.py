"""Stage 1, supervised training (paper §III-B): depth by L1 on inverse depth, segmentation by cross-entropy.

Choices (the paper names the losses, not these details):
- Depth: L1 between predicted and true *inverse* depth (the networks work in inverse depth, §III-D), at all
  4 DispNet scales. Each scale's prediction is upsampled bilinearly to the label's resolution (as
  monodepth2 does) rather than downsampling the labels, so pixels without a measurement (depth 0) are
  masked exactly instead of being mixed into coarse labels. Per scale: the mean over measured pixels of the
  batch; the scales are summed. The outlier-mask head gets no gradient here (the paper leaves it to stage 2).
- Segmentation: cross-entropy with void (255) ignored, on the main output and the two auxiliary outputs
  with the public AdapNet++ weights 1, 0.6 (1/4) and 0.5 (1/8) (`bss.nets.adapnet.LOSS_WEIGHTS`); auxiliary
  logits are upsampled bilinearly to full resolution first, as the public code does, each variant's way
  (`AUX_UPSAMPLING`): the public variant's as the public code's TF1 tf.image.resize_images samples
  (bss.nets.adapnet_public.resize_bilinear_tf1, no half-pixel offset), the torchvision variant's (this project's
  own) with torch's half-pixel bilinear, as the depth loss. Each output's loss is the mean over labelled pixels
  (the public code divides by all pixels; with void ignored this only rescales).
- The two networks share no parameters, so their losses are simply added (Adam's per-parameter step makes a
  relative weight nearly irrelevant).
- Given a segmentation checkpoint (`supervise.segmentation.<ds>`, the paper's public AdapNet++), stage 1 trains
  depth alone and takes that network, unchanged, as its supervised segmentation network (and so the teacher's).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import torch
import torch.nn.functional as F
from torch import nn

from bss.config import TRAIN_SEGMENTATION, NetConfig, ScheduleConfig
from bss.data.classes import CLASSES, VOID
from bss.data.snippets import MANIFEST, PreparedSplit, SnippetDataset, read_manifest
from bss.nets import CheckpointError, build_model, load_model, save_model
from bss.nets.adapnet import LOSS_WEIGHTS
from bss.nets.adapnet_public import resize_bilinear_tf1
from bss.nets.dispnet import MAX_DEPTH
from bss.schema import as_mapping
from bss.train.loop import (TrainResult, claim_state, close_runtime, config_fingerprint, file_record, file_sha256,
                            finish_state, init_runtime, release_state, run_record, state_dir_for, train, write_json)
from bss.train.runtime import in_fp32

TERMS = ("depth", "segmentation")
# Key of depth.pt's extra: the median fx (pixels) of the training frames, the camera the depth is metric for.
FOCAL_KEY = "focal_px"
# Keys of a given segmentation checkpoint's extra (bss.nets.import_adapnet's) that config.json records.
GIVEN_RECORD = ("source", "sha256", "dataset", "variant", "tf_scope")


def depth_l1_loss(disps: list[torch.Tensor], depth: torch.Tensor) -> torch.Tensor:
    """Multi-scale L1 on inverse depth against measured depth (paper §III-B); 0 = no measurement.

    Args:
        disps: list of (B, 1, Hs, Ws) predicted inverse depth, finest first.
        depth: (B, 1, H, W) measured depth in metres, 0 where there is none.
    Returns:
        scalar: sum over scales of the mean |disp - 1/depth| over measured pixels nearer than MAX_DEPTH.
    """
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth: expected shape (B, 1, H, W), got {tuple(depth.shape)}")
    for s, d in enumerate(disps):
        if d.dim() != 4 or d.shape[:2] != depth.shape[:2]:
            raise ValueError(f"disps[{s}]: expected shape ({depth.shape[0]}, 1, Hs, Ws), got {tuple(d.shape)}")
    valid = ((depth > 0) & (depth < MAX_DEPTH)).float()  # no measurement, or beyond what DispNet can express
    target = valid / depth.clamp_min(1e-6)  # 1/depth where measured, 0 elsewhere (masked out below)
    count = valid.sum().clamp_min(1.0)  # a tensor, not .item(): no host sync in the training step
    total = depth.new_zeros(())
    for d in disps:
        up = F.interpolate(d, size=depth.shape[-2:], mode="bilinear", align_corners=False)
        total = total + ((up - target).abs() * valid).sum() / count
    return total


def _half_pixel_bilinear(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


# models.adapnet.variant -> how its auxiliary logits (B, C, h, w) are upsampled to the labels' (H, W).
AUX_UPSAMPLING = {"torchvision": _half_pixel_bilinear, "public": resize_bilinear_tf1}


def segmentation_loss(logits: list[torch.Tensor], labels: torch.Tensor,
                      variant: str = "torchvision") -> torch.Tensor:
    """Cross-entropy, void ignored, on the main and the two auxiliary outputs (AdapNet++'s 1, 0.6, 0.5).

    Args:
        logits: [(B, C, H, W), (B, C, H/4, W/4), (B, C, H/8, W/8)], main first.
        labels: (B, H, W) long class indices, 255 = void.
        variant: the AdapNet++ variant that made the logits, which picks the upsampling (`AUX_UPSAMPLING`).
    Returns:
        scalar: weighted sum over the outputs of the mean cross-entropy over labelled pixels.
    """
    if labels.dim() != 3:
        raise ValueError(f"labels: expected shape (B, H, W), got {tuple(labels.shape)}")
    if len(logits) != len(LOSS_WEIGHTS):
        raise ValueError(f"logits: expected {len(LOSS_WEIGHTS)} outputs (main, 1/4, 1/8), got {len(logits)}")
    # Sum / count instead of the default mean: a batch whose labels are all void gives 0, not NaN.
    count = (labels != VOID).sum().clamp_min(1)
    total = logits[0].new_zeros(())
    upsample = AUX_UPSAMPLING[variant]
    for weight, out in zip(LOSS_WEIGHTS, logits):
        if out.shape[-2:] != labels.shape[-2:]:
            out = upsample(out, labels.shape[-2:])
        total = total + weight * F.cross_entropy(out, labels, ignore_index=VOID, reduction="sum") / count
    return total


def supervised_loss(nets: Mapping[str, nn.Module], batch: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """One supervised step's loss for the training loop: nets {"depth", "seg"}; batch of labeled frames.

    batch: images (B, 1, 3, H, W), depth (B, 1, 1, H, W), labels (B, 1, H, W) (SnippetDataset items, T = 1).
    The networks run in the loop's precision (their outputs are float32: bss.nets), the losses in float32.
    """
    images = batch["images"][:, 0]
    disps, logits = nets["depth"](images).disps, nets["seg"](images)
    variant = getattr(nets["seg"], "module", nets["seg"]).variant  # through a DistributedDataParallel wrapper
    with in_fp32(images.device):
        depth = depth_l1_loss(list(disps), batch["depth"][:, 0])
        seg = segmentation_loss(logits, batch["labels"][:, 0], variant)
    return depth + seg, {"depth": depth, "segmentation": seg}


def depth_only_loss(nets: Mapping[str, nn.Module], batch: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """supervised_loss without segmentation: nets {"depth"} (stage 1 given its segmentation network)."""
    images = batch["images"][:, 0]
    disps = nets["depth"](images).disps
    with in_fp32(images.device):
        depth = depth_l1_loss(list(disps), batch["depth"][:, 0])
    return depth, {"depth": depth}


def given_segmentation(path: str | Path, cfg: dict, classes: list[str]) -> tuple[nn.Module, dict]:
    """The AdapNet++ checkpoint at `path`, which must be of models.adapnet's structure (`cfg`) and of `classes`
    where it records them; (net, its load_model meta). CheckpointError naming the file otherwise."""
    net, meta = load_model(path, "adapnet", cfg)
    recorded = meta["extra"].get("classes")
    if recorded is not None and list(recorded) != classes:
        raise CheckpointError(f"{path}: segments the classes {list(recorded)}, but the prepared data has {classes}")
    return net, meta


def run(*, dataset: str, data_dir: str | Path, out_dir: str | Path, live_dir: str | Path | None,
        schedule: ScheduleConfig, dispnet: NetConfig, adapnet: NetConfig, seed: int, device: str = "auto",
        precision: str = "auto", segmentation: str | Path = TRAIN_SEGMENTATION, progress: bool = True) -> TrainResult:
    """Stage supervise_<dataset>: train DispNet and AdapNet++ on the "train" split of `data_dir`; with
    `segmentation` a checkpoint path instead of `train`, DispNet alone, and that AdapNet++ becomes seg.pt.

    Writes <out>/depth.pt, <out>/seg.pt (bss.nets checkpoints), <out>/config.json (resolved config) and
    <out>.state/last.pt (resume state, removed once the run completes); dvclive curves of loss, depth, segmentation under `live_dir`.
    """
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    classes = list(read_manifest(data_dir)["classes"])
    if dataset in CLASSES and classes != list(CLASSES[dataset]):
        raise ValueError(f"{data_dir}: prepared with classes {classes}, but dataset {dataset!r} has "
                         f"{list(CLASSES[dataset])}; pass the data prepared for {dataset}")
    data = SnippetDataset(data_dir, "train", augment=True, scale_max=schedule.scale_max, seed=seed)
    train_seg = str(segmentation) == TRAIN_SEGMENTATION
    needed = ("depth", "labels") if train_seg else ("depth",)
    missing = [key for key in needed if key not in data[0]]
    if missing:
        raise ValueError(f"{data_dir}: split 'train' has no {' and no '.join(missing)} at image size; the "
                         f"supervised stage needs per-pixel {' and '.join(needed)}")
    runtime = init_runtime(device, precision)
    try:
        claim_state(state_dir_for(out_dir), runtime)  # the only run that uses it, or a clear error
        torch.manual_seed(seed)
        depth_cfg = {"width": dispnet.width}
        seg_cfg = {"num_classes": len(classes), "width": adapnet.width, "dropout": adapnet.dropout,
                   "variant": adapnet.variant}
        depth = build_model("dispnet", **depth_cfg, init=dispnet.init)
        if train_seg:
            seg, seg_record = build_model("adapnet", **seg_cfg, init=adapnet.init), "trained here"
        else:
            seg, given = given_segmentation(segmentation, seg_cfg, classes)
            seg_record = {**file_record(segmentation),
                          "extra": {k: v for k, v in given["extra"].items() if k in GIVEN_RECORD}}
        nets = {"depth": depth, "seg": seg} if train_seg else {"depth": depth}
        config = {
            "stage": f"supervise_{dataset}", "dataset": dataset, "data": str(data_dir), "classes": classes,
            "data_manifest_sha256": file_sha256(data_dir / MANIFEST), "camera": read_manifest(data_dir).get("camera"),
            "models": {"dispnet": depth_cfg, "adapnet": seg_cfg},
            "init": {"dispnet": file_record(dispnet.init), "adapnet": file_record(adapnet.init) if train_seg else None},
            "segmentation": seg_record,
            "schedule": as_mapping(schedule), "seed": seed, "world_size": runtime.world_size,
            "losses": {"depth": "L1 on inverse depth, 4 scales upsampled to the label size, depth 0 masked",
                       "segmentation": f"cross-entropy, void ignored, main + aux weights {list(LOSS_WEIGHTS)}"},
            "optimizer": "Adam", "batchnorm": "train mode", "dropout": adapnet.dropout,
        }
        if runtime.is_main:
            write_json(out_dir / "config.json", {**config, **run_record(runtime, schedule.workers)})
        result = train(nets, supervised_loss if train_seg else depth_only_loss, data, steps=schedule.steps,
                       batch_size=schedule.batch_size, lr=schedule.lr, seed=seed, state_dir=state_dir_for(out_dir),
                       checkpoint_every=schedule.checkpoint_every, log_every=schedule.log_every,
                       live_dir=live_dir, workers=schedule.workers, runtime=runtime,
                       fingerprint=config_fingerprint(config), desc=f"supervise_{dataset}", progress=progress)
        if runtime.is_main:
            extra = {"stage": f"supervise_{dataset}", "dataset": dataset, "steps": schedule.steps}
            # The camera its depth is metric for: stage 2 sees the teacher's depth through the snippets' camera.
            focal = PreparedSplit(data_dir, "train").median_focal()
            save_model(out_dir / "depth.pt", depth, "dispnet", depth_cfg, {**extra, FOCAL_KEY: focal})
            seg_extra = {**extra, "classes": classes, **({} if train_seg else {"given": seg_record})}
            save_model(out_dir / "seg.pt", seg, "adapnet", seg_cfg, seg_extra)
            finish_state(state_dir_for(out_dir))
        return result
    finally:
        release_state(state_dir_for(out_dir))
        close_runtime(runtime)
