"""`python -m bss.predict`'s frames/s on this machine's CPU, end to end (decode, resize, both networks, the
files written), at the default size (params.yaml's cs resolution and widths) and at the paper's (768x384,
width 1.0 networks), on a folder of PNG frames at the networks' size.

    .venv/bin/python -m bench.predict     (or all benchmarks: make bench)
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch

from bench.common import peak_rss_mib
from bss.config import load_params
from bss.data.classes import CLASSES
from bss.nets import build_model, save_model
from bss.predict import DEFAULT_BATCH, predict

PAPER = {"height": 384, "width": 768, "dispnet": 1.0, "adapnet": 1.0, "frames": 4}
DEFAULT_FRAMES = 32


def _model_folder(folder: Path, dispnet: float, adapnet: float) -> Path:
    """depth.pt and seg.pt of fresh networks of these widths (the weights do not change the time)."""
    torch.manual_seed(0)
    folder.mkdir()
    classes = list(CLASSES["cs"])
    depth_cfg = {"width": dispnet}
    seg_cfg = {"num_classes": len(classes), "width": adapnet}
    save_model(folder / "depth.pt", build_model("dispnet", **depth_cfg), "dispnet", depth_cfg)
    save_model(folder / "seg.pt", build_model("adapnet", **seg_cfg), "adapnet", seg_cfg, {"classes": classes})
    return folder


def _frames(folder: Path, count: int, height: int, width: int) -> Path:
    rng = np.random.default_rng(0)
    folder.mkdir()
    for i in range(count):
        coarse = rng.integers(0, 256, (8, 16, 3), dtype=np.uint8)
        cv2.imwrite(str(folder / f"{i:06d}.png"), cv2.resize(coarse, (width, height)))
    return folder


def _rate(tmp: Path, name: str, height: int, width: int, dispnet: float, adapnet: float, frames: int) -> dict:
    """frames/s of one timed predict run, after a one-frame run that warms the kernels up."""
    model = _model_folder(tmp / f"{name}_model", dispnet, adapnet)
    size = (height, width)
    predict(model, [_frames(tmp / f"{name}_warmup", 1, height, width)], tmp / f"{name}_out0", size=size,
            device="cpu", progress=False)
    summary = predict(model, [_frames(tmp / f"{name}_frames", frames, height, width)], tmp / f"{name}_out",
                      size=size, device="cpu", progress=False)
    return {"height": height, "width": width, "dispnet_width": dispnet, "adapnet_width": adapnet, "frames": frames,
            "batch": DEFAULT_BATCH, "seconds": summary.seconds, "fps": summary.frames / summary.seconds}


def run() -> dict:
    params = load_params("params.yaml")
    cs, m = params.datasets["cs"], params.models
    with tempfile.TemporaryDirectory(prefix="bss-bench-predict-") as name:
        tmp = Path(name)
        default = _rate(tmp, "default", cs.height, cs.width, m.dispnet.width, m.adapnet.width, DEFAULT_FRAMES)
        paper = _rate(tmp, "paper", PAPER["height"], PAPER["width"], PAPER["dispnet"], PAPER["adapnet"],
                      PAPER["frames"])
    return {"default": default, "paper": paper, "device": "cpu", "threads": torch.get_num_threads(),
            "peak_rss_mib": round(peak_rss_mib(), 1)}


if __name__ == "__main__":
    result = run()
    for key in ("default", "paper"):
        r = result[key]
        print(f"{key}: {r['fps']:.2f} frames/s at {r['width']}x{r['height']} (DispNet width {r['dispnet_width']}, "
              f"AdapNet++ width {r['adapnet_width']}, {r['frames']} frames, batch {r['batch']})")
    print(f"{result['threads']} threads, peak RSS {result['peak_rss_mib']} MiB")
