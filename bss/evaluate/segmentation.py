"""Class IoU from one confusion matrix accumulated over the whole test set (paper §IV, Tables I and II).

Protocol (REFERENCE.md §3): void ground truth (255) is ignored; IoU_c = TP / (TP + FP + FN); the mean is
taken over the evaluated classes that occur in the ground truth or the prediction. A class absent from both
is SKIPPED (as the Cityscapes and ScanNet scripts do, not counted as 0 as AdapNet++ does) and reported.

Cross-dataset evaluation (sun2sn, paper §IV-B): the SUN RGB-D network predicts 37 classes. Its predictions
are mapped into ScanNet's 20 classes by class name (``classes.SUN_TO_SCANNET``); a prediction of a SUN-only class
(e.g. "ceiling") lands in an extra "other" column, so it counts as a false negative of the ground-truth
class (it is wrong, not void). Ground-truth "otherfurniture", which SUN RGB-D lacks, becomes void, so the
19 shared classes are the ones evaluated.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from bss.data.classes import CLASSES, SCANNET_20, SUNRGBD_37, VOID
from bss.io import write_text_atomic


@dataclass(frozen=True)
class SegEvalSpec:
    """How a model's predictions and the test labels map into the evaluated class space.

    class_names: the test dataset's classes (C of them, rows of the confusion matrix).
    pred_lut: (P,) int64, model class index -> test class index, or C for "other" (wrong, not void).
    gt_lut: (C,) int64, test label -> test class index, or VOID for labels that are not evaluated.
    evaluated: test class indices that enter the mean.
    """

    class_names: tuple[str, ...]
    pred_lut: np.ndarray
    gt_lut: np.ndarray
    evaluated: tuple[int, ...]
    note: str = ""

    @property
    def num_classes(self) -> int:
        return len(self.class_names)


def eval_spec(model_dataset: str, test_dataset: str, model_classes: Sequence[str] | None = None,
              test_classes: Sequence[str] | None = None) -> SegEvalSpec:
    """The class mapping for a model trained on ``model_dataset`` tested on ``test_dataset``.

    model_classes, test_classes: the class lists (a checkpoint's, a prepared manifest's); by default those of the
    paper datasets of those names (bss.data.classes.CLASSES), so a dataset of another name must give its list.
    Lists that differ are mapped by class name: the shared classes are evaluated, a prediction of a class the test
    lacks counts as wrong ("other"), ground truth of a class the model lacks is void (sun2sn, module docstring).
    """
    model_classes = _classes(model_dataset, model_classes)
    test_classes = _classes(test_dataset, test_classes)
    num = len(test_classes)
    if model_classes == test_classes:
        identity = np.arange(num, dtype=np.int64)
        return SegEvalSpec(test_classes, identity, identity.copy(), tuple(range(num)),
                           note=f"{model_dataset} and {test_dataset} share one class list; all {num} evaluated")
    pred_lut = np.full(len(model_classes), num, dtype=np.int64)  # classes the test lacks -> "other" (wrong)
    for index, name in enumerate(model_classes):
        if name in test_classes:
            pred_lut[index] = test_classes.index(name)
    shared = tuple(sorted(int(i) for i in pred_lut if i < num))
    if not shared:
        raise ValueError(f"no class mapping from {model_dataset!r} ({len(model_classes)} classes) to "
                         f"{test_dataset!r} ({len(test_classes)} classes): they share no class name")
    gt_lut = np.full(num, VOID, dtype=np.int64)
    gt_lut[list(shared)] = shared
    dropped = ", ".join(test_classes[i] for i in range(num) if i not in shared)
    if (model_classes, test_classes) == (SUNRGBD_37, SCANNET_20):
        note = (f"{model_dataset}2{test_dataset}: 37 SUN RGB-D predictions mapped to the {len(shared)} shared "
                f"ScanNet classes; SUN-only predictions count as wrong (not void); ground truth {dropped} -> void "
                f"(paper §IV-B)")
    else:
        note = (f"{model_dataset} -> {test_dataset}: {len(model_classes)} predicted classes mapped by name to the "
                f"{len(shared)} shared test classes; predictions of other classes count as wrong (not void); "
                f"ground truth {dropped or 'of no other class'} -> void")
    return SegEvalSpec(test_classes, pred_lut, gt_lut, shared, note=note)


def _classes(dataset: str, classes: Sequence[str] | None) -> tuple[str, ...]:
    if classes is not None:
        return tuple(classes)
    if dataset not in CLASSES:
        raise ValueError(f"unknown dataset {dataset!r}: expected one of {sorted(CLASSES)}, or its class list")
    return CLASSES[dataset]


def pair_counts(pred: torch.Tensor, gt: torch.Tensor, num_classes: int, num_pred: int) -> torch.Tensor:
    """Pixel counts of every (gt label, prediction) pair: (VOID + 1, num_pred) long, row VOID = void pixels.

    pred: (B, H, W) integer in [0, num_pred - 1] at every pixel, void ones included; gt: (B, H, W) integer in
    [0, num_classes - 1] or VOID. Raises ValueError naming an offending value otherwise. Runs on pred's device.
    """
    if pred.shape != gt.shape or pred.dim() != 3:
        raise ValueError(f"pred and gt must both be (B, H, W); got {tuple(pred.shape)} and {tuple(gt.shape)}")
    if gt.numel() == 0:
        return torch.zeros(VOID + 1, num_pred, dtype=torch.long, device=pred.device)
    # One host sync for the four bounds; they also keep the flat index below inside its VOID + 1 rows.
    bounds = torch.stack([v.long() for v in (*torch.aminmax(gt), *torch.aminmax(pred))])
    gt_lo, gt_hi, pred_lo, pred_hi = bounds.tolist()
    gt_error = f"gt holds labels outside 0..{num_classes - 1} and {VOID} (void), e.g. "
    if gt_lo < 0 or gt_hi > VOID:
        raise ValueError(gt_error + str(gt_lo if gt_lo < 0 else gt_hi))
    if pred_lo < 0 or pred_hi >= num_pred:
        raise ValueError(f"pred holds indices outside 0..{num_pred - 1}, e.g. {pred_lo if pred_lo < 0 else pred_hi}")
    # Every pixel, void included, counts at gt * num_pred + pred: one add and one bincount, in int32 (the
    # bounds above keep it small) to halve the memory traffic. A boolean gather of the non-void pixels instead
    # (a nonzero pass and two copies) took most of the time.
    index = torch.add(pred.to(torch.int32), gt.to(torch.int32), alpha=num_pred).flatten()
    counts = torch.bincount(index, minlength=(VOID + 1) * num_pred).reshape(VOID + 1, num_pred)
    stray = counts[num_classes:VOID].sum(dim=1).nonzero()  # labels num_classes..VOID-1: neither class nor void
    if len(stray):
        raise ValueError(gt_error + str(num_classes + int(stray[0])))
    return counts


def confusion_matrix(pred: torch.Tensor, gt: torch.Tensor, num_classes: int) -> torch.Tensor:
    """Confusion counts (C, C+1): rows ground truth 0..C-1, columns prediction 0..C (C = "other").

    pred: (B, H, W) integer in [0, C] at every pixel, void ones included; gt: (B, H, W) integer in [0, C-1] or
    VOID (ignored). Runs on pred's device.
    """
    return pair_counts(pred, gt, num_classes, num_classes + 1)[:num_classes]


@dataclass
class SegmentationResult:
    """Class IoU in percent (NaN for skipped classes), their mean over present classes, and what was skipped."""

    class_names: tuple[str, ...]
    iou: np.ndarray
    miou: float
    evaluated: tuple[int, ...]
    skipped: list[str] = field(default_factory=list)

    def per_class(self) -> dict[str, float]:
        """Evaluated, non-skipped classes -> IoU %."""
        return {self.class_names[c]: float(self.iou[c]) for c in self.evaluated if not math.isnan(self.iou[c])}


def iou_from_confusion(cm: torch.Tensor | np.ndarray, class_names: tuple[str, ...],
                       evaluated: tuple[int, ...] | None = None) -> SegmentationResult:
    """IoU_c = TP / (TP + FP + FN) in %, from a (C, C+1) confusion matrix; classes absent from both skipped."""
    cm = np.asarray(cm.cpu() if isinstance(cm, torch.Tensor) else cm, dtype=np.float64)
    num = len(class_names)
    if cm.shape != (num, num + 1):
        raise ValueError(f"confusion matrix must be ({num}, {num + 1}); got {cm.shape}")
    evaluated = tuple(range(num)) if evaluated is None else tuple(evaluated)
    tp = np.diag(cm[:, :num])
    gt_total = cm.sum(axis=1)
    pred_total = cm[:, :num].sum(axis=0)
    union = gt_total + pred_total - tp
    iou = np.full(num, np.nan)
    present = union > 0
    iou[present] = 100.0 * tp[present] / union[present]
    skipped = [class_names[c] for c in evaluated if not present[c]]
    values = [iou[c] for c in evaluated if present[c]]
    miou = float(np.mean(values)) if values else float("nan")
    return SegmentationResult(tuple(class_names), iou, miou, evaluated, skipped)


# What the meter's gt table gives labels that are neither a class nor void (then reported as an error).
_NOT_A_LABEL = -1


def _lookup(table: torch.Tensor, x: torch.Tensor) -> torch.Tensor | None:
    """table[x] for an integer (B, H, W) x, or None where x holds values outside the table's indices.

    index_select, not table[x]: on CPU it is about 3x faster for an image of labels, and it never wraps
    negative indices around.
    """
    x = x.long()
    if x.numel():
        lo, hi = torch.stack(torch.aminmax(x)).tolist()  # one host sync
        if lo < 0 or hi >= len(table):
            return None
    return table.index_select(0, x.flatten()).view_as(x)


class SegmentationMeter:
    """Accumulates one confusion matrix over a test set for one model (spec gives the class mapping)."""

    def __init__(self, spec: SegEvalSpec, device: torch.device | str = "cpu"):
        self.spec = spec
        self._pred_lut = torch.as_tensor(spec.pred_lut, device=device)
        # gt LUT over 256 values so void (255) stays void after the lookup; labels C..254 are errors.
        gt_lut = np.full(256, _NOT_A_LABEL, dtype=np.int64)
        gt_lut[: spec.num_classes] = spec.gt_lut
        gt_lut[VOID] = VOID
        self._gt_lut = torch.as_tensor(gt_lut, device=device)
        # Test labels that are evaluated, and the confusion-matrix row each one adds to.
        evaluated = np.flatnonzero(spec.gt_lut != VOID)
        self._evaluated_labels = torch.as_tensor(evaluated, device=device)
        self._evaluated_rows = torch.as_tensor(spec.gt_lut[evaluated], device=device)
        self.cm = torch.zeros(spec.num_classes, spec.num_classes + 1, dtype=torch.long, device=device)

    def map_pred(self, pred: torch.Tensor) -> torch.Tensor:
        """Model class indices (B, H, W) -> test class indices, C = other."""
        mapped = _lookup(self._pred_lut, pred)
        if mapped is None:
            raise ValueError(f"pred holds model class indices outside 0..{len(self._pred_lut) - 1}")
        return mapped

    def map_gt(self, gt: torch.Tensor) -> torch.Tensor:
        """Test labels (B, H, W) -> evaluated labels, VOID where not evaluated."""
        mapped = _lookup(self._gt_lut, gt)
        if mapped is None or (mapped.numel() and int(mapped.min()) == _NOT_A_LABEL):
            gt = gt.long()
            bad = ((gt < 0) | (gt >= self.spec.num_classes)) & (gt != VOID)
            raise ValueError(f"gt holds labels outside 0..{self.spec.num_classes - 1} and {VOID} (void), "
                             f"e.g. {int(gt[bad][0])}")
        return mapped

    def update(self, pred: torch.Tensor, gt: torch.Tensor) -> None:
        """pred: (B, H, W) model class indices; gt: (B, H, W) test labels with VOID."""
        pred, gt = pred.to(self.cm.device), gt.to(self.cm.device)
        # The class mappings act on the small table of (label, model class) counts, not on every pixel.
        counts = pair_counts(pred, gt, self.spec.num_classes, len(self._pred_lut))
        by_test_class = counts.new_zeros(VOID + 1, self.spec.num_classes + 1).index_add_(1, self._pred_lut, counts)
        self.cm.index_add_(0, self._evaluated_rows, by_test_class[self._evaluated_labels])

    def result(self) -> SegmentationResult:
        return iou_from_confusion(self.cm, self.spec.class_names, self.spec.evaluated)


def write_confusion(path: Path, meter: SegmentationMeter) -> None:
    """CSV: one row per ground-truth class, one column per predicted class plus "other"."""
    names = list(meter.spec.class_names) + ["other"]
    lines = ["gt\\pred," + ",".join(names)]
    lines += [f"{meter.spec.class_names[r]}," + ",".join(str(int(v)) for v in row)
              for r, row in enumerate(meter.cm.cpu().numpy())]
    write_text_atomic(path, "\n".join(lines) + "\n")
