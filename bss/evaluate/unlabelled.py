"""Evaluation without labels (issue 48): what can be measured of an experiment on held-out snippets of its test
video when there is no label and no depth to score against.

- Photometric reprojection error, monodepth2's: per pixel of each snippet's middle frame, the minimum over its two
  neighbours of 0.85 (1 - SSIM) / 2 + 0.15 L1 (SSIM's 3x3 box window: bss.loss_equations.ssim; (1 - SSIM) / 2
  clipped to [0, 1] and both terms averaged over the colour channels, as monodepth2's compute_reprojection_loss),
  the neighbour warped into the middle frame with a depth and a pose (eq. 1, bss.geometry) and sampled bilinearly
  with border padding, as monodepth2 samples, so every pixel is scored; the mean over pixels and snippets.
  Pairs: "sup" the supervised depth with the bootstrapped pose net (the teacher's geometry under stage 2's
  motion), "boot" the bootstrapped depth and pose, "self" the self-supervised ablation's, and "zero" the
  neighbours as they are (zero motion: monodepth2's identity reprojection, the floor a warp must beat).
  Each depth is seen through the held-out camera as stage 2 sees its teacher (bss.train.bootstrap.camera_ratio):
  inverse depth x (the focal length its checkpoint is metric for / the held-out median fx), 1 where none is recorded.
- The share of middle-frame pixels whose class stage 2 changed (supervised vs bootstrapped argmax), overall and per
  class of the supervised net (of the pixels it gives that class, the % the bootstrapped net gives another).
- The bootstrapped pose net's trajectory: each snippet's middle -> next motion T_{c->c+1}, chained over the
  consecutive snippets of a chunk as bss.evaluate.odometry chains windows (T_{k+1->0} = T_{k->0} T_{c->c+1}^-1),
  plotted from above (x, z).

What the code expects of the held-out split (``HELDOUT``, prepared by `source: video`): kind "snippets", 3 frames
per item, images and intrinsics (poses, depth and labels are not read). Snippets in video order, and within a
chunk each one frame after the previous (snippet i+1 is snippet i shifted by one frame of the prepared video), so
that the middle -> next motions are the steps of the camera's path; with another spacing the path keeps its shape,
its steps scaled. The manifest's optional ``CHUNKS_KEY`` ("heldout_chunks": [n_0, n_1, ...], positive integers
summing to the split's count) cuts the split into contiguous chunks (recordings, or stretches cut by dropped
snippets): the first n_0 snippets are chunk 0, the next n_1 chunk 1, ...; one path per chunk. Without it the
split is one chunk.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from bss.data.snippets import MANIFEST, PreparedSplit
from bss.geometry import backproject, bilinear_sample, pose_vec2mat, project
from bss.loss_equations import ssim
from bss.report import figures
from bss.train.supervised import FOCAL_KEY

HELDOUT = "heldout"
CHUNKS_KEY = "heldout_chunks"
SSIM_WEIGHT = 0.85  # monodepth2's alpha: 0.85 SSIM term + 0.15 L1
BATCH = 8  # snippets per forward pass; results do not depend on it (eval mode)
PAIRS = {"sup": ("sup", "boot"), "boot": ("boot", "boot"), "self": ("self", "self")}  # (depth net, pose net)
PAIR_NAMES = {"sup": "supervised depth (stage 1) with the bootstrapped pose net",
              "boot": "bootstrapped depth and pose", "self": "self-supervised-only depth and pose",
              "zero": "no warp: the neighbouring frames as they are (zero motion, monodepth2's identity reprojection)"}
METRICS = {"<pair>_reproj": "mean over middle-frame pixels and snippets of the per-pixel minimum over the two "
                            "neighbours of 0.85 (1 - SSIM) / 2 + 0.15 |I_t - I_t'->t| (monodepth2), in [0, 1] "
                            "intensity units; pairs: " + "; ".join(f"{k}: {v}" for k, v in PAIR_NAMES.items()),
           "changed_share": "% of middle-frame pixels whose class the bootstrapped net gives otherwise than the "
                            "supervised net", "n_heldout": "held-out snippets scored"}


def photometric_error(target: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
    """monodepth2's per-pixel error 0.85 clip((1 - SSIM) / 2, 0, 1) + 0.15 |target - source|, each averaged over
    channels; target, source (B, 3, H, W) in [0, 1] -> (B, 1, H, W)."""
    dssim = ((1.0 - ssim(source, target)) / 2.0).clamp(0.0, 1.0).mean(dim=1, keepdim=True)
    l1 = (target - source).abs().mean(dim=1, keepdim=True)
    return SSIM_WEIGHT * dssim + (1.0 - SSIM_WEIGHT) * l1


def warp_border(source: torch.Tensor, depth: torch.Tensor, T_t2s: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Source frame (B, C, H, W) synthesised in the target's view (eq. 1) from the target's depth (B, 1, H, W),
    T_{t->t'} (B, 4, 4) and K (B, 3, 3), sampled with border padding (projections outside the frame read its edge,
    as monodepth2's grid_sample(padding_mode="border")) -> (B, C, H, W)."""
    coords = project(backproject(depth, torch.linalg.inv(K)), K, T_t2s)
    h, w = source.shape[-2:]
    bounds = torch.tensor([w - 1, h - 1], dtype=coords.dtype, device=coords.device)
    return bilinear_sample(source, torch.minimum(coords.clamp_min(0.0), bounds))


def reprojection_error(frames: torch.Tensor, K: torch.Tensor, depth: torch.Tensor | None = None,
                       poses: torch.Tensor | None = None) -> torch.Tensor:
    """Per-pixel reprojection error of each snippet's middle frame: the minimum over frames 0 and 2 of
    :func:`photometric_error` against the middle frame, each neighbour warped with the middle frame's depth
    (B, 1, H, W) and poses (B, 2, 6) = T_{c->c-1}, T_{c->c+1} (the pose net's output), or taken as it is (zero
    motion) when depth is None. frames: (B, 3, 3, H, W) in [0, 1]; K: (B, 3, 3) -> (B, 1, H, W)."""
    target = frames[:, 1]
    errors = []
    for j, source in ((0, frames[:, 0]), (1, frames[:, 2])):
        if depth is not None:
            source = warp_border(source, depth, pose_vec2mat(poses[:, j]), K)
        errors.append(photometric_error(target, source))
    return torch.minimum(*errors)


def changed_counts(sup: torch.Tensor, boot: torch.Tensor, num_classes: int) -> torch.Tensor:
    """(num_classes, 2) long: per class of `sup`, its pixels and those of them where `boot` differs; sup, boot:
    (B, H, W) class indices in 0..num_classes-1."""
    sup = sup.flatten().long()
    changed = sup[sup != boot.flatten()]
    return torch.stack([torch.bincount(sup, minlength=num_classes), torch.bincount(changed, minlength=num_classes)],
                       dim=1)


def chain_path(to_next: torch.Tensor) -> np.ndarray:
    """Camera positions (N + 1, 3) float64 in the first snippet's middle camera frame, from the motions T_{c->c+1}
    (N, 4, 4) of N consecutive snippets (one frame apart): their middle frames, then the last one's next frame;
    T_{k+1->0} = T_{k->0} T_{c->c+1}^-1."""
    pose = torch.eye(4, dtype=torch.float64)
    path = [pose]
    for step in to_next.double():
        pose = pose @ torch.linalg.inv(step)
        path.append(pose)
    return torch.stack(path)[:, :3, 3].numpy()


def chunk_sizes(manifest: dict, count: int, where) -> list[int]:
    """The snippet counts of the held-out split's chunks (module docstring); [count] without CHUNKS_KEY."""
    chunks = manifest.get(CHUNKS_KEY)
    if chunks is None:
        return [count]
    if (not isinstance(chunks, list) or not chunks
            or any(not isinstance(n, int) or isinstance(n, bool) or n < 1 for n in chunks) or sum(chunks) != count):
        raise ValueError(f"{where}: {CHUNKS_KEY} must be a list of positive integers summing to the {count} "
                         f"snippets of split {HELDOUT!r}; got {chunks!r}")
    return chunks


def camera_scale(meta: Mapping, heldout_fx: float) -> float:
    """The factor on a depth net's inverse depth that shows it through the held-out camera: the focal length (px)
    its checkpoint is metric for (stage 1 and 2 record it) / the held-out median fx; 1 where none is recorded."""
    focal = meta["extra"].get(FOCAL_KEY)
    return float(focal) / heldout_fx if isinstance(focal, (int, float)) and focal > 0 else 1.0


def _depth(net: nn.Module, images: torch.Tensor, scale: float) -> torch.Tensor:
    """Depth (B, 1, H, W) at the images' size: 1 / (scale x DispNet's finest inverse depth), resized bilinearly."""
    depth = 1.0 / (net(images).disps[0].float() * scale)
    if depth.shape[-2:] != images.shape[-2:]:
        depth = F.interpolate(depth, size=images.shape[-2:], mode="bilinear", align_corners=False)
    return depth


def evaluate_heldout(data_dir, depth_nets: Mapping[str, nn.Module], depth_metas: Mapping[str, Mapping],
                     pose_nets: Mapping[str, nn.Module], seg_nets: Mapping[str, nn.Module], classes: tuple[str, ...],
                     device: torch.device, fig_indices: set[int], fig_dir, title: str
                     ) -> tuple[dict[str, float], dict, list[dict]]:
    """(flat metrics, info, figures) of the held-out split of `data_dir` (module docstring); writes
    <fig_dir>/heldout.png (the qualitative grid of the snippets in `fig_indices`) and <fig_dir>/trajectory.png.

    depth_nets, depth_metas: {"sup", "boot"[, "self"]} DispNets and their checkpoint metas; pose_nets: {"boot"[,
    "self"]}; seg_nets: {"sup", "boot"} AdapNet++s segmenting `classes`; all in eval mode on `device`.
    """
    data_dir, fig_dir = Path(data_dir), Path(fig_dir)
    split = PreparedSplit(data_dir, HELDOUT)
    if split.kind != "snippets" or split.frames != 3:
        raise ValueError(f"{data_dir / MANIFEST}: split {HELDOUT!r} must hold 3-frame snippets; it holds "
                         f"{split.kind} of {split.frames} frame(s)")
    chunks = chunk_sizes(split.manifest, len(split), data_dir / MANIFEST)
    fx = split.median_focal()
    scales = {name: camera_scale(meta, fx) for name, meta in depth_metas.items()}
    pairs = {p: (d, q) for p, (d, q) in PAIRS.items() if d in depth_nets and q in pose_nets}
    sums, pixels = dict.fromkeys([*pairs, "zero"], 0.0), 0
    counts = torch.zeros(len(classes), 2, dtype=torch.long)
    to_next, rows = [], {key: [] for key in ("images", "sup", "boot", "sup_depth", "boot_depth")}
    for start in range(0, len(split), BATCH):
        samples = [split[i] for i in range(start, min(start + BATCH, len(split)))]
        frames = torch.from_numpy(np.stack([x.images for x in samples])).permute(0, 1, 4, 2, 3).float().div(255.0)
        frames, middle = frames.to(device), frames[:, 1].to(device)  # (B, 3, 3, H, W), (B, 3, H, W)
        K = torch.from_numpy(np.stack([x.intrinsics for x in samples])).float().to(device)
        depth = {name: _depth(net, middle, scales[name]) for name, net in depth_nets.items()}
        poses = {name: net(frames) for name, net in pose_nets.items()}  # (B, 2, 6) T_{c->c-1}, T_{c->c+1}
        for pair, (d, q) in pairs.items():
            sums[pair] += float(reprojection_error(frames, K, depth[d], poses[q]).double().sum())
        sums["zero"] += float(reprojection_error(frames, K).double().sum())
        pixels += middle.shape[0] * middle.shape[-2] * middle.shape[-1]
        labels = {name: net(middle)[0].argmax(dim=1) for name, net in seg_nets.items()}  # main output
        counts += changed_counts(labels["sup"], labels["boot"], len(classes)).cpu()
        to_next.append(pose_vec2mat(poses["boot"][:, 1]).double().cpu())
        for j, sample in enumerate(samples):
            if start + j in fig_indices:
                rows["images"].append(sample.images[1])
                for name in ("sup", "boot"):
                    rows[name].append(labels[name][j].cpu().numpy())
                    rows[f"{name}_depth"].append(depth[name][j, 0].cpu().numpy())
    metrics = {f"{pair}_reproj": total / pixels for pair, total in sums.items()}
    metrics.update(changed_share=100.0 * float(counts[:, 1].sum()) / float(counts[:, 0].sum()), n_heldout=len(split))
    paths = _paths(torch.cat(to_next), chunks)
    info = {"split": HELDOUT, "snippets": len(split), "chunks": chunks, "pairs": {p: PAIR_NAMES[p] for p in sums},
            "depth_scale": scales, "metrics": METRICS,
            "changed_by_class": {classes[c]: {"pixels": int(n), "changed": 100.0 * int(k) / int(n)}
                                 for c, (n, k) in enumerate(counts.tolist()) if n},
            "trajectory": {"model": "boot", "steps": "each snippet's T_{c->c+1}, chained over the snippets of a chunk",
                           "units": "the bootstrapped depth's, seen through the held-out camera",
                           "chunks": [{"snippets": len(p) - 1, "path_length": float(np.linalg.norm(
                               np.diff(p, axis=0), axis=1).sum())} for p in paths]}}
    grid, plot = fig_dir / "heldout.png", fig_dir / "trajectory.png"
    figures.heldout_grid(rows["images"], rows["sup"], rows["boot"], rows["sup_depth"], rows["boot_depth"], classes,
                         figures.palette_of(classes), grid, f"{title}: held-out snippets' middle frames")
    figures.trajectory_plot(paths, [f"chunk {k} ({len(p)} frames)" for k, p in enumerate(paths)], plot,
                            f"{title}: the bootstrapped pose net's path over\nthe held-out video, seen from above")
    return metrics, info, [
        {"path": str(grid), "caption": "held-out input | supervised | bootstrapped | class changed by stage 2 | "
                                       "supervised depth | bootstrapped depth (inverse)"},
        {"path": str(plot), "caption": "the bootstrapped pose net's trajectory over the held-out video (x-z, "
                                       "from above), one line per chunk"}]


def _paths(to_next: torch.Tensor, chunks: list[int]) -> list[np.ndarray]:
    """One path (chain_path) per chunk of the split's motions (N, 4, 4), chunks: their snippet counts."""
    bounds = np.cumsum([0] + chunks)
    return [chain_path(to_next[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
