"""Evaluation throughput: class IoU per 1024x512 image against cityscapesscripts' way of counting, and the
Eigen depth protocol.

The comparison is an equivalent of cityscapesscripts' per-image numpy path, written here (the package is not
installed): ``evaluatePair`` in cityscapesscripts/evaluation/evalPixelLevelSemanticLabeling.py without its
Cython extension encodes ``gt * n + pred`` (n = the largest label + 1), counts the codes with
``np.unique(..., return_counts=True)`` and adds each count to its (gt, pred) cell in a Python loop; ignored
ground truth is dropped when the IoU is computed, here when the cell would be in the void row. Both count the
same label images one at a time into a (C, C+1) matrix, and the benchmark checks that the matrices agree.
numpy's path runs on one core, so the like-for-like figure has torch on one thread too; the figure at the
process's own thread count (what the evaluation stage uses) is reported beside it.

Run alone: ``python -m bench.evaluation`` (prints the figures); ``python -m bench`` runs it with the rest.
"""
import json

import numpy as np
import torch

from bench.common import interleaved_seconds, peak_rss_mib, seconds_per_call
from bss.data.classes import VOID
from bss.evaluate.depth import DepthMeter, protocol_for
from bss.evaluate.segmentation import SegmentationMeter, eval_spec


def cityscapes_confusion(pred: np.ndarray, gt: np.ndarray, num_classes: int) -> np.ndarray:
    """cityscapesscripts' numpy counting of one (H, W) label image (module docstring) -> (C, C+1) int64."""
    encoding = int(max(gt.max(), pred.max())) + 1
    encoded = gt.astype(np.int32) * encoding + pred
    values, counts = np.unique(encoded, return_counts=True)
    cm = np.zeros((num_classes, num_classes + 1), dtype=np.int64)
    for value, count in zip(values, counts):
        pred_id = value % encoding
        gt_id = (value - pred_id) // encoding
        if gt_id != VOID:
            cm[gt_id, pred_id] += count
    return cm


def label_images(count: int, height: int, width: int, num_classes: int, seed: int = 0):
    """(count, H, W) uint8 ground truth made of 16x16 blocks (about 10% void) and predictions that disagree
    with it on about 15% of the pixels, as label PNGs would hold them."""
    rng = np.random.default_rng(seed)
    blocks = rng.integers(0, num_classes, (count, height // 16, width // 16))
    blocks[rng.random(blocks.shape) < 0.1] = VOID
    gt = blocks.repeat(16, axis=1).repeat(16, axis=2).astype(np.uint8)
    pred = np.where(gt == VOID, rng.integers(0, num_classes, gt.shape), gt)
    wrong = rng.random(gt.shape) < 0.15
    pred[wrong] = rng.integers(0, num_classes, int(wrong.sum()))
    return pred.astype(np.uint8), gt


def iou_against_cityscapes(count: int = 8, height: int = 512, width: int = 1024) -> dict:
    """Milliseconds per image of SegmentationMeter.update and of the cityscapesscripts equivalent."""
    spec = eval_spec("cs", "cs")
    pred, gt = label_images(count, height, width, spec.num_classes)
    pred_t, gt_t = torch.from_numpy(pred), torch.from_numpy(gt)

    def ours():
        meter = SegmentationMeter(spec)
        for i in range(count):
            meter.update(pred_t[i : i + 1], gt_t[i : i + 1])
        return meter.cm

    def cityscapes():
        return sum(cityscapes_confusion(pred[i], gt[i], spec.num_classes) for i in range(count))

    if not np.array_equal(ours().numpy(), cityscapes()):
        raise AssertionError("the two confusion matrices differ: the comparison would not be like for like")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    seconds = interleaved_seconds({"ours": ours, "cityscapes": cityscapes}, repeats=7)
    torch.set_num_threads(threads)
    ours_default = seconds_per_call(ours, repeats=7)
    return {"iou_ms_per_image": 1e3 * seconds["ours"] / count,
            "cityscapes_ms_per_image": 1e3 * seconds["cityscapes"] / count,
            "iou_speedup_vs_cityscapes": seconds["cityscapes"] / seconds["ours"],
            "iou_ms_per_image_default_threads": 1e3 * ours_default / count,
            "iou_images_per_second": count / seconds["ours"], "iou_resolution": f"{width}x{height}",
            "iou_images": f"{count} images, {spec.num_classes} classes, ~10% void, one thread"}


def run() -> dict:
    rng = np.random.default_rng(0)
    gt_depth = rng.uniform(0.5, 90.0, (375, 1242)).astype(np.float32)
    gt_depth[rng.random(gt_depth.shape) < 0.9] = 0.0  # Velodyne ground truth is sparse
    pred_depth = rng.uniform(0.5, 90.0, (375, 1242)).astype(np.float32)
    depth = DepthMeter(protocol_for("k", (1e-3, 80.0), (1e-3, 10.0)))
    images = 16
    depth_seconds = seconds_per_call(lambda: [depth.update(gt_depth, pred_depth) for _ in range(images)])
    return {**iou_against_cityscapes(), "depth_images_per_second": images / depth_seconds,
            "depth_resolution": "1242x375 (KITTI gt)", "threads": torch.get_num_threads(),
            "peak_rss_mib": peak_rss_mib()}


if __name__ == "__main__":
    result = run()
    print(json.dumps(result, indent=2))
    print(f"class IoU per {result['iou_resolution']} image, one thread: {result['iou_ms_per_image']:.1f} ms vs "
          f"cityscapesscripts' numpy path {result['cityscapes_ms_per_image']:.1f} ms "
          f"({result['iou_speedup_vs_cityscapes']:.2f}x)")
