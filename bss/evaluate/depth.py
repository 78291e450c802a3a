"""Depth evaluation: the Eigen-split protocol of SfMLearner's evaluation code (paper §IV-E, Table III).

Per image (REFERENCE.md §3):
  valid = min < gt < max  (and inside the Garg crop for KITTI);
  scale = median(gt[valid]) / median(pred[valid])  -- taken BEFORE clipping, as SfMLearner does;
  pred  = clip(scale * pred, min, max);
  abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3 over the valid pixels.
The metrics are averaged over images; Table III's "Scale" is the mean of the per-image factors.

Predictions: the network's inverse depth at scale 0 becomes depth = 1/disp, which is then resized
bilinearly to the ground truth's size (SfMLearner resizes the depth map, not the disparity).

Which protocol applies is decided by the TEST DATASET's paper dataset (bss.data.classes.family: a dataset of any
name prepared from KITTI follows k, a user's video its `like`), whether it is the real one or its stand-in:
  k (KITTI, Eigen split): outdoor caps (params evaluate.outdoor_depth, 1e-3..80 m) + Garg crop; the crop is
     defined as fractions of the ground-truth size, so it applies to any gt size (375x1242, 370x1224, ...).
  cs (Cityscapes): outdoor caps, no crop (the hood is already cropped by preparation; Garg's crop is tied to
     KITTI's Velodyne coverage).
  sn, sun (indoor): params evaluate.indoor_depth caps (1e-3..10 m, the depth sensor's range), no crop.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")

# Garg et al.'s crop as fractions of the ground-truth size (SfMLearner / monodepth2 eval code).
_GARG = (0.40810811, 0.99189189, 0.03594771, 0.96405229)


@dataclass(frozen=True)
class DepthProtocol:
    """Caps in metres and whether the Garg crop applies."""

    name: str
    min_depth: float
    max_depth: float
    garg_crop: bool

    def describe(self) -> str:
        crop = "Garg crop" if self.garg_crop else "no crop"
        return (f"{self.name}: valid {self.min_depth:g} < gt < {self.max_depth:g} m, {crop}, per-image median "
                f"scaling before clipping pred to [{self.min_depth:g}, {self.max_depth:g}]")


def protocol_for(dataset: str, outdoor, indoor) -> DepthProtocol:
    """The protocol of the test dataset's family (module docstring): k -> Eigen + Garg, cs -> outdoor, sn/sun ->
    indoor.

    outdoor, indoor: (min, max) in metres, or objects with .min/.max (params' DepthCaps); only the caps of
    the chosen protocol are read, so a stage depends on just those params.
    """
    def caps(c):
        return (c.min, c.max) if hasattr(c, "max") else tuple(c)

    if dataset == "k":
        return DepthProtocol("eigen", *caps(outdoor), True)
    if dataset == "cs":
        return DepthProtocol("outdoor", *caps(outdoor), False)
    if dataset in ("sn", "sun"):
        return DepthProtocol("indoor", *caps(indoor), False)
    raise ValueError(f"no depth protocol for dataset {dataset!r}: expected k, cs, sn or sun")


def garg_crop(height: int, width: int) -> tuple[int, int, int, int]:
    """Garg crop bounds (top, bottom, left, right), half-open, cast to int as SfMLearner does.

    375x1242 -> (153, 371, 44, 1197): rows 153..370, cols 44..1196 are kept.
    """
    fractions = np.array(_GARG, dtype=np.float64) * np.array([height, height, width, width], dtype=np.float64)
    top, bottom, left, right = (int(v) for v in fractions.astype(np.int32))
    return top, bottom, left, right


def valid_mask(gt: np.ndarray, protocol: DepthProtocol) -> np.ndarray:
    """(H, W) bool: ground truth inside the caps (and the Garg crop when the protocol has it)."""
    mask = (gt > protocol.min_depth) & (gt < protocol.max_depth)
    if protocol.garg_crop:
        top, bottom, left, right = garg_crop(*gt.shape)
        crop = np.zeros_like(mask)
        crop[top:bottom, left:right] = True
        mask &= crop
    return mask


def depth_errors(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """The seven Eigen metrics over matching 1-D arrays of positive depths (SfMLearner's compute_errors)."""
    gt, pred = np.asarray(gt, np.float64), np.asarray(pred, np.float64)
    thresh = np.maximum(gt / pred, pred / gt)
    return {
        "abs_rel": float(np.mean(np.abs(gt - pred) / gt)),
        "sq_rel": float(np.mean((gt - pred) ** 2 / gt)),
        "rmse": float(np.sqrt(np.mean((gt - pred) ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25 ** 2)),
        "a3": float(np.mean(thresh < 1.25 ** 3)),
    }


def evaluate_image(gt: np.ndarray, pred: np.ndarray, protocol: DepthProtocol) -> tuple[dict[str, float], float] | None:
    """Metrics and median-scaling factor of one image, or None when it has no valid ground truth.

    gt: (H, W) metres, 0 = no measurement; pred: (H, W) depth already at gt's size.
    """
    if gt.ndim != 2 or pred.shape != gt.shape:
        raise ValueError(f"gt must be (H, W) and pred the same shape; got {gt.shape} and {pred.shape}")
    mask = valid_mask(gt, protocol)
    if not mask.any():
        return None
    gt_valid = gt[mask].astype(np.float64)
    pred_valid = pred[mask].astype(np.float64)
    scale = float(np.median(gt_valid) / np.median(pred_valid))
    pred_valid = np.clip(pred_valid * scale, protocol.min_depth, protocol.max_depth)
    return depth_errors(gt_valid, pred_valid), scale


def disp_to_depth(disp: torch.Tensor, size: tuple[int, int]) -> np.ndarray:
    """Inverse depth (B, 1, h, w) -> depth (B, H, W) float32 numpy at ``size`` (depth resized bilinearly)."""
    if disp.dim() != 4 or disp.shape[1] != 1:
        raise ValueError(f"disp must be (B, 1, h, w); got {tuple(disp.shape)}")
    depth = 1.0 / disp.float()
    if tuple(depth.shape[-2:]) != tuple(size):
        depth = F.interpolate(depth, size=tuple(size), mode="bilinear", align_corners=False)
    return depth[:, 0].cpu().numpy()


class DepthMeter:
    """Averages the per-image metrics and scale factors over a test set."""

    def __init__(self, protocol: DepthProtocol):
        self.protocol = protocol
        self._rows: list[list[float]] = []
        self.skipped = 0

    def update(self, gt: np.ndarray, pred: np.ndarray) -> None:
        """gt, pred: (H, W) metres at the same size (see evaluate_image)."""
        out = evaluate_image(gt, pred, self.protocol)
        if out is None:
            self.skipped += 1
            return
        errors, scale = out
        self._rows.append([errors[m] for m in METRICS] + [scale])

    @property
    def count(self) -> int:
        return len(self._rows)

    def result(self) -> dict[str, float]:
        """Mean of each metric over images, plus ``scale`` (mean per-image factor)."""
        if not self._rows:
            raise ValueError("no test image had valid ground-truth depth")
        means = np.mean(np.asarray(self._rows), axis=0)
        return {name: float(v) for name, v in zip(METRICS + ("scale",), means)}
