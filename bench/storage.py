"""Storage of the prepared shards at the paper's resolution: bytes per item and the loader's snippets/s.

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.storage [--items 2] [--repeats 3]

Frames: the project's synthetic renderer with its camera model (bss.data.synthetic, camera=True: noise,
blur, vignetting), "labelled_snippets" items (3 frames with depth and labels) of the cs world at 768x384 and
of the sn world at 640x480; no DVC outputs are needed. Real photographs compress differently (more texture
than the rendered worlds: PNG a little larger, JPEG about the same), so the bytes are indicative.

Per field it encodes every frame itself: images raw gzip 4 (format 1), PNG (cv2 level 1 and 3), JPEG quality
95; labels raw gzip 4 vs PNG; depth float32 gzip 4 (format 1), float32 shuffle + gzip 4, float16 and uint16
millimetres (with the largest error each implies over 0..80 m and 0..10 m, and the largest change of the Eigen
metrics it causes on the rendered depth). Then it writes a shard of each image storage through the real
writer (bss.data.snippets.write_prepared; JPEG and PNG level 3 by swapping its encoder, the raw arrays by
format 1's writer taken from git at FORMAT1_COMMIT) and times SnippetDataset.__getitem__ with augmentation
(scale-crop and flip) on one thread: the unlabelled 3-frame training snippets (images + poses) and the
labelled ones (all fields).
"""
from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import cv2
import numpy as np
import torch

from bss.data import snippets
from bss.data.snippets import Sample, SnippetDataset, SplitSource
from bss.data.synthetic import WorldSpec, render_item
from bss.evaluate.depth import depth_errors

FORMAT1_COMMIT = "30e692d"  # bss/data/snippets.py of format 1 (raw gzip-4 arrays)
NEED = 100 / 16 * 1.0  # snippets/s per worker: 25 steps/s x 4 snippets from 16 cores (>= 6.25)
WORLDS = {"cs": (384, 768), "sn": (480, 640)}


def render(world: str, items: int) -> list[Sample]:
    H, W = WORLDS[world]
    spec = WorldSpec(world, 1, H, W, camera=True)
    return [render_item(spec, ("train", "labelled_snippets", i)) for i in range(items)]


def gzip4(a: np.ndarray, shuffle: bool = False) -> int:
    b = np.ascontiguousarray(a)
    raw = b.view(np.uint8).reshape(-1, b.itemsize).T.tobytes() if shuffle else b.tobytes()
    return len(zlib.compress(raw, 4))


def png(a: np.ndarray, level: int) -> bytes:
    return cv2.imencode(".png", a, [cv2.IMWRITE_PNG_COMPRESSION, level])[1].tobytes()


def jpeg(a: np.ndarray, quality: int = 95) -> bytes:
    return cv2.imencode(".jpg", cv2.cvtColor(a, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])[1]


def field_bytes(items: list[Sample]) -> dict:
    """Mean bytes per frame of each field in each storage."""
    rows: dict[str, list] = {}

    def add(name, n):
        rows.setdefault(name, []).append(n)

    for s in items:
        for t in range(len(s.images)):
            im, lab, d = s.images[t], s.labels[t], s.depth[t]
            add("images raw gzip-4 (format 1)", gzip4(im))
            add("images PNG level 1 (format 2)", len(png(im[..., ::-1].copy(), 1)))
            add("images PNG level 3", len(png(im[..., ::-1].copy(), 3)))
            add("images JPEG q95 (lossy)", len(jpeg(im)))
            add("labels raw gzip-4 (format 1)", gzip4(lab))
            add("labels PNG level 1 (format 2)", len(png(lab, 1)))
            add("depth float32 gzip-4 (format 1)", gzip4(d))
            add("depth float32 shuffle+gzip-4 (format 2)", gzip4(d, True))
            add("depth float16 shuffle+gzip-4 (lossy)", gzip4(d.astype(np.float16), True))
            mm = np.clip(np.round(d * 1000), 0, 65535).astype(np.uint16)
            add("depth uint16 mm PNG (lossy, <= 65.5 m)", len(png(mm, 1)))
    return {k: float(np.mean(v)) for k, v in rows.items()}


def depth_error_bounds(items: list[Sample], caps: tuple[float, float]) -> dict:
    """Largest depth error over the valid range of the rendered depth, and the largest change of an Eigen
    metric (gt stored lossily, prediction = gt x a log-normal error of sd 0.15, the size of the project's)."""
    lo, hi = caps
    rng = np.random.default_rng(0)
    out = {}
    for name, q in (("float16", lambda d: d.astype(np.float16).astype(np.float32)),
                    ("uint16 mm", lambda d: np.minimum(np.round(d * 1000), 65535).astype(np.float32) / 1000)):
        err, rel, dmetric = 0.0, 0.0, 0.0
        for s in items:
            for d in s.depth:
                valid = (d > lo) & (d < hi)
                gt = d[valid].astype(np.float64)
                got = q(d)[valid].astype(np.float64)
                err, rel = max(err, np.abs(got - gt).max()), max(rel, (np.abs(got - gt) / gt).max())
                pred = gt * np.exp(rng.normal(0, 0.15, gt.shape))
                a, b = depth_errors(gt, pred), depth_errors(got, pred)
                dmetric = max(dmetric, max(abs(a[k] - b[k]) for k in a))
        out[name] = {"max_abs_m": float(err), "max_rel": float(rel), "max_metric_change": float(dmetric)}
    # the worst case of each over the whole range, whatever the depth
    out["float16"]["bound_abs_m"] = float(hi * 2.0 ** -11)  # half a float16 step below `hi`: 2^-11 relative
    out["uint16 mm"]["bound_abs_m"] = 0.0005 if hi <= 65.535 else float("inf")  # clipped above 65.535 m
    return out


def _format1_module():
    """bss/data/snippets.py as it was in format 1, importable beside the current one."""
    root = Path(__file__).resolve().parents[1]
    text = subprocess.run(["git", "-C", str(root), "show", f"{FORMAT1_COMMIT}:bss/data/snippets.py"],
                          check=True, capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "snippets_format1.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("snippets_format1", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def _load(items, labelled, ref):
    s = items[ref % len(items)]
    return Sample(s.images, s.intrinsics, s.poses, s.depth if labelled else None, s.labels if labelled else None)


def loader_rate(module, folder: Path, items: list[Sample], labelled: bool, count: int, repeats: int) -> dict:
    """Write `count` items with `module`'s writer; snippets/s of its SnippetDataset with augmentation."""
    H, W = items[0].images.shape[1:3]
    split = {"s": SplitSource("snippets", list(range(count)), functools.partial(_load, items, labelled))}
    module.write_prepared(folder, dataset="bench", source="synthetic", classes=("a",), height=H, width=W,
                          splits=split, workers=1, progress=False)
    shard = folder / "s_000.h5"
    ds = module.SnippetDataset(folder, "s", augment=True, flip=0.5)
    ds[0]  # opening the file is not what is measured
    times = []
    for epoch in range(repeats):
        ds.set_epoch(epoch)
        for i in range(count):
            t0 = time.process_time()
            ds[i]
            times.append(time.process_time() - t0)
    sec = float(np.median(times))
    return {"bytes_per_item": shard.stat().st_size / count, "ms_per_snippet": 1000 * sec,
            "snippets_per_s": 1.0 / sec}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--items", type=int, default=2, help="rendered 3-frame items per world")
    p.add_argument("--count", type=int, default=8, help="items in each timed shard")
    p.add_argument("--repeats", type=int, default=3, help="passes over each timed shard")
    p.add_argument("--json", type=Path, help="also write the figures here")
    args = p.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"CPU: {cpu}; 1 thread (cv2, torch, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')})")
    results = {"cpu": cpu, "need_snippets_per_s": NEED}
    rendered = {w: render(w, args.items) for w in WORLDS}
    caps = {"cs": (1e-3, 80.0), "sn": (1e-3, 10.0)}
    for world, items in rendered.items():
        H, W = WORLDS[world]
        fb = field_bytes(items)
        results[f"field_bytes_{world}"] = fb
        print(f"\n{world} {W}x{H}: bytes per frame by field ({args.items} items x 3 frames)")
        for name, n in fb.items():
            print(f"  {name:45s} {n:>11,.0f}")
        eb = depth_error_bounds(items, caps[world])
        results[f"depth_error_{world}"] = eb
        print(f"  depth error over {caps[world][0]:g}..{caps[world][1]:g} m:")
        for name, e in eb.items():
            print(f"    {name:10s} max |err| {e['max_abs_m']:.2e} m (bound {e['bound_abs_m']:.2e}), max rel "
                  f"{e['max_rel']:.2e}, max change of an Eigen metric {e['max_metric_change']:.1e}")
    # the loader on each image storage, at 768x384 (cs)
    items = rendered["cs"]
    v1 = _format1_module()
    level3 = lambda a: snippets.cv2.imencode(".png", cv2.cvtColor(a, cv2.COLOR_RGB2BGR) if a.ndim == 3 else a,
                                             [cv2.IMWRITE_PNG_COMPRESSION, 3])[1].reshape(-1)
    as_jpeg = lambda a: jpeg(a).reshape(-1) if a.ndim == 3 else np.frombuffer(png(a, 1), np.uint8)
    variants = (("raw gzip-4 arrays (format 1)", v1, None), ("PNG level 1 (format 2)", snippets, None),
                ("PNG level 3", snippets, level3), ("JPEG q95 images (lossy)", snippets, as_jpeg))
    print(f"\nloader at 768x384, 1 thread, SnippetDataset.__getitem__ with scale-crop + flip "
          f"(median of {args.count} items x {args.repeats}); a worker must give >= {NEED:.2f} snippets/s")
    print(f"  {'storage':32s} {'kind':24s} {'bytes/item':>11s} {'ms/snippet':>10s} {'snippets/s':>10s}")
    original = snippets.encode_png
    with tempfile.TemporaryDirectory() as tmp:
        for name, module, encoder in variants:
            for labelled in (False, True):
                kind = "labelled (+depth, labels)" if labelled else "training (images, poses)"
                if encoder is not None:
                    snippets.encode_png = encoder
                try:
                    r = loader_rate(module, Path(tmp) / f"{len(results)}", items, labelled, args.count,
                                    args.repeats)
                finally:
                    snippets.encode_png = original
                results.setdefault("loader", {}).setdefault(name, {})[kind] = r
                print(f"  {name:32s} {kind:24s} {r['bytes_per_item']:>11,.0f} {r['ms_per_snippet']:>10.1f} "
                      f"{r['snippets_per_s']:>10.1f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
