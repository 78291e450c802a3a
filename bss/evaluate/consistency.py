"""Can semantic consistency teach? A diagnostic of the frozen teacher's labels across the frames of a snippet.

L_sc (paper §III-C, eq. 4) pulls the segmentation of frame t towards the warped segmentation of its
neighbour t'. Where the two agree it adds nothing; it can only raise mean IoU if, where the teacher's label
of the target and the teacher's label of the warped neighbour DISAGREE, the neighbour is right more often
than the target. This module measures exactly that, with the true geometry (ground-truth depth and poses),
so that nothing but the teacher and the snippet spacing decides the answer:

for each directed pair of adjacent frames (t1<-t2, t2<-t1, t2<-t3, t3<-t2 in a 3-frame snippet) the
neighbour's teacher labels are warped into the target (eq. 1, nearest-neighbour sampling: labels are not
interpolated); on the pixels that are valid (projection inside the neighbour, V of bss.geometry, and a known
depth) and labelled in the target's ground truth it counts where the two teacher labels disagree, and among
those, where the target's label is right and where the warped neighbour's is. Also counted: the image motion
of those pixels (|p' - p| in pixels), and where the warped neighbour's ground-truth label differs from the
target's (the warp's own error: occlusions, moving objects, sampling), which bounds how right a warped
label can be.

Summed over both directions of every pair, the target-vs-neighbour comparison is symmetric for true
correspondences: one (p in t, p' in t') whose labels disagree is counted once with t as target and once with
t' as target, so it adds to "target right" and "neighbour right" alike whoever is right. Where the warp itself
is wrong (the target's surface hidden in the neighbour, moving objects, rounding) the neighbour's label belongs
to another surface, so those pixels count for the target: the directed gain is <= 0 up to noise, and falls
as the spacing (and with it the warp error) grows.
L_sc is symmetric too (both frames' segmentations receive its gradient), so by itself it moves disagreeing
labels towards each other, not towards the truth. What is not symmetric is the VOTE of a middle frame: it has
a neighbour on each side, and where both warped neighbours agree with each other but not with it, L_sc pulls
it twice towards their label and each of them once towards its own. The vote counts measure that: on middle
frames' labelled pixels valid in both warps, how often the two neighbours outvote the target, and among those,
how often the neighbours' label is right and how often the target's is. The middle frames' labels with every
outvoted pixel relabelled to its neighbours' (`voted`) bound what the votes could give: the evaluator scores
them beside the teacher's own (mean IoU), i.e. what L_sc would add if it obeyed every vote and nothing else.

No outlier mask: this is what L_sc sees with O = 1. Depth 0 means "no measurement" (pixel not counted);
depth +inf means "at infinity" (the sky), warped by the rotation alone.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from bss.data.classes import VOID
from bss.data.snippets import PreparedSplit, read_manifest
from bss.evaluate.segmentation import SegmentationMeter, iou_from_confusion, pair_counts
from bss.geometry import backproject, invert_pose, project, valid_mask

# Motion histogram bin, in pixels: quantiles are read at bin centres, so they are exact to half of it.
MOTION_BIN = 1.0 / 16


def adjacent_pairs(frames: int) -> list[tuple[int, int]]:
    """(target, neighbour) index pairs: each frame with each adjacent frame, in both directions."""
    pairs = []
    for t in range(frames - 1):
        pairs += [(t, t + 1), (t + 1, t)]
    return pairs


@dataclass
class SnippetCounts:
    """Pixel counts of one snippet (see the module docstring), summed over its directed pairs.

    labelled: valid target pixels with a ground-truth label; disagree: those where target and warped neighbour
    teacher labels differ; target_right, neighbour_right: the disagreeing pixels where the target's / the
    warped neighbour's teacher label equals the ground truth; warp_checked: labelled pixels whose warped
    neighbour ground truth is labelled too; warp_wrong: those where it differs from the target's ground truth;
    vote_pixels: labelled pixels of middle frames valid in both neighbours' warps; outvoted: those where both
    warped neighbours' teacher labels agree with each other and not with the target's; vote_target_right,
    vote_neighbours_right: the outvoted pixels where the target's / the neighbours' label is right;
    motion: (labelled,) float image motion in pixels of every labelled pixel; voted: (T-2, H, W) the middle
    frames' teacher labels with each outvoted pixel taking its neighbours' label.
    """

    labelled: int
    disagree: int
    target_right: int
    neighbour_right: int
    warp_checked: int
    warp_wrong: int
    vote_pixels: int
    outvoted: int
    vote_target_right: int
    vote_neighbours_right: int
    motion: torch.Tensor
    voted: torch.Tensor


def _check(name: str, t: torch.Tensor, shape: tuple, expected: str) -> None:
    if not isinstance(t, torch.Tensor) or t.ndim != len(shape) or any(
            s is not None and s != d for s, d in zip(shape, t.shape)):
        got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
        raise ValueError(f"{name}: expected a tensor of shape {expected}, got {got}")


def snippet_consistency(depth: torch.Tensor, poses: torch.Tensor, K: torch.Tensor, gt: torch.Tensor,
                        teacher: torch.Tensor) -> SnippetCounts:
    """Counts of teacher disagreement between the adjacent frames of one snippet, warped with true geometry.

    Args:
        depth: (T, H, W) float metres; 0 = no measurement, +inf = at infinity.
        poses: (T, 4, 4) camera-to-world.
        K: (3, 3) intrinsics for (H, W).
        gt: (T, H, W) integer ground-truth labels, VOID (255) where not labelled.
        teacher: (T, H, W) integer teacher labels, in the same class indices as gt.
    Returns:
        SnippetCounts summed over adjacent_pairs(T) (votes: over frames 1..T-2).
    """
    _check("depth", depth, (None, None, None), "(T, H, W)")
    frames, h, w = depth.shape
    if frames < 2:
        raise ValueError(f"depth: a snippet needs at least 2 frames, got {frames}")
    _check("poses", poses, (frames, 4, 4), f"({frames}, 4, 4)")
    _check("K", K, (3, 3), "(3, 3)")
    _check("gt", gt, (frames, h, w), f"({frames}, {h}, {w})")
    _check("teacher", teacher, (frames, h, w), f"({frames}, {h}, {w})")
    if bool((depth < 0).any() | depth.isnan().any()):
        raise ValueError("depth: expected metres >= 0 (0 = no measurement) or +inf, got negative or NaN values")
    pairs = adjacent_pairs(frames)
    tgt = torch.tensor([t for t, _ in pairs], device=depth.device)
    src = torch.tensor([s for _, s in pairs], device=depth.device)
    dtype = torch.float64  # metres far away and sub-pixel motion: float32 would blur the motion quantiles
    poses, K = poses.to(dtype), K.to(dtype)
    T_t2s = invert_pose(poses[src]) @ poses[tgt]  # camera t -> world -> camera t'
    Kb = K.expand(len(pairs), 3, 3)
    d = depth[tgt].to(dtype).unsqueeze(1)  # (P, 1, H, W)
    at_infinity = torch.isinf(d)
    rays = backproject(torch.where(at_infinity, torch.ones_like(d), d), torch.linalg.inv(Kb))
    coords = project(rays, Kb, T_t2s)  # (P, H, W, 2)
    rotation = T_t2s.clone()
    rotation[:, :3, 3] = 0  # a point at infinity moves with the camera's rotation only
    coords = torch.where(at_infinity.squeeze(1).unsqueeze(-1), project(rays, Kb, rotation), coords)
    valid = (valid_mask(coords, h, w)[:, 0] > 0) & (d[:, 0] > 0)
    # nearest neighbour: V keeps p' within BORDER_TOL of the pixel-centre rectangle, so rounding stays inside
    x = coords[..., 0].round().clamp(0, w - 1).long()
    y = coords[..., 1].round().clamp(0, h - 1).long()
    flat = (y * w + x).flatten(1)  # (P, HW)

    def warp(labels):  # (T, H, W) -> each pair's neighbour labels at the target's pixels, (P, H, W)
        return labels[src].flatten(1).gather(1, flat).view(len(pairs), h, w)

    gt_t, teacher_t = gt[tgt], teacher[tgt]
    teacher_s, gt_s = warp(teacher), warp(gt)
    labelled = valid & (gt_t != VOID)
    disagree = labelled & (teacher_t != teacher_s)
    checked = labelled & (gt_s != VOID)
    grid = torch.stack(torch.meshgrid(torch.arange(w, dtype=dtype, device=depth.device),
                                      torch.arange(h, dtype=dtype, device=depth.device), indexing="xy"), -1)
    motion = (coords - grid).norm(dim=-1)[labelled]
    # votes: pair (m, m-1) and pair (m, m+1) warp both neighbours of middle frame m into it
    before = [pairs.index((m, m - 1)) for m in range(1, frames - 1)]
    after = [pairs.index((m, m + 1)) for m in range(1, frames - 1)]
    both = labelled[before] & valid[after]
    left, right, own, truth = teacher_s[before], teacher_s[after], teacher_t[before], gt_t[before]
    outvoted = both & (left == right) & (left != own)
    return SnippetCounts(labelled=int(labelled.sum()), disagree=int(disagree.sum()),
                         target_right=int((disagree & (teacher_t == gt_t)).sum()),
                         neighbour_right=int((disagree & (teacher_s == gt_t)).sum()),
                         warp_checked=int(checked.sum()), warp_wrong=int((checked & (gt_s != gt_t)).sum()),
                         vote_pixels=int(both.sum()), outvoted=int(outvoted.sum()),
                         vote_target_right=int((outvoted & (own == truth)).sum()),
                         vote_neighbours_right=int((outvoted & (left == truth)).sum()), motion=motion,
                         voted=torch.where(outvoted, left, own))


class ConsistencyMeter:
    """Sums SnippetCounts over a split and keeps a histogram of the motion (quantiles without every pixel)."""

    def __init__(self, height: int, width: int):
        # a valid projection lies inside the frame, so no motion exceeds the image diagonal
        self.bins = int(math.ceil(math.hypot(height, width) / MOTION_BIN)) + 1
        self.hist = np.zeros(self.bins, dtype=np.int64)
        self.totals = dict.fromkeys(("labelled", "disagree", "target_right", "neighbour_right", "warp_checked",
                                     "warp_wrong", "vote_pixels", "outvoted", "vote_target_right",
                                     "vote_neighbours_right"), 0)
        self.snippets = 0

    def update(self, counts: SnippetCounts) -> None:
        for key in self.totals:
            self.totals[key] += getattr(counts, key)
        index = (counts.motion / MOTION_BIN).floor().long().clamp(max=self.bins - 1).cpu().numpy()
        self.hist += np.bincount(index, minlength=self.bins)
        self.snippets += 1

    def motion_quantile(self, q: float) -> float:
        """The q-quantile of the motion in pixels (the centre of the bin that holds it); NaN without pixels."""
        total = int(self.hist.sum())
        if total == 0:
            return float("nan")
        rank = max(1, math.ceil(q * total))  # the rank-th smallest motion
        return (int(np.searchsorted(np.cumsum(self.hist), rank)) + 0.5) * MOTION_BIN

    def result(self) -> dict[str, float]:
        """Percentages (NaN where their denominator is 0), the gain in percent points, motion quantiles in px.

        disagree: % of labelled valid pixels; target_right, neighbour_right: % of the disagreeing ones; gain:
        neighbour_right - target_right; warp_error: % of warp_checked pixels; outvoted: % of vote_pixels;
        vote_target_right, vote_neighbours_right: % of the outvoted ones; vote_gain: their difference.
        """
        n = self.totals

        def pct(num, den):
            return 100.0 * n[num] / n[den] if n[den] else float("nan")

        target, neighbour = pct("target_right", "disagree"), pct("neighbour_right", "disagree")
        vote_target, vote_neighbours = pct("vote_target_right", "outvoted"), pct("vote_neighbours_right", "outvoted")
        return {"disagree": pct("disagree", "labelled"), "target_right": target, "neighbour_right": neighbour,
                "gain": neighbour - target, "warp_error": pct("warp_wrong", "warp_checked"),
                "outvoted": pct("outvoted", "vote_pixels"), "vote_target_right": vote_target,
                "vote_neighbours_right": vote_neighbours, "vote_gain": vote_neighbours - vote_target,
                "motion_px_median": self.motion_quantile(0.5), "motion_px_p90": self.motion_quantile(0.9),
                "pixels": float(n["labelled"]), "snippets": float(self.snippets)}


def probe_consistency(data_dir, split_name: str, teacher_net, spec, device) -> tuple[dict, dict, int]:
    """The consistency meter's result, the middle frames' mean IoU of the teacher and of obeying every vote,
    and the number of snippets, over the probe split `split_name` of `data_dir` (snippets with depth at image size,
    labels and poses); spec: the teacher's class mapping (bss.evaluate.segmentation.eval_spec)."""
    split = PreparedSplit(data_dir, split_name)
    if not (split.fields["depth"] and split.fields["labels"] and split.fields["poses"] and split.depth_at_image_size):
        raise ValueError(f"{data_dir}: split {split_name!r} needs depth at image size, labels and poses for "
                         f"the consistency diagnostic; it has {split.fields}")
    labels = SegmentationMeter(spec, device)  # only its class mappings: teacher and truth in test classes
    # The synthetic worlds write depth 0 exactly where a ray hits nothing (the sky): a point at infinity.
    sky_at_infinity = read_manifest(data_dir)["source"] == "synthetic"
    height, width = split[0].images.shape[1:3]
    meter = ConsistencyMeter(height, width)
    classes = spec.num_classes  # the mapped labels are test classes, `classes` = other
    vote_confusion = {"teacher": 0, "voted": 0}  # middle frames, each (VOID + 1, classes + 1) pixel counts
    for i in range(len(split)):
        sample = split[i]
        images = torch.from_numpy(sample.images).permute(0, 3, 1, 2).float().to(device) / 255.0
        teacher = labels.map_pred(teacher_net(images)[0].argmax(dim=1))  # (T, H, W), main output
        gt = labels.map_gt(torch.from_numpy(sample.labels).to(device))
        depth = torch.from_numpy(sample.depth).to(device)
        if sky_at_infinity:
            depth = torch.where(depth > 0, depth, torch.inf)
        counts = snippet_consistency(depth, torch.from_numpy(sample.poses).to(device),
                                     torch.from_numpy(sample.intrinsics).to(device), gt, teacher)
        meter.update(counts)
        for name, middle in (("teacher", teacher[1:-1]), ("voted", counts.voted)):
            vote_confusion[name] = vote_confusion[name] + pair_counts(middle, gt[1:-1], classes, classes + 1)
    vote_miou = {name: iou_from_confusion(cm[:classes], spec.class_names, spec.evaluated).miou
                 for name, cm in vote_confusion.items()}
    return meter.result(), vote_miou, len(split)
