"""Evaluation throughput: images per second of the IoU accumulation and of the Eigen depth protocol."""
import numpy as np
import torch

from bench.common import peak_rss_mib, seconds_per_call
from bss.evaluate.depth import DepthMeter, protocol_for
from bss.evaluate.segmentation import SegmentationMeter, eval_spec


def run(batch: int = 16, height: int = 384, width: int = 768) -> dict:
    generator = torch.Generator().manual_seed(0)
    pred = torch.randint(0, 20, (batch, height, width), generator=generator)
    gt = torch.randint(0, 20, (batch, height, width), generator=generator)
    meter = SegmentationMeter(eval_spec("sn", "sn"))
    iou_seconds = seconds_per_call(lambda: meter.update(pred, gt))

    rng = np.random.default_rng(0)
    gt_depth = rng.uniform(0.5, 90.0, (375, 1242)).astype(np.float32)
    gt_depth[rng.random(gt_depth.shape) < 0.9] = 0.0  # Velodyne ground truth is sparse
    pred_depth = rng.uniform(0.5, 90.0, (375, 1242)).astype(np.float32)
    depth = DepthMeter(protocol_for("k", (1e-3, 80.0), (1e-3, 10.0)))
    depth_seconds = seconds_per_call(lambda: [depth.update(gt_depth, pred_depth) for _ in range(batch)])
    return {"iou_images_per_second": batch / iou_seconds, "iou_resolution": f"{width}x{height}",
            "depth_images_per_second": batch / depth_seconds, "depth_resolution": "1242x375 (KITTI gt)",
            "peak_rss_mib": peak_rss_mib()}
