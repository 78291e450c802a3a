"""The prepared shards' storages (`datasets.<ds>.storage`) at the paper's resolution: bytes per item, the loader's
snippets/s per worker, and what the lossy one changes.

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.storage [--items 2] [--count 8] [--repeats 3] [--json FILE]

Frames: the project's renderer with its camera model (bss.data.synthetic, camera=True: noise, blur, vignetting),
3-frame items with depth and labels of the cs world at 768x384 and of the sn world at 640x480. Real photographs
compress differently (more texture: PNG somewhat larger, JPEG about the same), so the bytes are indicative;
`make paper-dryrun` measures the chosen storage on fixtures in the real layouts (reports/scale.md).
Each storage (bss.data.snippets.STORAGE) writes a shard through the real writer (write_prepared), and
SnippetDataset.__getitem__ with augmentation (scale-crop and flip) is timed on one thread, as a DataLoader
worker runs it: training snippets (images + poses) and labelled ones (all fields). For jpeg it also reports the
images' PSNR and the depth's largest relative error and the largest change of an Eigen metric it causes.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from bench.common import NEEDED_SNIPPETS_PER_S
from bss.data.snippets import STORAGE, PreparedSplit, Sample, SnippetDataset, SplitSource, write_prepared
from bss.data.synthetic import WorldSpec, render_item
from bss.evaluate.depth import depth_errors

WORLDS = {"cs": ((384, 768), 80.0), "sn": ((480, 640), 10.0)}  # resolution, the evaluation's depth cap (m)


def render(world: str, items: int) -> list[Sample]:
    (H, W), _ = WORLDS[world]
    spec = WorldSpec(world, 1, H, W, camera=True)
    return [render_item(spec, ("train", "labelled_snippets", i)) for i in range(items)]


def _load(items: list[Sample], labelled: bool, ref: int) -> Sample:
    s = items[ref % len(items)]
    return Sample(s.images, s.intrinsics, s.poses, s.depth if labelled else None, s.labels if labelled else None)


def write(folder: Path, items: list[Sample], storage: str, labelled: bool, count: int) -> PreparedSplit:
    H, W = items[0].images.shape[1:3]
    split = {"s": SplitSource("snippets", list(range(count)), functools.partial(_load, items, labelled))}
    write_prepared(folder, dataset="bench", source="synthetic", classes=("a",), height=H, width=W, splits=split,
                   workers=1, progress=False, storage=storage)
    return PreparedSplit(folder, "s")


def loader_rate(folder: Path, count: int, repeats: int) -> float:
    """Snippets/s of one thread through SnippetDataset.__getitem__ with augmentation (median item time)."""
    data = SnippetDataset(folder, "s", augment=True, flip=0.5)
    data[0]  # opening the file is not what is measured
    times = []
    for epoch in range(repeats):
        data.set_epoch(epoch)
        for i in range(count):
            start = time.process_time()
            data[i]
            times.append(time.process_time() - start)
    return 1.0 / float(np.median(times))


def lossy_errors(stored: PreparedSplit, items: list[Sample], cap: float) -> dict:
    """Images' PSNR (dB) and largest |error|; depth's largest relative error over 1 mm..cap and the largest change of
    an Eigen metric it causes (prediction = the true depth x a log-normal error of sd 0.15, the size of ours)."""
    rng = np.random.default_rng(0)
    mse, worst, rel, metric = [], 0, 0.0, 0.0
    for i, original in enumerate(items):
        got = stored[i]
        diff = got.images.astype(np.float64) - original.images
        mse.append(np.mean(diff ** 2))
        worst = max(worst, int(np.abs(diff).max()))
        for true, kept in zip(original.depth, got.depth):
            valid = (true > 1e-3) & (true < cap)
            gt, q = true[valid].astype(np.float64), kept[valid].astype(np.float64)
            rel = max(rel, float((np.abs(q - gt) / gt).max()))
            pred = gt * np.exp(rng.normal(0, 0.15, gt.shape))
            a, b = depth_errors(gt, pred), depth_errors(q, pred)
            metric = max(metric, max(abs(a[k] - b[k]) for k in a))
    return {"psnr_db": float(10 * np.log10(255.0 ** 2 / np.mean(mse))), "max_abs_image_error": worst,
            "depth_max_rel_error": rel, "depth_max_eigen_metric_change": metric}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--items", type=int, default=2, help="rendered 3-frame items per world")
    p.add_argument("--count", type=int, default=8, help="items in each timed shard")
    p.add_argument("--repeats", type=int, default=3, help="passes over each timed shard")
    p.add_argument("--json", type=Path, help="also write the figures here")
    args = p.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
               "?")
    print(f"CPU: {cpu}; 1 thread (OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}); a worker must give "
          f">= {NEEDED_SNIPPETS_PER_S:.2f} snippets/s")
    results = {"cpu": cpu, "need_snippets_per_s": NEEDED_SNIPPETS_PER_S}
    with tempfile.TemporaryDirectory() as tmp:
        for world, ((H, W), cap) in WORLDS.items():
            items = render(world, args.items)
            print(f"\n{world} {W}x{H}   {'storage':8s} {'kind':10s} {'bytes/item':>11s} {'snippets/s':>10s}")
            for storage in STORAGE:
                for labelled in (False, True):
                    kind = "labelled" if labelled else "training"
                    folder = Path(tmp) / f"{world}_{storage}_{kind}"
                    stored = write(folder, items, storage, labelled, args.count)
                    size = sum(f.stat().st_size for f in folder.glob("*.h5")) / args.count
                    rate = loader_rate(folder, args.count, args.repeats)
                    row = {"bytes_per_item": size, "snippets_per_s": rate}
                    if labelled and storage == "jpeg":
                        row.update(lossy_errors(stored, items, cap))
                    results.setdefault(world, {}).setdefault(storage, {})[kind] = row
                    print(f"{'':14s} {storage:8s} {kind:10s} {size:>11,.0f} {rate:>10.1f}")
            lossy = results[world]["jpeg"]["labelled"]
            print(f"  jpeg: images PSNR {lossy['psnr_db']:.1f} dB (largest error {lossy['max_abs_image_error']}/255); "
                  f"depth float16 largest relative error {lossy['depth_max_rel_error']:.2e}, largest change of an "
                  f"Eigen metric {lossy['depth_max_eigen_metric_change']:.1e}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
