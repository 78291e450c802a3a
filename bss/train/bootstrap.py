"""Stage 2, bootstrapped self-supervised training (paper §III-C/D), its frozen teacher, and the
self-supervised-only ablation (Table III).

- Student: depth and segmentation networks start from the supervised weights; the ego-motion network starts
  fresh. All three train together on unlabeled 3-frame snippets with the seven losses of
  `bss.losses.snippet_loss` (L_sc's geometry is detached inside the loss, so it trains segmentation only).
- AdapNet++ dropout is off (§III-D); the student's BatchNorm layers follow `bootstrap.batchnorm`
  (:func:`set_student_batchnorm`): the supervised running statistics (`frozen`) or, as the paper's AdapNet++
  training graph, the batch's statistics with running averages for evaluation (`batch`); DispNet and the pose
  net have no normalisation layers.
- Teacher: copies of the supervised networks, frozen (eval mode: running BatchNorm statistics, no dropout;
  requires_grad off; run under torch.no_grad). Its predictions are computed on the fly, not precomputed:
  the snippets are randomly scaled and cropped anew every epoch (seeded by (seed, epoch, index)), the priors
  compare student and teacher on the *same* augmented crop, and a network is not equivariant to scaling and
  cropping, so predictions on the unaugmented frames cannot be reused exactly. Precomputing every (epoch,
  index) crop would cost the same forward passes plus storage.
- Ablation (`selfsup`): depth + ego-motion from scratch, no segmentation and no teacher: only L_pho, L_SSIM,
  L_sm and L_om (snippet_loss skips the rest when probs / teacher outputs are None).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from bss.config import (BATCHNORM_MODES, SELFSUP_TERMS, BootstrapConfig, LossWeights, ModelsConfig, NetConfig,
                        PoseScheduleConfig, ScheduleConfig)
from bss.data.classes import family
from bss.data.snippets import (MANIFEST, STATISTICS_SNIPPETS, FrameMaps, PreparedSplit, SnippetDataset, read_manifest,
                               snippet_frame_batches)
from bss.fused_losses import pixel_loss_path
from bss.io import read_json
from bss.losses import SnippetTerms, snippet_loss, view_synthesis_terms
from bss.nets import build_model, load_model, reestimate_batchnorm, save_model, to_device
from bss.train.supervised import FOCAL_KEY
from bss.train.loop import (TrainResult, claim_state, close_runtime, config_fingerprint, file_record, file_sha256,
                            finish_state, init_runtime, release_state, run_record, state_dir_for, train, write_json)
from bss.train.runtime import autocast, in_fp32

TEACHER_FILES = {"depth": "teacher_depth.pt", "seg": "teacher_seg.pt"}
STUDENT_FILES = {"depth": "depth.pt", "seg": "seg.pt"}
TEACHER_JSON = "teacher.json"
# The width the paper trained at on each dataset's video (§IV: 768x384 ScanNet and Cityscapes, 416x128 KITTI),
# the resolution its smoothness weights were chosen at (smoothness_at_resolution).
PAPER_WIDTH = {"cs": 768, "k": 416, "sn": 768, "sun": 768}


def smoothness_at_resolution(weights: LossWeights, data_dir: str | Path) -> tuple[LossWeights, float]:
    """`weights` with L_sm's weight scaled by W / W_paper, W the prepared snippets' width; returns the scale too.

    Eq. 5 sums finite differences of the inverse depth, and a smooth depth ramp that spans the image changes by
    1/W per pixel, so at a sixth of the paper's width the same weight makes smoothness six times stronger
    against the photometric terms, which do not depend on the resolution. Unscaled, the paper's cs2cs weight
    0.07 at 128 px flattened the student's depth (AbsRel 0.128 -> 0.337, docs/training.md "Scales").
    A dataset at the paper's width keeps the paper's weight; a dataset of another name is scaled as the paper dataset
    whose conventions it follows (bss.data.classes.family: a user's video as KITTI's 416 px unless options.like).
    """
    manifest = read_manifest(data_dir)
    kind, (_, width) = family(manifest), manifest["resolution"]
    if kind not in PAPER_WIDTH:
        raise ValueError(f"{Path(data_dir) / MANIFEST}: dataset {manifest['dataset']!r} follows {kind!r}, which has "
                         f"no paper resolution; expected one of {sorted(PAPER_WIDTH)}")
    scale = width / PAPER_WIDTH[kind]
    return dataclasses.replace(weights, smoothness=weights.smoothness * scale), scale


def freeze(model: nn.Module) -> nn.Module:
    """Make `model` a teacher in place: eval mode (running BN statistics, no dropout), no gradients."""
    model.eval()
    if hasattr(model, "set_dropout"):
        model.set_dropout(False)
    return model.requires_grad_(False)


def teacher_record(checkpoint_dir: Path) -> dict[str, Any]:
    """teacher.json's content: the source checkpoints with their sha256, and how the teacher is used."""
    return {
        "source": {name: file_record(checkpoint_dir / file) for name, file in STUDENT_FILES.items()},
        "mode": "eval", "dropout": False, "requires_grad": False,
        "predictions": "computed on the fly under torch.no_grad on each augmented batch (not precomputed: "
                       "augmentation is random per epoch and the networks are not scale/crop equivariant)",
    }


def check_teacher_source(teacher_dir: Path, init_dir: Path) -> None:
    """Raise ValueError unless the student's init checkpoints are the ones the teacher was frozen from."""
    path = teacher_dir / TEACHER_JSON
    if not path.is_file():
        raise ValueError(f"{path}: missing; --teacher must be a freeze stage's output (stages/freeze.py)")
    source = json.loads(path.read_text())["source"]
    for name, file in STUDENT_FILES.items():
        got = file_sha256(init_dir / file)
        if got != source[name]["sha256"]:
            raise ValueError(f"{init_dir / file} (sha256 {got[:12]}) is not the checkpoint the teacher in "
                             f"{teacher_dir} was frozen from ({source[name]['path']}, sha256 "
                             f"{source[name]['sha256'][:12]}); pass the matching --init and --teacher")


def _per_frame(x: torch.Tensor, b: int) -> torch.Tensor:
    """(B*3, ...) -> (B, 3, ...)."""
    return x.unflatten(0, (b, 3))


def predict(depth_net: nn.Module, seg_net: nn.Module | None, frames: torch.Tensor):
    """Depth, outlier mask and (optionally) softmax of every frame, one batched forward per network.

    frames: (B, 3, 3, H, W) -> disp, mask: lists over 4 scales of (B, 3, 1, Hs, Ws); probs: list over 3 seg
    scales of (B, 3, C, Hs, Ws), or None without `seg_net`; float32 in any precision (bss.nets).
    """
    b = frames.shape[0]
    flat = frames.flatten(0, 1)  # one call per network: DDP expects one forward per backward
    out = depth_net(flat)
    disp = [_per_frame(d, b) for d in out.disps]
    mask = [_per_frame(m, b) for m in out.masks]
    probs = None if seg_net is None else [_per_frame(torch.softmax(z, dim=1), b) for z in seg_net(flat)]
    return disp, mask, probs


def teacher_focal(meta: Mapping[str, Any], path: Path) -> float:
    """The focal length (pixels) the teacher's depth is metric for, from its checkpoint's extra."""
    focal = meta["extra"].get(FOCAL_KEY)
    if not isinstance(focal, (int, float)) or focal <= 0:
        raise ValueError(f"{path}: no {FOCAL_KEY!r} (the supervised training frames' focal length, written by "
                         f"stages/supervise.py since the teacher is seen through the snippets' camera); "
                         f"found extra keys {sorted(meta['extra'])}; rerun supervise and freeze")
    return float(focal)


def camera_ratio(teacher_focal: float, data_dir: Path) -> float:
    """focal_px of the teacher / the median fx of the snippets: the factor on the teacher's inverse depth that
    shows it through the snippets' camera (1 for the same camera).

    A net that learned depth from one camera reads an object's size in pixels; through a lens of focal length
    f' the same object looks f'/f as large, so the net's depth is f/f' times the truth. The snippets' own fx
    is used, not each augmented batch's: stage 1 trains with the scale-and-crop augmentation on unchanged
    depth labels, so the teacher already ignores that zoom (scaling by the batch's zoomed fx moved sn2sn's
    scale from 0.94 to 0.88, the mean zoom). Measured: the cs teacher's scale on k (fx 114 px vs 83 px) is 1.47.
    """
    return teacher_focal / PreparedSplit(data_dir, "snippets").median_focal()


@dataclass
class BootstrapLoss:
    """The training loop's loss for stage 2 (teachers given) or the ablation (no seg net, no teachers).

    nets: {"depth", "pose"[, "seg"]}; batch: SnippetDataset items of 3-frame snippets, images (B, 3, 3, H, W)
    and K (B, 3, 3). Returns snippet_loss's (total, terms) with `weights` (a LossWeights), the terms joined by
    the untrained :data:`bss.losses.RECON_TERMS`. `at_input_resolution`: where eqs. 2-4 of each scale run
    (bss.losses, module docstring): True for a student that starts from the teacher, False from scratch.
    """

    weights: Any
    teacher_depth: nn.Module | None = None
    teacher_seg: nn.Module | None = None
    at_input_resolution: bool = True
    teacher_scale: float = 1.0  # factor on the teacher's inverse depth (camera_ratio)

    def __call__(self, nets: Mapping[str, nn.Module], batch: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        frames = batch["images"]
        if frames.dim() != 5 or frames.shape[1:3] != (3, 3):
            raise ValueError(f"images: expected 3-frame snippets (B, 3, 3, H, W), got {tuple(frames.shape)}")
        disp, mask, probs = predict(nets["depth"], nets.get("seg"), frames)
        teacher_disp = teacher_probs = None
        if self.teacher_depth is not None:
            with torch.no_grad():
                teacher_disp, _, teacher_probs = predict(self.teacher_depth, self.teacher_seg, frames)
                teacher_disp = [d * self.teacher_scale for d in teacher_disp]
        poses = nets["pose"](frames)
        with in_fp32(frames.device):  # the geometry and losses in float32, as the networks' outputs are
            terms = SnippetTerms(images=frames, K=batch["K"], disp=disp, mask=mask, poses=poses,
                                 probs=probs, teacher_disp=teacher_disp, teacher_probs=teacher_probs)
            return snippet_loss(terms, self.weights, self.at_input_resolution, diagnostics=True)


@dataclass
class PoseWarmupLoss:
    """Pose warm-up before the joint stage 2: L_pho + L_SSIM (eqs. 2-3) through the frozen teacher's finest
    inverse depth, the outlier mask fixed at 1, so that only the fresh ego-motion net learns.

    Why: the paper is silent on how the pose net starts. From random initialisation its translations stay
    near 0 for hundreds of steps, and with no motion the warp does not depend on depth, so the joint stage
    only smooths the student's depth toward a constant (measured on cs2k: AbsRel 0.31 -> 0.45). With the
    teacher's metric depth the photometric error alone pins down metric motion.
    The teacher's depth comes with the batch (`teacher_disp`, :func:`teacher_disparity`: computed once per
    unaugmented frame, then zoomed, cropped and mirrored with it), at its finest scale only: the coarser scales
    are a depth net's training device, and with the depth frozen they add cost and no information.
    nets: {"pose"}; batch as BootstrapLoss plus teacher_disp (B, 3, 1, H, W). Returns (total, {"photometric",
    "ssim", "recon_error", "recon_identity"}).
    """

    weights: Any

    def __call__(self, nets: Mapping[str, nn.Module], batch: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        frames, disp = batch["images"], batch["teacher_disp"]
        poses = nets["pose"](frames)
        with in_fp32(frames.device):  # as BootstrapLoss
            terms = view_synthesis_terms(SnippetTerms(images=frames, K=batch["K"], disp=[disp],
                                                      mask=[torch.ones_like(disp)], poses=poses), diagnostics=True)
            return self.weights.photometric * terms["photometric"] + self.weights.ssim * terms["ssim"], terms


def teacher_disparity(teacher_depth: nn.Module, data_dir: Path, teacher_scale: float, path: Path, runtime,
                      batch_snippets: int = 16) -> FrameMaps:
    """The frozen teacher's finest inverse depth x `teacher_scale` of every frame of the unaugmented "snippets"
    split of `data_dir`, written to `path` (a float16 (N, 3, H, W) file, :class:`bss.data.snippets.FrameMaps`).

    One forward per frame for the whole warm-up instead of one per frame and step; the warm-up's augmentation
    then moves the maps with the frames. Each process of a torchrun job computes its own file.
    """
    frames = SnippetDataset(data_dir, "snippets")
    n, (h, w) = len(frames), (frames.height, frames.width)

    def fill(out: np.ndarray) -> None:
        with torch.no_grad(), autocast(runtime):
            for start in range(0, n, batch_snippets):
                stop = min(start + batch_snippets, n)
                images = torch.stack([frames[i]["images"] for i in range(start, stop)]).to(runtime.device)
                disp = predict(teacher_depth, None, images)[0][0] * teacher_scale  # (b, 3, 1, H, W)
                out[start:stop] = disp[:, :, 0].float().cpu().numpy()

    return FrameMaps(path, (n, 3, h, w)).write(fill)


# torch's momentum of the running averages in `batch` mode: AdapNet++'s network_base.batch_norm uses TF's
# moving-average decay 0.99, i.e. running = 0.99 running + 0.01 batch.
BATCH_STATISTICS_MOMENTUM = 0.01


def freeze_batchnorm_statistics(net: nn.Module) -> None:
    """Normalise with the supervised stage's running statistics while the affine parameters keep training.

    The usual way to fine-tune a BatchNorm network on small batches (4 snippets here); it also makes the
    student equal its teacher at step 0, so that the prior losses start at 0 (with batch statistics they
    started near 0.5 per pixel on the default run, an offset the semantic prior then fought).
    """
    for module in net.modules():
        if isinstance(module, nn.modules.batchnorm._BatchNorm):
            module.eval()


def set_student_batchnorm(net: nn.Module, mode: str) -> None:
    """The student's BatchNorm for `bootstrap.batchnorm` before the joint phase: `frozen` and `reestimate`
    (:func:`freeze_batchnorm_statistics`; for `reestimate` the caller first re-estimates them on the video,
    `bss.nets.reestimate_batchnorm`) or
    `batch`: training mode, each step normalising with its batch's statistics (all frames of the batch's
    snippets, on each process its own batch; DDP's broadcast_buffers keeps rank 0's running averages on
    every rank) while the running averages move at BATCH_STATISTICS_MOMENTUM toward the video's statistics;
    evaluation and the saved checkpoint use those averages. The prior losses then start above 0."""
    if mode not in BATCHNORM_MODES:
        raise ValueError(f"batchnorm: expected one of {list(BATCHNORM_MODES)}, got {mode!r}")
    if mode in ("frozen", "reestimate"):
        freeze_batchnorm_statistics(net)
        return
    for module in net.modules():
        if isinstance(module, nn.modules.batchnorm._BatchNorm):
            module.train()
            module.momentum = BATCH_STATISTICS_MOMENTUM


def freeze_checkpoint(checkpoint_dir: str | Path, out_dir: str | Path, dataset: str) -> dict[str, Any]:
    """Stage freeze_<dataset>: the supervised checkpoint as the teacher (weights only) + teacher.json.

    Writes <out>/teacher_depth.pt, <out>/teacher_seg.pt (bss.nets checkpoints) and <out>/teacher.json (the
    sha256 of each source checkpoint, eval mode, dropout off); returns the teacher.json record.
    """
    checkpoint_dir, out_dir = Path(checkpoint_dir), Path(out_dir)
    record = {"dataset": dataset, **teacher_record(checkpoint_dir)}
    for name, arch in (("depth", "dispnet"), ("seg", "adapnet")):
        model, meta = load_model(checkpoint_dir / STUDENT_FILES[name], arch)
        trained_on = meta["extra"].get("dataset")
        if trained_on is not None and trained_on != dataset:
            raise ValueError(f"{checkpoint_dir / STUDENT_FILES[name]}: trained on {trained_on!r}, not on "
                             f"{dataset!r}; pass --checkpoint models/supervise_{dataset}")
        extra = {**meta["extra"], "teacher_of": record["source"][name]}
        # Weights only: eval mode and frozen gradients are not part of a state dict; run_bootstrap applies
        # `freeze` to the teacher it loads, as teacher.json records.
        save_model(out_dir / TEACHER_FILES[name], model, arch, meta["cfg"], extra)
    write_json(out_dir / TEACHER_JSON, record)
    return record


def _schedule_kwargs(schedule: PoseScheduleConfig) -> dict[str, Any]:
    return {"steps": schedule.steps, "batch_size": schedule.batch_size,
            "checkpoint_every": schedule.checkpoint_every, "log_every": schedule.log_every,
            "workers": schedule.workers, "lr_drop_at": schedule.lr_drop_at}


def warm_up_pose(pose: nn.Module, teacher_depth: nn.Module, data_dir: Path, *, schedule: BootstrapConfig,
                 weights: LossWeights, teacher_scale: float, seed: int, state_dir: Path, live_dir: Path | None,
                 runtime, config: Mapping, desc: str, progress: bool) -> TrainResult:
    """Train the fresh pose net alone for `schedule.pose_warmup_steps` steps at `schedule.pose_lr` with
    :class:`PoseWarmupLoss`, resumable like any stage (state in `<state_dir>/pose_warmup`), on the snippets with
    the teacher's inverse depth (:func:`teacher_disparity`, kept in `<state_dir>`).

    Its data order is seeded apart from the joint stage's (seed + 1), so the two phases do not start alike.
    """
    maps = teacher_disparity(teacher_depth, data_dir, teacher_scale,
                             state_dir / f"teacher_disp.rank{runtime.rank}.npy", runtime)
    data = _snippets(data_dir, schedule, seed, teacher_disp=maps)
    return train({"pose": pose}, PoseWarmupLoss(weights), data,
                 **{**_schedule_kwargs(schedule), "steps": schedule.pose_warmup_steps}, lr=schedule.pose_lr,
                 seed=seed + 1, state_dir=state_dir / "pose_warmup", live_dir=live_dir, runtime=runtime,
                 fingerprint=config_fingerprint({**config, "phase": "pose_warmup"}), desc=f"{desc} pose warm-up",
                 progress=progress)


def _snippets(data_dir: Path, schedule: PoseScheduleConfig, seed: int, teacher_disp: FrameMaps | None = None
              ) -> SnippetDataset:
    data = SnippetDataset(data_dir, "snippets", augment=True, scale_max=schedule.scale_max, seed=seed,
                          flip=schedule.flip, teacher_disp=teacher_disp)
    frames = data[0]["images"].shape[0]
    if frames != 3:
        raise ValueError(f"{data_dir}: split 'snippets' holds {frames}-frame snippets; this stage needs 3")
    return data


def _common_config(stage: str, exp: str, data_dir: Path, schedule: ScheduleConfig, weights: LossWeights,
                   seed: int, world_size: int) -> dict[str, Any]:
    return {"stage": stage, "experiment": exp, "data": str(data_dir),
            "data_manifest_sha256": file_sha256(data_dir / MANIFEST), "camera": read_manifest(data_dir).get("camera"),
            "weights": weights.as_dict(),
            "schedule": dataclasses.asdict(schedule), "seed": seed, "world_size": world_size,
            "optimizer": "Adam"}


def run_bootstrap(*, exp: str, data_dir: str | Path, init_dir: str | Path, teacher_dir: str | Path,
                  out_dir: str | Path, live_dir: str | Path | None, schedule: BootstrapConfig,
                  models: ModelsConfig, weights: LossWeights, seed: int, device: str = "auto",
                  precision: str = "auto", progress: bool = True) -> TrainResult:
    """Stage bootstrap_<exp>: student from `init_dir`, teacher from `teacher_dir`, fresh pose net, trained on
    the "snippets" split of `data_dir` with all seven losses weighted by `weights` (paper §III-C/D).

    The fresh pose net first trains alone for `schedule.pose_warmup_steps` (:class:`PoseWarmupLoss`), then all
    three train together, the pose net at its own rate `schedule.pose_lr`, depth and segmentation at
    `schedule.lr`.

    Writes <out>/depth.pt, seg.pt, pose.pt, config.json (resume state in <out>.state/ until the run completes); dvclive curves under `live_dir`.
    """
    data_dir, init_dir, teacher_dir, out_dir = map(Path, (data_dir, init_dir, teacher_dir, out_dir))
    check_teacher_source(teacher_dir, init_dir)
    # The student keeps the supervised net's classes (sun2sn: all 37 SUN RGB-D classes), as stage 1 recorded them.
    num_classes = len(read_json(init_dir / "config.json", "supervised stage config")["classes"])
    depth_cfg = {"width": models.dispnet.width}
    seg_cfg = {"num_classes": num_classes, "width": models.adapnet.width, "dropout": models.adapnet.dropout,
               "variant": models.adapnet.variant}
    pose_cfg = {"width": models.posenet.width, "output_scale": models.posenet.output_scale}
    depth, _ = load_model(init_dir / STUDENT_FILES["depth"], "dispnet", depth_cfg)
    seg, seg_meta = load_model(init_dir / STUDENT_FILES["seg"], "adapnet", seg_cfg)
    teacher_depth, teacher_meta = load_model(teacher_dir / TEACHER_FILES["depth"], "dispnet", depth_cfg)
    freeze(teacher_depth)
    focal = teacher_focal(teacher_meta, teacher_dir / TEACHER_FILES["depth"])
    teacher_scale = camera_ratio(focal, data_dir)
    teacher_seg = freeze(load_model(teacher_dir / TEACHER_FILES["seg"], "adapnet", seg_cfg)[0])
    seg.train()
    seg.set_dropout(False)  # paper §III-D: S must be at its best inside L_sc
    set_student_batchnorm(seg, schedule.batchnorm)
    data = _snippets(data_dir, schedule, seed)
    weights, smoothness_scale = smoothness_at_resolution(weights, data_dir)
    runtime = init_runtime(device, precision)
    try:
        claim_state(state_dir_for(out_dir), runtime)  # the only run that uses it, or a clear error
        if schedule.batchnorm == "reestimate":  # teacher and student alike: the priors start at 0
            for net in (teacher_seg, seg):
                to_device(net, runtime.device)
                reestimate_batchnorm(net, snippet_frame_batches(data_dir), runtime.device)
        torch.manual_seed(seed)
        pose = build_model("posenet", **pose_cfg)
        to_device(teacher_depth, runtime.device)
        to_device(teacher_seg, runtime.device)
        config = {
            **_common_config(f"bootstrap_{exp}", exp, data_dir, schedule, weights, seed, runtime.world_size),
            "models": {"dispnet": depth_cfg, "adapnet": seg_cfg, "posenet": pose_cfg},
            "init": {name: file_record(init_dir / f) for name, f in STUDENT_FILES.items()},
            "teacher": json.loads((teacher_dir / TEACHER_JSON).read_text()),
            "dropout": "off in the student (AdapNet++ set_dropout(False))",
            "batchnorm": {"frozen": "student normalises with the supervised running statistics; affine parameters "
                                    "train",
                          "batch": f"student normalises with each batch's statistics; running averages at momentum "
                                   f"{BATCH_STATISTICS_MOMENTUM} for evaluation; affine parameters train",
                          "reestimate": f"student's running statistics re-estimated on the frames of "
                                        f"{STATISTICS_SNIPPETS} evenly spaced snippets before the joint phase "
                                        f"(AdaBN), then frozen; affine parameters train",
                          }[schedule.batchnorm],
            "smoothness_scale": smoothness_scale,
            "consistency_losses_at": "input resolution",
            "consistency_losses_by": pixel_loss_path(runtime.device),
            "teacher_focal_px": focal,
            "teacher_scale": teacher_scale,
            "teacher_depth": "inverse depth x teacher_scale = teacher_focal_px / the snippets' fx (camera_ratio)",
        }
        if runtime.is_main:
            write_json(out_dir / "config.json", {**config, **run_record(runtime, schedule.workers)})
        state_dir = state_dir_for(out_dir)
        if schedule.pose_warmup_steps:
            warm_up_pose(pose, teacher_depth, data_dir, schedule=schedule, weights=weights, teacher_scale=teacher_scale,
                         seed=seed, state_dir=state_dir,
                         live_dir=None if live_dir is None else Path(live_dir) / "pose_warmup", runtime=runtime,
                         config=config, desc=f"bootstrap_{exp}", progress=progress)
        lrs = {"depth": schedule.lr, "seg": schedule.lr, "pose": schedule.pose_lr}
        loss = BootstrapLoss(weights, teacher_depth, teacher_seg, teacher_scale=teacher_scale)
        result = train({"depth": depth, "seg": seg, "pose": pose}, loss, data, **_schedule_kwargs(schedule), lr=lrs,
                       seed=seed, state_dir=state_dir, live_dir=live_dir, runtime=runtime,
                       fingerprint=config_fingerprint(config), desc=f"bootstrap_{exp}", progress=progress)
        if runtime.is_main:
            extra = {"stage": f"bootstrap_{exp}", "experiment": exp, "steps": schedule.steps}
            # the student's depth is metric for the snippets' camera (its prior was seen through it), which
            # makes it a teacher of a next round like any supervised depth.pt
            save_model(out_dir / "depth.pt", depth, "dispnet", depth_cfg,
                       {**extra, FOCAL_KEY: PreparedSplit(data_dir, "snippets").median_focal()})
            save_model(out_dir / "seg.pt", seg, "adapnet", seg_cfg,
                       {**extra, "classes": seg_meta["extra"].get("classes")})
            save_model(out_dir / "pose.pt", pose, "posenet", pose_cfg, extra)
            finish_state(state_dir_for(out_dir))
        return result
    finally:
        release_state(state_dir_for(out_dir))
        close_runtime(runtime)


def run_selfsup(*, exp: str, data_dir: str | Path, out_dir: str | Path, live_dir: str | Path | None,
                schedule: PoseScheduleConfig, dispnet: NetConfig, posenet: NetConfig, weights: LossWeights,
                seed: int, device: str = "auto", precision: str = "auto", progress: bool = True) -> TrainResult:
    """Stage selfsup_<ds> (Table III ablation): depth + pose from scratch on the "snippets" split with
    L_pho, L_SSIM, L_sm, L_om only (no segmentation, no teacher: snippet_loss computes no other term),
    `schedule` and `weights` being the bootstrapped run's (Params.resolved_weights(exp, only=SELFSUP_TERMS)).

    Writes <out>/depth.pt, pose.pt, config.json (resume state in <out>.state/ until the run completes); dvclive curves under `live_dir`.
    """
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    data = _snippets(data_dir, schedule, seed)
    name = f"selfsup_{read_manifest(data_dir)['dataset']}"
    weights, smoothness_scale = smoothness_at_resolution(weights, data_dir)
    runtime = init_runtime(device, precision)
    try:
        claim_state(state_dir_for(out_dir), runtime)  # the only run that uses it, or a clear error
        torch.manual_seed(seed)
        depth_cfg = {"width": dispnet.width}
        pose_cfg = {"width": posenet.width, "output_scale": posenet.output_scale}
        depth = build_model("dispnet", **depth_cfg, init=dispnet.init)
        pose = build_model("posenet", **pose_cfg)
        config = {
            **_common_config(name, exp, data_dir, schedule, weights, seed, runtime.world_size),
            "models": {"dispnet": depth_cfg, "posenet": pose_cfg},
            "init": {"dispnet": file_record(dispnet.init)},
            "smoothness_scale": smoothness_scale,
            "consistency_losses_at": "each scale's size",
            "consistency_losses_by": pixel_loss_path(runtime.device),
        }
        if runtime.is_main:
            write_json(out_dir / "config.json", {**config, **run_record(runtime, schedule.workers)})
        loss = BootstrapLoss(weights, at_input_resolution=False)  # from scratch (bss.losses, module docstring)
        result = train({"depth": depth, "pose": pose}, loss, data, **_schedule_kwargs(schedule),
                       lr={"depth": schedule.lr, "pose": schedule.pose_lr}, seed=seed,
                       state_dir=state_dir_for(out_dir), live_dir=live_dir, runtime=runtime,
                       fingerprint=config_fingerprint(config), desc=name, progress=progress)
        if runtime.is_main:
            extra = {"stage": name, "experiment": exp, "steps": schedule.steps}
            save_model(out_dir / "depth.pt", depth, "dispnet", depth_cfg, extra)
            save_model(out_dir / "pose.pt", pose, "posenet", pose_cfg, extra)
            finish_state(state_dir_for(out_dir))
        return result
    finally:
        release_state(state_dir_for(out_dir))
        close_runtime(runtime)
